"""Same arguments give the same bytes; different seeds, domains or indices give different images."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from c4l.ml.synth import generate, write_dataset

pytestmark = pytest.mark.unit


def _digests(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_same_arguments_give_identical_files(tmp_path: Path) -> None:
    a = _digests(write_dataset(tmp_path / "a", "mixed", 8, seed=5))
    b = _digests(write_dataset(tmp_path / "b", "mixed", 8, seed=5))
    assert len(a) == 8 + 2
    assert a == b


def test_different_seed_gives_different_images(tmp_path: Path) -> None:
    a = _digests(write_dataset(tmp_path / "a", "clear", 4, seed=1))
    b = _digests(write_dataset(tmp_path / "b", "clear", 4, seed=2))
    images = [k for k in a if k.startswith("images/")]
    assert all(a[k] != b[k] for k in images)


def test_image_i_does_not_depend_on_n() -> None:
    short, long = generate("fog", 2, seed=9), generate("fog", 5, seed=9)
    for s, t in zip(short, long[:2], strict=True):
        np.testing.assert_array_equal(s.image, t.image)
        np.testing.assert_array_equal(s.boxes, t.boxes)
        assert s.captions == t.captions


def test_domains_with_one_seed_hold_different_scenes() -> None:
    # a clear training set and a fog test set made with the same seed must not share scenes
    clear, fog = generate("clear", 3, seed=4), generate("fog", 3, seed=4)
    assert all(
        c.depth.shape == f.depth.shape and not np.array_equal(c.depth, f.depth)
        for c, f in zip(clear, fog, strict=True)
    )
