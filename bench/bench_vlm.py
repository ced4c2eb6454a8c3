"""VLM scoring benchmark: raw image-encoder throughput (ViT-B-32 and the demo VLM) and pool re-scoring time.

    .venv/bin/python bench/bench_vlm.py [--n-images 128] [--threads 2] [--data-dir var]

Both encoders run on the same images in one process, so the printed ratio is a side-by-side measurement.
ViT-B-32 is randomly initialised (pretrained=None): timing does not depend on the weights. The curator's
HTTP end-to-end comparison reuses `raw_encoder_throughput` (upload → scores stored vs this number).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from c4l.ml.vlm.confidence import confidence, normalise
from c4l.ml.vlm.demo import CARD_FILE, load_demo_vlm, register_demo_config
from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS, ScenarioPrompts
from c4l.ml.vlm.recipe import demo_vlm_dir
from c4l.ml.vlm.scorer import DEFAULT_MODEL, ImageInput, VlmScorer, torch_threads

# a scenario the pool was never scored for: what a user adds after upload
NEW_SCENARIO = ScenarioPrompts(
    name="sun_glare",
    positive=("a photo of a road with strong sun glare", "a street facing a low blinding sun"),
    neutral=BUILTIN_SCENARIOS["fog"].neutral + ("a photo of a road in dense fog",),
)


def _best_of(repeats: int, run: Callable[[], object]) -> float:
    """Fastest wall time of `repeats` runs (the least disturbed by other processes on a shared machine)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def raw_encoder_throughput(
    scorer: VlmScorer, images: Sequence[ImageInput], *, batch_size: int = 32, repeats: int = 2
) -> dict[str, float]:
    """Images/s of `encode_images` (open_clip eval transform + encoder) and of the encoder alone, batched."""
    scorer.encode_images(images[:batch_size], batch_size=batch_size)  # warm-up: allocator, kernels
    full_s = _best_of(repeats, lambda: scorer.encode_images(images, batch_size=batch_size))
    starts = range(0, len(images), batch_size)
    batches = [scorer.preprocess_images(images[i : i + batch_size]) for i in starts]
    forward_s = _best_of(repeats, lambda: [scorer.encode_pixels(b) for b in batches])
    return {
        "images": len(images),
        "batch_size": batch_size,
        "encode_images_per_s": len(images) / full_s,
        "encoder_only_per_s": len(images) / forward_s,
    }


def rescoring_seconds(
    scorer: VlmScorer, scenario: ScenarioPrompts, *, n: int = 100_000, seed: int = 0
) -> dict[str, float]:
    """Seconds to score a new scenario over n stored float16 embeddings: prompt encoding + one product."""
    rng = np.random.default_rng(seed)
    pool = normalise(rng.standard_normal((n, scorer.embed_dim), dtype=np.float32)).astype(np.float16)
    text_s = _best_of(3, lambda: scorer.scenario_embeddings(scenario))
    text = scorer.scenario_embeddings(scenario)
    product_s = _best_of(3, lambda: confidence(pool, text.positive, text.neutrals, scorer.logit_scale))
    total_s = text_s + product_s
    return {"n": n, "dim": scorer.embed_dim, "prompts_s": text_s, "matrix_s": product_s, "total_s": total_s}


def _images(n: int, seed: int) -> tuple[list[np.ndarray], str]:
    """DriveSynth frames at the default size when available, else noise frames of the same shape."""
    try:
        from c4l.ml.synth import generate
    except ImportError:
        rng = np.random.default_rng(seed)
        return [rng.integers(0, 256, (192, 320, 3), dtype=np.uint8) for _ in range(n)], "random 320x192 noise"
    return [s.image for s in generate("mixed", n, seed)], "DriveSynth mixed 320x192"


def _demo_scorer(data_dir: Path, threads: int) -> VlmScorer:
    """The cached demo VLM, or its architecture at random init (same cost per image) when not trained yet."""
    directory = demo_vlm_dir(data_dir)
    if (directory / CARD_FILE).is_file():
        return load_demo_vlm(directory, threads=threads)
    return VlmScorer.random_init(register_demo_config(), threads=threads)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-images", type=int, default=128)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--pool", type=int, default=100_000, help="stored embeddings to re-score")
    parser.add_argument("--data-dir", type=Path, default=Path("./var"))
    args = parser.parse_args()

    images, source = _images(args.n_images, seed=0)
    print(f"images: {len(images)} x {source}; torch threads {args.threads}; batch {args.batch_size}")
    with torch_threads(args.threads):
        vit = VlmScorer.random_init(DEFAULT_MODEL, threads=args.threads)
        demo = _demo_scorer(args.data_dir, args.threads)
        results = {}
        for scorer in (vit, demo):
            results[scorer.vlm_id] = raw_encoder_throughput(scorer, images, batch_size=args.batch_size)
        rescoring = {s.vlm_id: rescoring_seconds(s, NEW_SCENARIO, n=args.pool) for s in (vit, demo)}

    print(f"\n{'VLM':<72} {'encode_images img/s':>20} {'encoder only img/s':>19}")
    for vlm_id, r in results.items():
        print(f"{vlm_id:<72} {r['encode_images_per_s']:>20.1f} {r['encoder_only_per_s']:>19.1f}")
    ratio = results[demo.vlm_id]["encode_images_per_s"] / results[vit.vlm_id]["encode_images_per_s"]
    print(f"demo / ViT-B-32 encode_images throughput: {ratio:.1f}x")

    print(f"\nre-scoring one new scenario ({NEW_SCENARIO.name}) over {args.pool:,} stored float16 embeddings")
    for vlm_id, r in rescoring.items():
        verdict = "ok" if r["total_s"] <= 1.0 else "OVER the 1 s target"
        print(
            f"{vlm_id:<72} d={r['dim']:<4} prompts {r['prompts_s'] * 1e3:6.1f} ms  "
            f"matrix {r['matrix_s'] * 1e3:6.1f} ms  total {r['total_s']:.3f} s ({verdict})"
        )
    print(f"(torch {torch.__version__}; times are the best of repeated runs)")


if __name__ == "__main__":
    main()
