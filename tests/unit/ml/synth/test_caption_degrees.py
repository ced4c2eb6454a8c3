"""Captions name the degree of a corner case (fog beta, glare strength); severity is what the image shows."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from c4l.ml.synth import domains, glare
from c4l.ml.synth import params as synth_params
from c4l.ml.synth.captions import (
    FOG_DEGREES,
    FOG_EDGES,
    GLARE_DEGREES,
    GLARE_EDGES,
    TEMPLATES,
    caption_set,
    degree,
    glare_strength,
    severity,
    template_key,
)

pytestmark = pytest.mark.unit


def _fog(beta: float) -> synth_params.FogParams:
    return dataclasses.replace(synth_params.sample_params("fog", np.random.default_rng(0)), beta=beta)


def _glare(**changes: object) -> synth_params.LightPollutionParams:
    base = synth_params.sample_params("light_pollution", np.random.default_rng(0))
    return dataclasses.replace(base, **changes)


def test_degree_is_monotone_in_severity_with_edges_going_up() -> None:
    names = ("a", "b", "c")
    assert [degree(v, (1.0, 2.0), names) for v in (0.5, 1.0, 1.5, 2.0, 9.0)] == ["a", "b", "b", "c", "c"]
    with pytest.raises(ValueError):
        degree(1.0, (1.0,), names)


@pytest.mark.parametrize(("beta", "key", "word"), [
    (0.012, "fog_light", "haze"), (0.035, "fog_moderate", "fog"), (0.1, "fog_dense", "dense"),
])
def test_fog_captions_name_the_degree_of_beta(beta: float, key: str, word: str) -> None:
    assert template_key("fog", _fog(beta)) == key
    texts = caption_set(key, [], np.random.default_rng(1))
    assert texts and all(word in t or "thick" in t or "mist" in t for t in texts)
    if key == "fog_light":
        assert not any("dense" in t or "thick" in t for t in texts)


def test_thicker_fog_never_gets_a_weaker_degree() -> None:
    betas = np.geomspace(0.01, 0.12, 50)
    ranks = [FOG_DEGREES.index(template_key("fog", _fog(float(b))).removeprefix("fog_")) for b in betas]
    assert ranks == sorted(ranks) and set(ranks) == {0, 1, 2}
    assert FOG_EDGES[0] < FOG_EDGES[1]


def _shaded_lift(params: synth_params.LightPollutionParams) -> float:
    from c4l.ml.synth import rasterize, sample_scene

    scene = sample_scene(np.random.default_rng(3), size=(320, 192))
    _, extra = domains.shade("light_pollution", rasterize(scene), scene, params, np.random.default_rng(4))
    return extra["glare_lift"]


def test_glare_lift_is_what_the_stray_light_adds_to_the_displayed_frame() -> None:
    radiance = np.full((48, 80, 3), 0.05, np.float32)
    assert glare.glare_lift(radiance, np.zeros_like(radiance), 1.0) == 0.0
    halo = np.full_like(radiance, 0.1)
    assert glare.glare_lift(radiance, halo, 1.0) == pytest.approx(0.1, abs=1 / 255)
    # the same scene and sources through a lens that scatters more: more of the frame washed out
    weak, strong = (_shaded_lift(_glare(sun_glare=False, veil=v)) for v in (0.02, 0.05))
    assert 0.0 < weak < strong


def test_glare_degree_follows_the_stray_light_of_the_brightest_source() -> None:
    faint = _glare(sun_glare=False, veil=0.02, lamp_emission=3000.0, headlight_emission=3000.0)
    blinding = _glare(sun_glare=False, veil=0.05, lamp_emission=3000.0, headlight_emission=30000.0)
    assert glare_strength(faint) < GLARE_EDGES[0] < GLARE_EDGES[1] < glare_strength(blinding)
    assert template_key("light_pollution", faint) == "glare_faint"
    assert template_key("light_pollution", blinding) == "glare_blinding"
    sun = _glare(sun_glare=True, veil=0.05)
    assert template_key("light_pollution", sun) == "sun_glare_blinding"
    assert all("blind" in t for t in TEMPLATES["glare_blinding"] + TEMPLATES["sun_glare_blinding"])
    assert len(GLARE_DEGREES) == 3


def test_a_rendered_glare_frame_carries_its_lift_as_its_severity() -> None:
    from c4l.ml.synth import generate

    lifts = []
    for sample in generate("light_pollution", 24, 5, size=(160, 96)):
        lift = severity("light_pollution", sample.meta)
        assert lift == sample.meta["glare_lift"] and 0.0 <= lift <= 1.0
        lifts.append(lift)
    assert len(set(lifts)) > 12  # a measurement of each frame, not a constant


def test_severity_reads_meta_json_and_params_alike() -> None:
    assert severity("light_pollution", {"glare_lift": 0.12, "veil": 0.03}) == pytest.approx(0.12)
    assert severity("light_pollution", synth_params.params_meta(_glare())) is None  # written before the lift existed
    assert severity("fog", synth_params.params_meta(_fog(0.05))) == pytest.approx(0.05)
    assert severity("fog", _fog(0.05)) == pytest.approx(0.05)
    assert severity("rain", {}) is None


def test_every_degree_family_keeps_at_least_three_templates() -> None:
    # caption_set draws up to three distinct templates; fewer would change how it spends the random stream
    for kind in ("fog_light", "fog_moderate", "fog_dense", *(f"{g}_{d}" for g in ("glare", "sun_glare")
                                                             for d in GLARE_DEGREES)):
        assert len(TEMPLATES[kind]) >= 3
