"""σ scoring throughput against N× plain inference of the same images, side by side in one run.

    .venv/bin/python bench/bench_uncertainty.py             # fcos_tiny, 16 images, N = 8, CPU, 1 thread
    .venv/bin/python bench/bench_uncertainty.py --cls-bias 0    # 100 confident detections per copy
    .venv/bin/python bench/bench_uncertainty.py --device cuda --images 64

σ scoring = score_uncertainty (N augmented copies per image as one batch, boxes inverted, votes counted).
Baselines, same model and images: (a) one batch of N identical plain copies per image, (b) N single-image
calls per image. ratio = baseline time / σ time: 1 means σ costs exactly N plain passes (target ≥ 0.9).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from torch import nn

from c4l.ml.tta import default_copies
from c4l.ml.uncertainty import score_uncertainty


def build_model(num_classes: int) -> tuple[nn.Module, tuple[int, int], str]:
    """fcos_tiny from c4l.ml.detectors (random init, nothing downloaded), its native (H, W) and a label."""
    from c4l.ml.detectors import FCOS_TINY_SIZE, build_detector, count_parameters

    model = build_detector("fcos_tiny", num_classes)
    width, height = FCOS_TINY_SIZE
    return model, (height, width), f"fcos_tiny ({count_parameters(model) / 1e6:.2f} M params, random init)"


def scenes(n: int, size: tuple[int, int], seed: int) -> list[torch.Tensor]:
    """Noise images with a few bright rectangles, so the detector's post-processing has something to do."""
    g = torch.Generator().manual_seed(seed)
    h, w = size
    images = []
    for _ in range(n):
        image = torch.rand(3, h, w, generator=g) * 0.3
        for _ in range(5):
            x = int(torch.randint(0, w - 40, (1,), generator=g))
            y = int(torch.randint(0, h - 40, (1,), generator=g))
            image[:, y : y + 30, x : x + 40] = torch.rand(3, 1, 1, generator=g)
        images.append(image)
    return images


def wall_time(fn: Callable[[], object]) -> float:
    """Seconds fn takes, GPU work included."""
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    start = time.perf_counter()
    fn()
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=16)
    parser.add_argument("--copies", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--cls-bias",
        type=float,
        default=None,
        help="set the class-logit bias: random init scores ~0.01 (no detection passes 0.3); 0 gives ~0.5, "
        "i.e. 100 confident detections per copy, a worst case for post-processing and box matching",
    )
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    model, size, label = build_model(num_classes=4)
    if args.cls_bias is not None:
        torch.nn.init.constant_(model.head.classification_head.cls_logits.bias, args.cls_bias)
    device = torch.device(args.device)
    model = model.to(device).eval()
    images = [im.to(device) for im in scenes(args.images, size, args.seed)]
    copies = default_copies(args.copies)
    n = len(copies)

    @torch.inference_mode()
    def plain_batched() -> None:
        for image in images:
            model([image] * n)

    @torch.inference_mode()
    def plain_single() -> None:
        for image in images:
            for _ in range(n):
                model([image])

    def sigma_image() -> None:
        score_uncertainty(model, images, copies=copies, variant="image")

    def sigma_box() -> None:
        score_uncertainty(model, images, copies=copies, variant="box")

    runs = {
        "N x plain, batched": plain_batched,
        "N x plain, one by one": plain_single,
        "sigma image-level": sigma_image,
        "sigma box-level": sigma_box,
    }
    for fn in runs.values():  # warm-up: allocator, lazy inits
        fn()
    # interleave repeats so drifting load on a shared machine hits every run alike; the best is the cleanest
    samples: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.repeats):
        for name, fn in runs.items():
            samples[name].append(wall_time(fn))
    best = {name: min(ts) for name, ts in samples.items()}
    median = {name: statistics.median(ts) for name, ts in samples.items()}

    with torch.inference_mode():
        per_copy = statistics.mean(len(o["boxes"]) for o in model([images[0]] * n))
    print(
        f"{label}; {args.images} images {size[1]}x{size[0]}, N = {n} copies, device {device}, "
        f"threads {torch.get_num_threads()}, best of {args.repeats}; "
        f"cls bias {args.cls_bias}, {per_copy:.0f} detections per copy"
    )
    print("copies:", ", ".join(c.name for c in copies))
    for name in runs:
        rate = args.images / best[name]
        print(f"  {name:24s} best {best[name]:7.2f} s  median {median[name]:7.2f} s  {rate:7.2f} images/s")
    for variant in ("sigma image-level", "sigma box-level"):
        for baseline in ("N x plain, batched", "N x plain, one by one"):
            ratio = best[baseline] / best[variant]
            print(f"throughput ratio {variant} vs {baseline}: {ratio:5.2f}x   (target >= 0.9x)")


if __name__ == "__main__":
    main()
