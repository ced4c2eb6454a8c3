"""What the quick demo's base model gets for its pre-training steps: val / test AP against CPU seconds.

    .venv/bin/python bench/pretrain_steps.py [--variants 8:images,16:images,8:samples] [--jobs 2]
        [--out docs/results/pretrain-steps.json]

The `quick` profile's pre-training (docs/demo.md) run by the training engine alone, without the services:
its detector, input size, batch size, lr and seed, on the routine set `c4l demo` writes (DriveSynth clear,
`n_routine` frames of seed 1000 * profile seed + 1) with the default augmentation policy (2 copies per
frame), split in index order 8:1:1 (the curator's own split is random, so its test AP differs a little). Each
variant EPOCHS:UNIT trains in its own process on one torch thread (`epoch_unit` "images": an epoch is as many
samples as distinct frames, the rule since commit 1b67e6b; "samples": every frame and every augmented copy,
3x the steps) and keeps its best epoch on val, as the trainer does. Nothing here chooses anything: it prints
the trade a profile change would make.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
from result_file import BenchResult  # noqa: E402


def run_variant(epochs: int, unit: str) -> dict[str, Any]:
    """One pre-training of the quick profile in this process; its val curve, test AP and CPU seconds."""
    import torch
    from torch.utils.data import DataLoader

    from c4l.demo.profiles import PROFILES
    from c4l.ml.augment import AugmentationPolicy, build_augmentation
    from c4l.ml.data import DetectionDataset, DetectionRecord, collate_detection
    from c4l.ml.detectors import build_detector
    from c4l.ml.engine import TrainConfig, fit, predict, seed_everything
    from c4l.ml.metrics import coco_metrics
    from c4l.ml.synth import CATEGORIES, generate
    from c4l.paper.data import ground_truth

    torch.set_num_threads(1)
    profile = PROFILES["quick"]
    width, height = profile.size
    samples = generate("clear", profile.n_routine, profile.seed * 1000 + 1, size=profile.size)
    records = [DetectionRecord(i + 1, s.image, s.boxes, s.labels) for i, s in enumerate(samples)]
    n_train, n_val = len(records) * 8 // 10, len(records) // 10
    train, val, test = records[:n_train], records[n_train:n_train + n_val], records[n_train + n_val:]
    val_truth, test_truth = ground_truth(val), ground_truth(test)
    policy = AugmentationPolicy()
    seed_everything(profile.seed)
    model = build_detector(profile.detector, len(CATEGORIES) + 1, min_size=height, max_size=width)
    config = TrainConfig(epochs=epochs, batch_size=profile.batch_size, lr=profile.lr, seed=profile.seed,
                         epoch_unit=unit)  # type: ignore[arg-type]
    curve: list[float] = []
    steps = 0

    def on_epoch_end(result: Any, state: Any) -> None:
        nonlocal steps
        curve.append(round(100 * (result.val_metric or 0.0), 1))
        steps = result.global_step

    started = time.process_time()
    fit(model, DetectionDataset(train, build_augmentation(policy), copies=policy.copies), DetectionDataset(val),
        None, config, on_epoch_end=on_epoch_end,
        val_metric=lambda dets: float(coco_metrics(val_truth, dets, per_class=False)["ap"]))
    cpu_s = time.process_time() - started
    detections = predict(model, DataLoader(DetectionDataset(test), batch_size=8, collate_fn=collate_detection))
    return {"epochs": epochs, "epoch_unit": unit, "steps": steps, "val_ap_per_epoch": curve,
            "best_val_ap": max(curve), "test_ap": round(100 * coco_metrics(test_truth, detections)["ap"], 1),
            "train_cpu_s": round(cpu_s, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", default="8:images,16:images,8:samples", help="EPOCHS:UNIT, comma-separated")
    parser.add_argument("--jobs", type=int, default=2, help="variants trained at once (one thread each)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    variants = []
    for item in args.variants.split(","):
        epochs, _, unit = item.partition(":")
        if not epochs.isdigit() or int(epochs) < 1 or unit not in ("images", "samples"):
            parser.error(f"--variants takes EPOCHS:images or EPOCHS:samples, got {item!r}")
        variants.append((int(epochs), unit))
    if args.jobs < 1:
        parser.error("--jobs must be >= 1")
    result = BenchResult("pretrain-steps")
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(run_variant, *zip(*variants, strict=True)))
    print("| epochs | epoch unit | steps | best val AP | test AP | train CPU s |")
    print("|---|---|---:|---:|---:|---:|")
    for row in rows:
        print(f"| {row['epochs']} | {row['epoch_unit']} | {row['steps']} | {row['best_val_ap']} | {row['test_ap']} "
              f"| {row['train_cpu_s']} |")
    result.write(Path(args.out) if args.out else None, {"profile": "quick", "variants": rows})


if __name__ == "__main__":
    main()
