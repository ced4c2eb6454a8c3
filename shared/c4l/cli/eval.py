"""`c4l eval`: COCO AP/AR of a detection file against a ground-truth file, printed as JSON."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from c4l.cli.common import fail
from c4l.ml.metrics import STAT_KEYS, InvalidCocoError, coco_metrics

EXIT_BAD_INPUT = 2  # the exit code click uses for usage errors


def _read_json(path: Path) -> Any:
    """Parse a JSON file or fail with one line naming the file and the position of the error."""
    try:
        with path.open(encoding="utf-8") as f:
            return json.load(f)
    except OSError as exc:
        fail(f"{path}: cannot read: {exc.strerror or exc}", EXIT_BAD_INPUT)
    except UnicodeDecodeError as exc:
        fail(f"{path}: not UTF-8 text: {exc.reason} at byte {exc.start}", EXIT_BAD_INPUT)
    except json.JSONDecodeError as exc:
        fail(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}", EXIT_BAD_INPUT)


def eval_command(
    gt: Annotated[Path, typer.Option("--gt", help="COCO ground truth JSON.")],
    dt: Annotated[Path, typer.Option("--dt", help="COCO detection results JSON (a list).")],
    class_agnostic: Annotated[
        bool, typer.Option("--class-agnostic", help="Map every category onto one (CODA-style AP/AR).")
    ] = False,
) -> None:
    """Print the 12 COCO bbox stats (ap … ar_large, 0–1, −1 where undefined) of DT against GT as JSON."""
    gt_data, dt_data = _read_json(gt), _read_json(dt)
    try:
        stats = coco_metrics(gt_data, dt_data, class_agnostic=class_agnostic, per_class=False)
    except InvalidCocoError as exc:
        # DT problems read "detections...", GT problems name their part ("annotations[4]: ...")
        path = dt if str(exc).startswith("detections") else gt
        fail(f"{path}: {exc}", EXIT_BAD_INPUT)
    typer.echo(json.dumps({key: stats[key] for key in STAT_KEYS}, indent=2))
