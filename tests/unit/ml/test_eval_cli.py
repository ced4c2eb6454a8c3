"""`c4l eval`: the 12 stats as JSON on stdout; malformed input → one line on stderr naming it, exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from c4l.cli.eval import eval_command
from c4l.ml.metrics import STAT_KEYS, coco_metrics

pytestmark = pytest.mark.unit

GT = {
    "images": [{"id": 1, "width": 100, "height": 100}, {"id": 2, "width": 100, "height": 100}],
    "annotations": [
        {"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 10, 40, 40], "area": 1600, "iscrowd": 0},
        {"id": 2, "image_id": 2, "category_id": 2, "bbox": [5, 5, 20, 30], "area": 600, "iscrowd": 0},
    ],
    "categories": [{"id": 1, "name": "vehicle"}, {"id": 2, "name": "pedestrian"}],
}
DT = [
    {"image_id": 1, "category_id": 1, "bbox": [12, 11, 40, 38], "score": 0.9},
    {"image_id": 2, "category_id": 1, "bbox": [5, 5, 20, 30], "score": 0.8},  # right box, wrong class
]


def make_app() -> typer.Typer:
    app = typer.Typer()
    app.callback()(lambda: None)  # a group, so the command is invoked as `eval` like under `c4l`
    app.command("eval")(eval_command)
    return app


def write(tmp_path: Path, name: str, data: object) -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def run(*args: str | Path):
    return CliRunner().invoke(make_app(), ["eval", *map(str, args)])


def test_prints_the_twelve_stats_as_json(tmp_path: Path) -> None:
    result = run("--gt", write(tmp_path, "gt.json", GT), "--dt", write(tmp_path, "dt.json", DT))
    assert result.exit_code == 0, result.output
    stats = json.loads(result.stdout)
    assert list(stats) == list(STAT_KEYS)
    expected = coco_metrics(GT, DT, per_class=False)
    assert stats == pytest.approx(expected, abs=1e-12)
    assert result.stderr == ""


def test_class_agnostic_flag(tmp_path: Path) -> None:
    args = ("--gt", write(tmp_path, "gt.json", GT), "--dt", write(tmp_path, "dt.json", DT))
    per_class = json.loads(run(*args).stdout)
    agnostic = json.loads(run(*args, "--class-agnostic").stdout)
    assert agnostic["ap50"] == pytest.approx(1.0)  # the wrong-class box now counts
    assert agnostic["ap50"] > per_class["ap50"]


def test_empty_detection_file_gives_zero_ap(tmp_path: Path) -> None:
    result = run("--gt", write(tmp_path, "gt.json", GT), "--dt", write(tmp_path, "dt.json", []))
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["ap"] == 0.0


@pytest.mark.parametrize(
    ("gt", "dt", "bad", "message"),
    [
        (GT, [DT[0], {**DT[1], "bbox": [1, 2, 3]}], "dt", "detections[1]: bbox must be 4 numbers"),
        (GT, [{**DT[0], "image_id": 7}], "dt", "detections[0]: image_id 7 is not in the ground truth"),
        (GT, {"not": "a list"}, "dt", "detections: must be a list"),
        ({**GT, "images": [{"id": "one"}]}, DT, "gt", "images[0]: id must be an integer"),
        (GT, '[{"image_id": 1,', "dt", "invalid JSON at line 1 column"),
        ("{not json", DT, "gt", "invalid JSON at line 1 column 2"),
    ],
    ids=["short_bbox", "unknown_image", "dt_not_list", "gt_bad_image_id", "dt_truncated", "gt_not_json"],
)
def test_malformed_input_is_one_line_on_stderr_and_exit_2(
    tmp_path: Path, gt: object, dt: object, bad: str, message: str
) -> None:
    paths = {"gt": write(tmp_path, "gt.json", gt), "dt": write(tmp_path, "dt.json", dt)}
    result = run("--gt", paths["gt"], "--dt", paths["dt"])
    assert result.exit_code == 2
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"error: {paths[bad]}: ")
    assert message in lines[0]


def test_missing_file_is_one_line_and_exit_2(tmp_path: Path) -> None:
    result = run("--gt", tmp_path / "absent.json", "--dt", write(tmp_path, "dt.json", DT))
    assert result.exit_code == 2
    assert result.stderr.count("\n") == 1 and "absent.json: cannot read" in result.stderr
