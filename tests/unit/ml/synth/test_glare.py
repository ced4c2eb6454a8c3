"""Lens stray light carries a few percent of a source's energy, as a camera lens's veiling glare does."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from c4l.ml.synth import glare
from c4l.ml.synth.params import VEIL, LightPollutionParams

pytestmark = pytest.mark.unit

# documented in docs/drivesynth.md ("Glare and the sensor"): the veiling glare index of camera lenses
VEILING_GLARE_RANGE = (0.01, 0.05)
H, W, RADIUS = 192, 320, 6


def _single_source(value: float = 5000.0) -> np.ndarray:
    """One bright disc (a near headlight) in the middle of a dark frame."""
    emission = np.zeros((H, W, 3), np.float32)
    cv2.circle(emission, (W // 2, H // 2), RADIUS, (value, value, 0.92 * value), -1)
    return emission


def _outside_the_source(image: np.ndarray, margin: int = 2) -> np.ndarray:
    yy, xx = np.mgrid[0:H, 0:W]
    return (xx - W // 2) ** 2 + (yy - H // 2) ** 2 > (RADIUS + margin) ** 2


@pytest.mark.parametrize("veil", VEIL)
@pytest.mark.parametrize("streaks", [(0, 0, 0.0, 0, 0.0), (6, 40, 30.0, 14, 0.3)], ids=["halo", "halo+streaks"])
def test_stray_light_of_a_single_source_is_a_few_percent_of_its_energy(veil: float, streaks: tuple) -> None:
    source = _single_source()
    stray = glare.veiling_glare(source, veil, 1.0, *streaks)
    energy = float(source.sum())
    assert stray.min() >= 0
    # all of it is the veil, less the far tail that falls past the frame's edge
    assert 0.85 * veil <= stray.sum() / energy <= veil * 1.001
    # what a veiling-glare measurement sees: light outside the source's own image, over the source's light
    through_lens = source * np.float32(1.0 - veil) + stray
    outside = float(through_lens[_outside_the_source(through_lens)].sum()) / energy
    assert VEILING_GLARE_RANGE[0] <= outside <= VEILING_GLARE_RANGE[1], outside


def test_the_halo_is_heavy_tailed_but_falls_with_distance() -> None:
    stray = glare.veiling_glare(_single_source(), 0.03).sum(axis=2)
    profile = [stray[H // 2, W // 2 + d] for d in (10, 20, 40, 80)]
    assert all(a > b > 0 for a, b in zip(profile, profile[1:], strict=False)), profile


def test_ghosts_carry_the_energy_they_are_given() -> None:
    energy = (300.0, 270.0, 210.0)
    layer = glare.ghosts((H, W), (60.0, 40.0), energy, np.random.default_rng(3), 5, 1.0)
    assert layer.sum() == pytest.approx(sum(energy), rel=0.25)


def test_every_light_pollution_frame_draws_its_veil_in_the_documented_range() -> None:
    rng = np.random.default_rng(0)
    veils = [LightPollutionParams.sample(rng).veil for _ in range(200)]
    assert VEILING_GLARE_RANGE[0] <= VEIL[0] <= min(veils) <= max(veils) <= VEIL[1] <= VEILING_GLARE_RANGE[1]


def test_a_night_without_a_lamp_or_headlight_in_view_faces_a_low_sun_instead() -> None:
    # image 45 of (light_pollution, seed 777) shows only tail lights: as a night it brightened the frame by 0.1%
    from c4l.ml.synth.generate import sample_at
    from c4l.ml.synth.params import NIGHT_GLARE_SOURCES

    sample = sample_at("light_pollution", 777, 45, (320, 192), "light_pollution")
    assert sample.meta["sun_glare"] is True
    assert sample.meta["glare_lift"] > 0.02
    for index in range(40):  # every frame glares through a source it shows
        meta = sample_at("light_pollution", 777, index, (320, 192), "light_pollution").meta
        assert meta["sun_glare"] or {light["kind"] for light in meta["lights"]} & NIGHT_GLARE_SOURCES


def test_the_low_sun_fallback_draws_the_same_uniforms() -> None:
    night = LightPollutionParams.sample(np.random.default_rng(5))
    forced = LightPollutionParams.sample(np.random.default_rng(5), night_source_in_view=False)
    assert not night.sun_glare and forced.sun_glare
    # the draws that do not depend on the branch are the same numbers
    assert (forced.lamp, forced.veil, forced.rays, forced.beta) == (night.lamp, night.veil, night.rays, night.beta)
