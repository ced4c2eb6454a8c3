"""DriveSynth speed: images per second per core, in memory and with PNG writing, per domain.

    .venv/bin/python bench/bench_synth.py [--n 200] [--size 320x192] [--repeats 3]

One process, one thread (OpenCV and torch capped at 1): images/s = images / CPU seconds of this process, so
the number is per core and holds on a machine shared with other jobs; wall-clock rates are printed beside
it. Every domain runs in the same process, so the printed ratios are side-by-side measurements.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from c4l.ml.synth import DOMAINS, MIXED, generate, parse_size, rasterize, sample_scene, write_dataset
from c4l.ml.synth.writer import encode_png

TARGET = 200.0  # images/s per core at 320x192, in memory (issue 3)


def _single_thread() -> None:
    cv2.setNumThreads(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # DriveSynth itself does not use torch
        pass


def _best(repeats: int, run: Callable[[], object]) -> tuple[float, float]:
    """(CPU s, wall s) of the fastest of `repeats` runs: the least disturbed by other processes."""
    best = (float("inf"), float("inf"))
    for _ in range(repeats):
        cpu, wall = time.process_time(), time.perf_counter()
        run()
        best = min(best, (time.process_time() - cpu, time.perf_counter() - wall))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200, help="images per measurement")
    parser.add_argument("--size", default="320x192")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    _single_thread()
    size = parse_size(args.size)
    n = args.n
    generate("mixed", 8, 0, size)  # warm-up: imports, the noise bank, kernel caches

    print(
        f"DriveSynth {size[0]}x{size[1]}, n={n} per row, best of {args.repeats}, 1 thread; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(f"{'':24s} {'img/s/core':>11s} {'img/s wall':>11s} {'ms/img':>8s}")

    def row(name: str, cpu: float, wall: float, count: int) -> float:
        rate = count / cpu
        print(f"{name:24s} {rate:11.1f} {count / wall:11.1f} {1000 * cpu / count:8.2f}")
        return rate

    rates = {}
    for domain in (*DOMAINS, MIXED):
        cpu, wall = _best(args.repeats, lambda d=domain: generate(d, n, 1, size))
        rates[domain] = row(f"generate {domain}", cpu, wall, n)

    rng = np.random.default_rng(0)
    scenes = [sample_scene(rng, size) for _ in range(n)]
    row(
        "  scene sampling",
        *_best(args.repeats, lambda: [sample_scene(np.random.default_rng(i), size) for i in range(n)]),
        n,
    )
    row("  raster (geometry)", *_best(args.repeats, lambda: [rasterize(s) for s in scenes]), n)
    images = [s.image for s in generate("mixed", min(n, 100), 2, size)]
    row("  PNG encode", *_best(args.repeats, lambda: [encode_png(im) for im in images]), len(images))

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "set"
        cpu, wall = _best(args.repeats, lambda: write_dataset(out, "mixed", n, 3, size, overwrite=True))
        written = row("write_dataset mixed", cpu, wall, n)
        mb = sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) / 2**20

    mixed = rates[MIXED]
    print(
        f"\nmixed in memory: {mixed:.0f} img/s per core = {mixed / TARGET:.2f} x the {TARGET:.0f} target; "
        f"with PNG + JSON writing: {written:.0f} img/s per core ({written / mixed:.2f} x in-memory), "
        f"{mb / n * 1024:.0f} KiB per image on disk"
    )


if __name__ == "__main__":
    main()
