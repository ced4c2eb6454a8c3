"""bench/pretrain_steps.py: a malformed --variants or --jobs exits with one line saying what it takes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[3] / "bench" / "pretrain_steps.py"


@pytest.mark.parametrize("argv, says", [
    (["--variants", "8:epochs"], "--variants takes EPOCHS:images or EPOCHS:samples, got '8:epochs'"),
    (["--variants", "0:images"], "--variants takes EPOCHS:images or EPOCHS:samples, got '0:images'"),
    (["--jobs", "0"], "--jobs must be >= 1"),
])
def test_bad_arguments_exit_2_naming_the_fix(argv: list[str], says: str) -> None:
    done = subprocess.run([sys.executable, str(BENCH), *argv], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert says in done.stderr.strip().splitlines()[-1]
