"""Demo VLM: trains on DriveSynth captions, writes safetensors + card, loads back by sha256, and is cached."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from c4l.cli.vlm import vlm_app
from c4l.ml.vlm.demo import (
    CARD_FILE,
    WEIGHTS_FILE,
    DemoVlmReport,
    calibrate_logit_scale,
    demo_report,
    is_current_recipe,
    load_demo_vlm,
    register_demo_config,
    train_demo_vlm,
)
from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS
from c4l.ml.vlm.recipe import DEMO_RECIPE, demo_vlm_dir
from c4l.ml.vlm.resolve import load_vlm
from c4l.ml.vlm.scorer import file_sha256

pytest.importorskip("c4l.ml.synth", reason="DriveSynth is needed to train the demo VLM")

# two optimiser steps and a dozen eval images: tests check the plumbing; docs/vlm.md reports the real run
TINY = {"n_images": 64, "epochs": 1, "batch_size": 32, "eval_n": 12, "calibration_n": 12, "threads": 1}


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DemoVlmReport]:
    out = tmp_path_factory.mktemp("demo-vlm")
    stages: list[str] = []
    report = train_demo_vlm(out, seed=3, progress=lambda stage, done, total: stages.append(stage), **TINY)
    assert stages[0] == "data" and "train" in stages and stages[-1] == "eval"
    return out, report


def test_training_writes_safetensors_and_a_card_naming_its_sha256(trained: tuple[Path, DemoVlmReport]) -> None:
    out, report = trained
    card = json.loads((out / CARD_FILE).read_text())
    sha = file_sha256(out / WEIGHTS_FILE)
    assert card["sha256"] == report.sha256 == sha
    assert card["model_name"] == register_demo_config()
    assert report.vlm_id == f"open_clip/{card['model_name']}/sha256:{sha}"
    assert card["report"]["training"]["n_images"] == 64 and card["report"]["training"]["seed"] == 3
    assert card["report"]["timing"]["train_s"] > 0
    assert demo_report(out) == report


def test_the_calibrated_logit_scale_is_in_the_weights_every_scorer_loads(
    trained: tuple[Path, DemoVlmReport],
) -> None:
    out, report = trained
    calibration = report.calibration
    assert calibration is not None and calibration["n"] == 12 and calibration["seed"] == 3 + 20_000
    assert 1.0 <= calibration["logit_scale"] <= 100.0
    assert load_demo_vlm(out, threads=1).logit_scale == pytest.approx(calibration["logit_scale"], rel=1e-4)
    assert "calibrated logit scale" in report.summary()
    assert "graded soft targets" in calibration["method"]  # the default recipe calibrates what it trained
    # ... on each scenario's own frames (target > 0): at most one row per frame, not one per scenario
    assert calibration["rows"] == "positives" and 0 < calibration["n_rows"] <= calibration["n"]


def test_calibrating_on_every_row_is_recipe_3_and_a_bad_choice_is_refused(tmp_path: Path) -> None:
    report = train_demo_vlm(tmp_path / "r3", seed=3, calibration_rows="all", **{**TINY, "eval_n": 0})
    card = json.loads((tmp_path / "r3" / CARD_FILE).read_text())
    assert card["recipe"] == 3 and not is_current_recipe(card)
    assert report.calibration["rows"] == "all"
    assert report.calibration["n_rows"] == report.calibration["n"] * len(BUILTIN_SCENARIOS)
    with pytest.raises(ValueError, match="calibration_rows must be one of positives, all"):
        train_demo_vlm(tmp_path / "bad", calibration_rows="negatives", **TINY)
    scorer = load_demo_vlm(tmp_path / "r3", threads=1)
    with pytest.raises(ValueError, match="needs graded targets"):
        calibrate_logit_scale(scorer, [np.zeros((96, 160, 3), np.uint8)], ["fog"], rows="positives")


def test_the_card_names_the_graded_recipe_and_an_older_card_is_not_current(
    trained: tuple[Path, DemoVlmReport],
) -> None:
    out, report = trained
    card = json.loads((out / CARD_FILE).read_text())
    assert card["recipe"] == DEMO_RECIPE and is_current_recipe(card)
    assert "graded C_s cross-entropy" in report.training["loss"]
    assert not is_current_recipe({k: v for k, v in card.items() if k != "recipe"})  # written before recipes


def test_graded_weight_zero_trains_the_contrastive_recipe_and_a_negative_weight_is_refused(tmp_path: Path) -> None:
    report = train_demo_vlm(tmp_path / "plain", seed=4, graded_weight=0.0, **{**TINY, "eval_n": 0})
    card = json.loads((tmp_path / "plain" / CARD_FILE).read_text())
    assert card["recipe"] == 1 and not is_current_recipe(card)
    assert report.training["loss"] == "open_clip.loss.ClipLoss"
    assert "graded" not in report.calibration["method"]
    with pytest.raises(ValueError, match="graded_weight"):
        train_demo_vlm(tmp_path / "bad", graded_weight=-1.0, **TINY)


def test_report_scores_every_builtin_scenario_on_a_fresh_mixed_set(trained: tuple[Path, DemoVlmReport]) -> None:
    _, report = trained
    assert set(report.scores) == set(BUILTIN_SCENARIOS)
    assert report.eval_set["seed"] != report.training["seed"]
    actual_total = sum(s.true_positives + s.false_negatives for s in report.scores.values())
    assert actual_total <= report.eval_set["n"]  # "clear" images belong to no scenario
    for score in report.scores.values():
        assert 0.0 <= score.precision <= 1.0 and 0.0 <= score.recall <= 1.0
    assert "light_pollution" in report.summary()


def test_load_demo_vlm_gives_the_trained_model(trained: tuple[Path, DemoVlmReport]) -> None:
    out, report = trained
    scorer = load_demo_vlm(out, threads=1)
    assert scorer.vlm_id == report.vlm_id
    assert load_vlm("demo", data_dir=_as_data_dir(out), threads=1).vlm_id == report.vlm_id
    # the bare weights path of a demo directory: its card.json names the architecture
    assert load_vlm(str(out / WEIGHTS_FILE), data_dir=out, threads=1).vlm_id == report.vlm_id
    squash = load_vlm("demo", data_dir=_as_data_dir(out), threads=1, preprocess="squash")
    assert squash.vlm_id == report.vlm_id + "+squash"


def _as_data_dir(out: Path) -> Path:
    """A data dir whose demo cache is `out` (symlinked), for load_vlm("demo", ...)."""
    data_dir = out.parent / f"{out.name}-data"
    cache = demo_vlm_dir(data_dir)
    if not cache.exists():
        cache.parent.mkdir(parents=True)
        cache.symlink_to(out, target_is_directory=True)
    return data_dir


def test_tampered_weights_are_refused(trained: tuple[Path, DemoVlmReport], tmp_path: Path) -> None:
    out, _ = trained
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / CARD_FILE).write_text((out / CARD_FILE).read_text())
    (copy / WEIGHTS_FILE).write_bytes((out / WEIGHTS_FILE).read_bytes())
    card = json.loads((copy / CARD_FILE).read_text())
    card["sha256"] = "0" * 64
    (copy / CARD_FILE).write_text(json.dumps(card))
    with pytest.raises(ValueError, match="sha256"):
        load_demo_vlm(copy)


def test_same_seed_trains_the_same_weights_and_quick_mode_skips_eval(
    trained: tuple[Path, DemoVlmReport], tmp_path: Path
) -> None:
    _, report = trained
    again = train_demo_vlm(tmp_path, seed=3, **{**TINY, "eval_n": 0})
    assert again.sha256 == report.sha256
    assert again.scores == {} and again.meets_targets() is None
    assert "quick mode" in again.summary()
    assert load_demo_vlm(tmp_path).vlm_id == report.vlm_id


def test_eval_seed_must_differ_from_the_training_seed(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="eval_seed"):
        train_demo_vlm(tmp_path, seed=1, eval_seed=1, **TINY)


def test_missing_demo_vlm_says_how_to_make_it(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="train-demo"):
        load_vlm("demo", data_dir=tmp_path)
    with pytest.raises(ValueError, match="openclip:<model>"):
        load_vlm("openclip:ViT-B-32", data_dir=tmp_path)


def test_cli_prints_the_cached_report_without_retraining(
    trained: tuple[Path, DemoVlmReport], tmp_path: Path
) -> None:
    out, report = trained
    cache = demo_vlm_dir(tmp_path)
    shutil.copytree(out, cache)
    runner = CliRunner()
    result = runner.invoke(vlm_app, ["train-demo", "--data-dir", str(tmp_path), "--n", "64"])
    assert result.exit_code == 0, result.output
    assert "cached demo VLM" in result.output and f"demo VLM  {report.vlm_id}" in result.output
    assert file_sha256(cache / WEIGHTS_FILE) == report.sha256
    shown = runner.invoke(vlm_app, ["show", "--data-dir", str(tmp_path)])
    assert shown.exit_code == 0 and report.summary() in shown.output
    missing = runner.invoke(vlm_app, ["show", "--data-dir", str(tmp_path / "empty")])
    assert missing.exit_code == 1 and "train-demo" in missing.output
