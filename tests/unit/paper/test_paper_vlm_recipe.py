"""`c4l bench paper` retrains a cached demo VLM of an older recipe instead of scoring with it."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from c4l.ml.vlm.demo import CARD_FILE, train_demo_vlm
from c4l.ml.vlm.recipe import DEMO_RECIPE, demo_vlm_dir
from c4l.paper.extraction import resolve_vlm
from c4l.paper.profiles import PROFILES

pytest.importorskip("c4l.ml.synth", reason="DriveSynth is needed to train the demo VLM")

TINY_VLM = {"n_images": 64, "epochs": 1, "batch_size": 32, "eval_n": 0, "calibration_n": 12}


def test_a_cached_demo_vlm_of_an_older_recipe_is_retrained_and_a_current_one_reused(tmp_path: Path) -> None:
    target = demo_vlm_dir(tmp_path)
    train_demo_vlm(target, seed=5, threads=1, graded_weight=0.0, **TINY_VLM)  # recipe 1
    old = json.loads((target / CARD_FILE).read_text())
    profile = replace(PROFILES["small"], vlm_train=TINY_VLM)
    lines: list[str] = []

    scorer, info = resolve_vlm(tmp_path, profile, 1, lines.append)
    card = json.loads((target / CARD_FILE).read_text())
    assert any("older recipe" in line for line in lines)
    assert card["recipe"] == DEMO_RECIPE and card["sha256"] != old["sha256"]
    assert info["vlm_id"] == scorer.vlm_id == card["vlm_id"]

    lines.clear()
    again, _ = resolve_vlm(tmp_path, profile, 1, lines.append)
    assert again.vlm_id == card["vlm_id"] and not lines  # current: loaded as is, nothing retrained
