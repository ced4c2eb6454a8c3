"""Fog is Koschmieder's law on the depth: contrast falls with distance and with beta (clean/foggy pairs)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from c4l.ml.synth import FogParams, render, sample_scene

pytestmark = pytest.mark.unit

AIRLIGHT = (0.8, 0.8, 0.8)
# Weber contrast under which an object counts as invisible (5%: the threshold behind visibility)
INVISIBLE = 0.05


def _fog(beta: float) -> FogParams:
    return FogParams(beta=beta, airlight=AIRLIGHT, light=0.7, gain=1.0, read_noise=0.0, shot_noise=0.0)


def _luma(image: np.ndarray) -> np.ndarray:
    return image.astype(np.float64).mean(axis=2) / 255.0


def _contrasts(sample) -> list[tuple[float, float]]:
    """(mean distance, Weber contrast against the unlabelled pixels of a 4 px ring) of every object."""
    luma, out = _luma(sample.image), []
    h, w = luma.shape
    for i, (x0, y0, x1, y1) in enumerate(sample.boxes.astype(int)):
        obj = sample.instances == i + 1
        ring = np.zeros_like(obj)
        ring[max(y0 - 4, 0) : min(y1 + 4, h), max(x0 - 4, 0) : min(x1 + 4, w)] = True
        ring &= sample.instances == 0
        if obj.sum() < 20 or ring.sum() < 20:
            continue
        lo, lb = luma[obj].mean(), luma[ring].mean()
        out.append((float(sample.depth[obj].mean()), abs(lo - lb) / lb))
    return out


@pytest.fixture(scope="module")
def pairs() -> dict[float, list]:
    rng = np.random.default_rng(21)
    scenes = [sample_scene(rng) for _ in range(14)]
    return {
        beta: [render(s, "fog", np.random.default_rng(0), params=_fog(beta)) for s in scenes]
        for beta in (0.0, 0.02, 0.05, 0.1)
    }


def test_pixels_follow_the_scattering_model(pairs: dict) -> None:
    for clean, foggy in zip(pairs[0.0], pairs[0.05], strict=True):
        t = np.exp(-0.05 * clean.depth)[:, :, None]
        predicted = clean.image / 255.0 * t + np.asarray(AIRLIGHT) * (1 - t)
        assert np.abs(foggy.image / 255.0 - predicted).max() <= 1.5 / 255  # quantisation only


def test_contrast_falls_with_beta(pairs: dict) -> None:
    medians = [np.median([c for _, c in (x for s in pairs[b] for x in _contrasts(s))]) for b in sorted(pairs)]
    assert all(a > b for a, b in zip(medians, medians[1:], strict=False)), medians


def test_contrast_falls_with_depth(pairs: dict) -> None:
    ratios = []
    for clean, foggy in zip(pairs[0.0], pairs[0.02], strict=True):
        for (d, c0), (_, c1) in zip(_contrasts(clean), _contrasts(foggy), strict=True):
            if c0 > 0.1:
                ratios.append((d, c1 / c0))
    d, r = np.array(ratios).T
    near, far = r[d < np.median(d)], r[d >= np.median(d)]
    assert len(r) > 20 and near.mean() > far.mean()
    assert np.corrcoef(np.argsort(np.argsort(d)), np.argsort(np.argsort(r)))[0, 1] < -0.3  # Spearman


def test_far_objects_vanish_in_dense_fog(pairs: dict) -> None:
    far = [c for s in pairs[0.1] for d, c in _contrasts(s) if d > 40]
    assert far, "no object beyond 40 m in the test scenes"
    assert max(far) < INVISIBLE  # t = exp(-0.1 * 40) = 0.018 leaves under 5% contrast
    visibility = math.log(20) / 0.1
    assert visibility == pytest.approx(30, abs=0.1)


def test_sky_is_airlight(pairs: dict) -> None:
    for s in pairs[0.05]:
        sky = s.depth >= 999
        if sky.any():
            np.testing.assert_allclose(s.image[sky].mean(axis=0) / 255.0, AIRLIGHT, atol=2 / 255)
