"""bench/bench_demo_cold.py refuses a run that would measure nothing, with one line saying what to pass."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

BENCH = Path(__file__).resolve().parents[3] / "bench"


def test_zero_repeats_exit_with_one_line() -> None:
    done = subprocess.run([sys.executable, str(BENCH / "bench_demo_cold.py"), "--repeats", "0"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == ["--repeats must be at least 1"]
