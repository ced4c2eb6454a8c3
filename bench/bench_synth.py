"""DriveSynth speed: images per second per core, in memory and with PNG writing, per domain, against 200/s.

    .venv/bin/python bench/bench_synth.py [--n 200] [--size 320x192] [--repeats 3] [--out docs/results/bench-synth.json]

One process, one thread (OpenCV and torch capped at 1): images/s = images / CPU seconds of this process, so
the number is per core and holds on a machine shared with other jobs; wall-clock rates are printed beside
it. Every domain runs in the same process, round-robin over the repeats (so a burst of load elsewhere hits
every domain alike), and each row prints its ratio to the 200 images/s/core target (issue 18.4). With --out,
the target recorded is the slowest domain's rate in each repeat (the median over repeats is the one judged).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from c4l.ml.synth import DOMAINS, MIXED, generate, parse_size, rasterize, sample_scene, write_dataset
from c4l.ml.synth.writer import encode_png

sys.path.insert(0, str(Path(__file__).parent))
from result_file import BenchResult  # noqa: E402

TARGET = 200.0  # images/s per core at 320x192, in memory, for every domain (issue 18.4)


def _single_thread() -> None:
    cv2.setNumThreads(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # DriveSynth itself does not use torch
        pass


def _timed(run: Callable[[], object]) -> tuple[float, float]:
    """(CPU s, wall s) of one run."""
    cpu, wall = time.process_time(), time.perf_counter()
    run()
    return time.process_time() - cpu, time.perf_counter() - wall


def _best(repeats: int, run: Callable[[], object]) -> tuple[float, float]:
    """(CPU s, wall s) of the fastest of `repeats` runs: the least disturbed by other processes."""
    return min(_timed(run) for _ in range(repeats))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200, help="images per measurement")
    parser.add_argument("--size", default="320x192")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="write the result file (docs/results/bench-synth.json)")
    args = parser.parse_args()
    result = BenchResult("synth")
    _single_thread()
    size = parse_size(args.size)
    n = args.n
    generate("mixed", 8, 0, size)  # warm-up: imports, the noise bank, kernel caches

    print(
        f"DriveSynth {size[0]}x{size[1]}, n={n} per row, best of {args.repeats}, 1 thread; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(f"{'':24s} {'img/s/core':>11s} {'img/s wall':>11s} {'ms/img':>8s} {'x target':>9s}")

    def row(name: str, cpu: float, wall: float, count: int, target: bool = False) -> float:
        rate = count / cpu
        ratio = f"{rate / TARGET:9.2f}" if target else ""
        print(f"{name:24s} {rate:11.1f} {count / wall:11.1f} {1000 * cpu / count:8.2f} {ratio}")
        return rate

    domains = (*DOMAINS, MIXED)
    best, slowest_per_repeat = _domain_times(domains, n, size, args.repeats)
    rates = {d: row(f"generate {d}", *best[d], n, target=True) for d in domains}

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
    slowest = min(DOMAINS, key=lambda d: rates[d])
    missed = [d for d in domains if rates[d] < TARGET]
    print(
        f"\nin memory: slowest domain {slowest} {rates[slowest]:.0f} img/s per core = "
        f"{rates[slowest] / TARGET:.2f} x the {TARGET:.0f} target; "
        + (f"below target: {', '.join(missed)}" if missed else "every domain meets it")
        + f"\nmixed with PNG + JSON writing: {written:.0f} img/s per core ({written / mixed:.2f} x in-memory), "
        f"{mb / n * 1024:.0f} KiB per image on disk"
    )
    _record(result, args.out, size, n, slowest_per_repeat, rates, written)


def _domain_times(
    domains: tuple[str, ...], n: int, size: tuple[int, int], repeats: int
) -> tuple[dict[str, tuple[float, float]], list[float]]:
    """Per domain its fastest (CPU s, wall s) of `n` images, and per repeat the slowest domain's images/CPU s.

    Round-robin over the repeats: every domain sees the same spells of outside load.
    """
    best = {d: (float("inf"), float("inf")) for d in domains}
    slowest_per_repeat = []
    for _ in range(repeats):
        this_repeat = {}
        for d in domains:
            this_repeat[d] = _timed(lambda d=d: generate(d, n, 1, size))
            best[d] = min(best[d], this_repeat[d])
        slowest_per_repeat.append(min(n / cpu for cpu, _ in this_repeat.values()))
    return best, slowest_per_repeat


def _record(result: BenchResult, out: Path | None, size: tuple[int, int], n: int,
            slowest_per_repeat: list[float], rates: dict[str, float], written: float) -> None:
    """The target (the slowest domain of each repeat against 200/s) and the per-domain rates, into --out."""
    per_domain = ", ".join(f"{d} {rate:.0f}" for d, rate in rates.items())
    result.add(
        f"DriveSynth {size[0]}x{size[1]} in memory, slowest domain of each repeat, images per CPU second "
        f"({n} images per domain, 1 thread)",
        slowest_per_repeat,
        goal=TARGET,
        unit="img/s",
        note=f"best per domain: {per_domain}; mixed with PNG + JSON writing {written:.0f}",
    )
    result.write(out, {"best_img_per_cpu_s": {d: round(rate, 1) for d, rate in rates.items()},
                       "write_dataset_mixed_img_per_cpu_s": round(written, 1)})


if __name__ == "__main__":
    main()
