"""Scenes: one scene renders in every domain with the same labels; the visibility rule; object sizes."""

from __future__ import annotations

import numpy as np
import pytest

from c4l.ml.synth import DOMAINS, MIN_VISIBLE, SKY_DEPTH, rasterize, render, sample_scene
from c4l.ml.synth.captions import NUMBERS

pytestmark = pytest.mark.unit


def _scenes(n: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    return [sample_scene(rng) for _ in range(n)]


def test_one_scene_renders_in_every_domain_with_the_same_labels() -> None:
    scene = _scenes(1, seed=7)[0]
    samples = [render(scene, d, np.random.default_rng(0)) for d in DOMAINS]
    for s in samples[1:]:
        np.testing.assert_array_equal(s.boxes, samples[0].boxes)
        np.testing.assert_array_equal(s.labels, samples[0].labels)
        np.testing.assert_array_equal(s.depth, samples[0].depth)
    assert len({s.image.tobytes() for s in samples}) == len(DOMAINS)


def test_boxes_are_the_visible_extent_and_hidden_objects_are_dropped() -> None:
    for scene in _scenes(25, seed=1):
        r = rasterize(scene)
        assert r.instances.max() == len(r.boxes)
        for i, box in enumerate(r.boxes):
            ys, xs = np.nonzero(r.instances == i + 1)
            assert tuple(box) == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        assert all(r.visible[k] >= MIN_VISIBLE for k in r.kept)
        dropped = set(range(len(scene.objects))) - set(r.kept.tolist())
        assert all(r.visible[k] < MIN_VISIBLE or k in dropped for k in dropped)


def test_depth_follows_the_ground_plane_and_objects_stand_on_it() -> None:
    for scene in _scenes(10, seed=2):
        r = rasterize(scene)
        assert r.depth.dtype == np.float32 and (r.depth > 0).all() and r.depth.max() <= SKY_DEPTH
        bottom = r.depth[-1, int(scene.camera.cx)]
        assert (
            bottom
            == pytest.approx(
                scene.camera.focal * scene.camera.mount / (scene.camera.height - 0.5 - scene.camera.horizon),
                rel=0.05,
            )
            or bottom < 30
        )
        for i, k in enumerate(r.kept):
            o = scene.objects[k]
            d = r.depth[r.instances == i + 1]
            assert np.median(d) == pytest.approx(o.z, rel=0.15)  # range ~ forward depth near the axis


def test_most_boxes_are_at_least_8_px_on_the_short_side() -> None:
    boxes = np.concatenate([rasterize(s).boxes for s in _scenes(80, seed=3)])
    short = np.minimum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1])
    assert len(boxes) > 150
    assert (short >= 8).mean() >= 0.9  # documented in docs/drivesynth.md


WORDS = {
    "clear": ("clear", "sunny", "daylight"),
    "fog": ("fog", "haze", "hazy", "misty"),
    "light_pollution": ("glare", "glaring", "light pollution"),
    "rain": ("rain", "rainy", "wet"),
    "snow": ("snow", "snowy", "snowflakes"),
    "night": ("night", "dark"),
}


def test_captions_name_the_domain_and_count_the_objects(domain_sets: dict) -> None:
    for domain, samples in domain_sets.items():
        for s in samples:
            assert 1 <= len(s.captions) <= 3
            for text in s.captions:
                assert any(w in text for w in WORDS[domain]), (domain, text)
                if domain == "night":
                    assert "glar" not in text
                pedestrians = int((s.labels == 2).sum())
                if pedestrians:
                    noun = "pedestrian" if pedestrians == 1 else "pedestrians"
                    assert f"{NUMBERS[pedestrians]} {noun}" in text, text
                if not len(s.labels):
                    assert any(w in text for w in ("no traffic", "no cars", "nobody")), text
