"""`c4l demo --quick` cold: wall-clock time of the README's main command on a fresh data dir, against 5 minutes.

    .venv/bin/python bench/bench_demo_cold.py [--repeats 1] [--profile quick] [--out docs/results/bench-demo.json]

Cold means everything the demo makes is made in the run: DriveSynth data, the demo VLM, the stack's database
and broker, every model. Each repeat gets its own empty data dir (removed afterwards). This is a wall-clock
target on a 2-core machine: the load average before and after is recorded beside it, and a run beside any
other CPU-heavy job measures that job too (issue 18 item 7).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from result_file import BenchResult  # noqa: E402

GOAL_S = 300.0  # issue 18 item 7: `c4l demo --quick` cold in at most 5 minutes on this machine


def _c4l() -> list[str]:
    """The venv's `c4l` entry point, or the same app through this interpreter."""
    script = Path(sys.executable).with_name("c4l")
    return [str(script)] if script.exists() else [sys.executable, "-m", "c4l.cli.main"]


def _span(values: list[float]) -> str:
    low, high = min(values), max(values)
    return f"{low:.0f}" if round(low) == round(high) else f"{low:.0f}-{high:.0f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1, help="cold runs, each on a fresh data dir")
    parser.add_argument("--profile", default="quick", choices=("toy", "quick"))
    parser.add_argument("--out", type=Path, default=None, help="write the result file (docs/results/bench-demo.json)")
    args = parser.parse_args()
    if args.repeats < 1:
        raise SystemExit("--repeats must be at least 1")
    result = BenchResult("demo_cold")
    walls, cpus = [], []
    for i in range(args.repeats):
        data_dir = Path(tempfile.mkdtemp(prefix="c4l-demo-cold-"))
        try:
            before = os.times()
            started = time.perf_counter()
            done = subprocess.run([*_c4l(), "demo", "--profile", args.profile, "--data-dir", str(data_dir)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            wall = time.perf_counter() - started
            after = os.times()
        finally:
            shutil.rmtree(data_dir, ignore_errors=True)
        if done.returncode != 0:
            tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise SystemExit(f"c4l demo --profile {args.profile} failed (exit {done.returncode}): {tail}")
        cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
        walls.append(wall)
        cpus.append(cpu)
        print(f"run {i + 1}: {wall:.0f} s wall ({int(wall // 60)}:{wall % 60:04.1f}), {cpu:.0f} CPU s, "
              f"load average now {os.getloadavg()[0]:.1f}")
    result.add(f"`c4l demo --{args.profile}` cold, wall clock (fresh data dir: data, demo VLM, stack, models)",
               walls, goal=GOAL_S, unit="s", higher_is_better=False,
               note=f"CPU {_span(cpus)} s of the demo and its services on {os.cpu_count()} cores")
    result.write(args.out, {"wall_s": [round(w, 1) for w in walls], "cpu_s": [round(c, 1) for c in cpus]})


if __name__ == "__main__":
    main()
