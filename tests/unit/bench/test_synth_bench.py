"""bench/bench_synth.py --out: a result file the performance table can read, judged on the slowest domain."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

BENCH = Path(__file__).resolve().parents[3] / "bench"


def test_a_small_run_writes_the_slowest_domain_of_each_repeat_against_200(tmp_path: Path) -> None:
    out = tmp_path / "bench-synth.json"
    done = subprocess.run(
        [sys.executable, str(BENCH / "bench_synth.py"), "--n", "4", "--size", "160x96", "--repeats", "2",
         "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    (target,) = doc["targets"]
    assert target["goal"] == 200.0 and target["unit"] == "img/s" and target["runs"] == 2
    best = doc["details"]["best_img_per_cpu_s"]
    assert set(best) == {"clear", "fog", "light_pollution", "rain", "snow", "night", "mixed"}
    # each repeat's slowest domain can be no faster than the slowest domain's best repeat
    assert 0 < target["low"] <= target["high"] <= min(best.values()) + 0.1
