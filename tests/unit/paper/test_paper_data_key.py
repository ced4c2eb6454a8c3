"""The benchmark's data cache is keyed by what changes the pixels, DriveSynth's render version included."""

from __future__ import annotations

import pytest

from c4l.paper import data
from c4l.paper.profiles import PROFILES

pytestmark = pytest.mark.unit


def test_the_data_key_changes_with_the_drivesynth_render_version(monkeypatch: pytest.MonkeyPatch) -> None:
    profile = PROFILES["small"]
    current = data.data_key(profile, 0)
    assert data.data_key(profile, 0) == current and data.data_key(profile, 1) != current
    monkeypatch.setattr(data, "RENDER_VERSION", data.RENDER_VERSION + 1)
    assert data.data_key(profile, 0) != current  # frames of another generator are never read back
