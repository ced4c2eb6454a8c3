"""bench/detr_schedule.py trains a base model the benchmark's way and reports its val curve and test APs."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

BENCH = Path(__file__).resolve().parents[3] / "bench"


def _schedule_module():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("detr_schedule", BENCH / "detr_schedule.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_task_trains_at_its_lr_for_the_asked_epochs_and_reports_every_test_set(tmp_path: Path) -> None:
    schedule = _schedule_module()
    assert schedule.parse_task("cascade_detr_tiny@6e-4") == ("cascade_detr_tiny", 6e-4)
    assert schedule.parse_task("fcos_tiny") == ("fcos_tiny", None)
    result = schedule.run_task("deformable_detr_tiny@1e-3", "tiny", 0, 2, str(tmp_path))
    assert result["lr"] == 1e-3 and result["epochs"] == 2 and len(result["val_history"]) == 2
    assert 1 <= result["best_epoch"] <= 2 and result["optimizer_steps"] > 0 and result["train_cpu_s"] > 0
    assert set(result["test"]) == {"routine", "light_pollution/external", "fog/external"}
    assert all(0 <= v["ap"] <= 100 for v in result["test"].values())


def test_the_reference_keeps_its_own_schedule_and_runs_append_to_one_file_the_tables_read(tmp_path: Path) -> None:
    schedule = _schedule_module()
    reference = schedule.run_task("fcos_tiny", "tiny", 0, 5, str(tmp_path))
    assert reference["epochs"] == 1 and reference["lr"] == 2e-3  # the tiny profile's, not --epochs
    detr = schedule.run_task("cascade_detr_tiny@6e-4", "tiny", 0, 4, str(tmp_path))
    out = tmp_path / "search.json"
    schedule.append_run(out, {"command": "first", "tasks": [reference]})
    schedule.append_run(out, {"command": "second", "tasks": [detr]})
    doc = json.loads(out.read_text())
    assert [run["command"] for run in doc["runs"]] == ["first", "second"]
    table = schedule.tables(doc).splitlines()
    # the reference first, each task once per table, its cost as a ratio of the reference's
    assert table[0].startswith("| detector |") and table[2].startswith("| fcos_tiny | 0.002 | 1 |")
    assert table[3].startswith("| cascade_detr_tiny | 0.0006 | 4 |") and "(1.00x)" in table[2]
    assert sum(line.startswith("| cascade_detr_tiny") for line in table) == 2
