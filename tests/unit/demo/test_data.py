"""The demo's cached DriveSynth sets are reused only when the current generator drew them."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from c4l.demo.data import prepare_data
from c4l.demo.profiles import PROFILES
from c4l.ml.synth import RENDER_VERSION

pytestmark = pytest.mark.unit

TINY = replace(PROFILES["toy"], n_routine=4, n_pool=6, n_external=2, pool_per_round=False)


def _version(folder: Path) -> int:
    return json.loads((folder / "meta.json").read_text())["info"]["render_version"]


def test_a_set_drawn_by_an_older_drivesynth_is_rendered_again_and_a_current_one_is_reused(tmp_path: Path) -> None:
    data = prepare_data(tmp_path, TINY)
    assert _version(data.pool) == RENDER_VERSION
    # a set written before sets recorded their render version (version 1): its frames may differ
    meta = json.loads((data.pool / "meta.json").read_text())
    del meta["info"]["render_version"]
    (data.pool / "meta.json").write_text(json.dumps(meta))
    routine_written = (data.routine / "meta.json").stat().st_mtime_ns

    again = prepare_data(tmp_path, TINY)
    assert _version(again.pool) == RENDER_VERSION
    assert (again.routine / "meta.json").stat().st_mtime_ns == routine_written  # current: not rewritten
