"""bench/vlm_confidence.py: --graded trains the demo VLM with other graded settings; a bad value exits with one line."""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[3] / "bench"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("vlm_confidence", BENCH / "vlm_confidence.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_graded_settings_and_calibration_rows_reach_train_demo_vlm_and_an_empty_value_keeps_the_recipe(bench) -> None:
    assert bench._graded_recipe(argparse.Namespace(graded="0.8,0.99,1", calibrate_on="all")) == {
        "graded_range": (0.8, 0.99), "graded_weight": 1.0, "calibration_rows": "all"}
    assert bench._graded_recipe(argparse.Namespace(graded="", calibrate_on="positives")) == {
        "calibration_rows": "positives"}


def test_a_malformed_graded_value_exits_with_one_line_saying_what_it_takes() -> None:
    done = subprocess.run([sys.executable, str(BENCH / "vlm_confidence.py"), "--graded", "0.8,0.99"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "--graded takes FLOOR,CEILING,WEIGHT" in done.stderr.strip().splitlines()[-1]
