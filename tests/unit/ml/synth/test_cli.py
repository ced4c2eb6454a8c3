"""`c4l synth`: writes a dataset; bad input gets one line on stderr, exit code 2 and nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from c4l.cli.synth import synth

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    app = typer.Typer()
    app.command("synth")(synth)

    @app.callback()
    def main() -> None:
        """Test app: `synth` as a subcommand, as on the real `c4l`."""

    return app


def test_writes_a_dataset(app: typer.Typer, tmp_path: Path) -> None:
    out = tmp_path / "sets" / "fog"
    result = CliRunner().invoke(
        app, ["synth", "--out", str(out), "--domain", "fog", "--n", "3", "--seed", "2", "--size", "160x96"]
    )
    assert result.exit_code == 0, result.output
    coco = json.loads((out / "annotations.json").read_text())
    assert [(i["width"], i["height"]) for i in coco["images"]] == [(160, 96)] * 3
    assert len(list((out / "images").iterdir())) == 3


def test_overwrite_replaces_an_existing_set(app: typer.Typer, tmp_path: Path) -> None:
    out = tmp_path / "set"
    runner = CliRunner()
    assert runner.invoke(app, ["synth", "--out", str(out), "--domain", "clear", "--n", "2"]).exit_code == 0
    again = ["synth", "--out", str(out), "--domain", "night", "--n", "1"]
    assert runner.invoke(app, again).exit_code == 2
    assert runner.invoke(app, [*again, "--overwrite"]).exit_code == 0
    assert [p.name for p in (out / "images").iterdir()] == ["night_000000.png"]
    assert [p.name for p in tmp_path.iterdir()] == ["set"]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--domain", "fog", "--n", "0"], "n must be a positive"),
        (["--domain", "fog", "--n", "-3"], "n must be a positive"),
        (["--domain", "hail", "--n", "2"], "unknown domain"),
        (["--domain", "fog", "--n", "2", "--size", "64x32"], "below the minimum"),
        (["--domain", "fog", "--n", "2", "--size", "big"], "WxH"),
        (["--domain", "fog", "--n", "2", "--seed", "-1"], "seed"),
    ],
)
def test_bad_input_is_one_line_exit_2_nothing_written(
    app: typer.Typer, tmp_path: Path, args: list, says: str
) -> None:
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["synth", "--out", str(out), *args])
    assert result.exit_code == 2
    assert says in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_existing_non_empty_dir_without_overwrite(app: typer.Typer, tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    result = CliRunner().invoke(app, ["synth", "--out", str(tmp_path), "--domain", "rain", "--n", "1"])
    assert result.exit_code == 2 and "--overwrite" in result.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_unwritable_output(app: typer.Typer, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    result = CliRunner().invoke(app, ["synth", "--out", str(blocker / "sub"), "--domain", "snow", "--n", "1"])
    assert result.exit_code == 2 and "not a directory" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["file"]
