"""Each domain's physical parameters, sampled per image, and their meta.json form."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .draws import Draws
from .raster import Raster

Params = Any  # one of the *Params dataclasses below
# Share of a light source's energy the lens scatters into stray light (halo, streaks, ghosts): the veiling
# glare index of camera lenses is a few percent (ISO 9358; docs/drivesynth.md cites the measurements).
VEIL = (0.02, 0.05)


Rng = np.random.Generator | Draws  # the samplers below take either (sample_params passes Draws: faster)


def _u(rng: Rng, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _u3(rng: Rng, lo: float, hi: float) -> np.ndarray:
    """Three independent uniforms (a per-channel factor)."""
    return np.array([rng.uniform(lo, hi) for _ in range(3)])


def _logu(rng: Rng, lo: float, hi: float) -> float:
    """Log-uniform in [lo, hi]: source brightness spans decades."""
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def rgb_tuple(values: np.ndarray | tuple[float, ...]) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


@dataclass(frozen=True)
class ClearParams:
    """Day: sun level and colour, cast-shadow depth, aerial haze, sky, exposure and sensor noise."""

    sun: float
    tint: tuple[float, float, float]
    shadow: float
    beta: float
    sky_low: tuple[float, float, float]
    sky_high: tuple[float, float, float]
    gain: float
    read_noise: float
    shot_noise: float

    @staticmethod
    def sample(rng: Rng) -> ClearParams:
        """Draw a sunny-day setting."""
        warm = _u(rng, -0.05, 0.08)
        return ClearParams(
            sun=_u(rng, 0.9, 1.15),
            tint=(1.0 + warm, 1.0, 1.0 - warm),
            shadow=_u(rng, 0.3, 0.6),
            beta=_u(rng, 0.0005, 0.003),
            sky_low=rgb_tuple(np.array([0.72, 0.80, 0.92]) * _u(rng, 0.85, 1.0)),
            sky_high=rgb_tuple(np.array([0.22, 0.42, 0.82]) * _u3(rng, 0.8, 1.1)),
            gain=_u(rng, 0.85, 1.1),
            read_noise=_u(rng, 0.003, 0.008),
            shot_noise=_u(rng, 0.001, 0.004),
        )


@dataclass(frozen=True)
class FogParams:
    """Fog: extinction beta (1/m; meteorological visibility ~ 3 / beta), airlight A, overcast light level."""

    beta: float
    airlight: tuple[float, float, float]
    light: float
    gain: float
    read_noise: float
    shot_noise: float

    @staticmethod
    def sample(rng: Rng) -> FogParams:
        """Draw a fog from light haze (visibility ~300 m) to dense fog (~25 m), log-uniform in beta."""
        grey = _u(rng, 0.70, 0.92)
        return FogParams(
            beta=_logu(rng, 0.01, 0.12),
            airlight=rgb_tuple(grey * _u3(rng, 0.98, 1.02)),
            light=_u(rng, 0.55, 0.85),
            gain=_u(rng, 0.95, 1.05),
            read_noise=_u(rng, 0.003, 0.008),
            shot_noise=_u(rng, 0.001, 0.004),
        )

    @property
    def visibility(self) -> float:
        """Meteorological optical range (m): where contrast falls to 5%, ln(20) / beta (inf without fog)."""
        return math.log(20.0) / self.beta if self.beta > 0 else math.inf


@dataclass(frozen=True)
class LightPollutionParams:
    """Night glare: lamp and headlight strengths, the lens's veiling glare, streaks, skyglow; or a low sun.

    Sources are 10^4-10^5 times the scene's radiance, as real lamps and headlights are against a night road;
    the lens scatters a share `veil` (2-5%, the veiling glare of a camera lens) of their light into a halo,
    streaks and (sun frames) ghosts, and keeps the rest in place.
    """

    sun_glare: bool
    ambient: float
    lamp_rgb: tuple[float, float, float]
    lamp: float
    lamp_emission: float
    headlight: float
    headlight_emission: float
    tail_emission: float
    ego: float
    window_emission: float
    veil: float
    rays: int
    streak: float
    streak_share: float
    streak_angle: float
    ring: bool
    beta: float
    skyglow: tuple[float, float, float]
    sun: float
    ghosts: int
    ghost_share: float
    gain: float
    read_noise: float
    shot_noise: float

    @staticmethod
    def sample(rng: Rng, night_source_in_view: bool = True) -> LightPollutionParams:
        """Draw a glaring night (three frames in four) or a frame facing a low sun.

        A night glares only through a street lamp or headlight in view: without one (`night_source_in_view`
        False) the frame faces a low sun instead. The same uniforms are drawn either way, so every frame with a
        source in view keeps its parameters.
        """
        sodium = rng.random() < 0.5
        sun_glare = bool(rng.random() < 0.25) or not night_source_in_view
        return LightPollutionParams(
            sun_glare=sun_glare,
            ambient=_u(rng, 0.25, 0.5) if sun_glare else _u(rng, 0.015, 0.05),
            lamp_rgb=(1.0, 0.62, 0.25) if sodium else (0.9, 0.95, 1.0),
            lamp=_u(rng, 25.0, 60.0),
            lamp_emission=_logu(rng, 3000.0, 25000.0),
            headlight=_u(rng, 20.0, 60.0),
            headlight_emission=_logu(rng, 3000.0, 30000.0),
            tail_emission=_logu(rng, 300.0, 1500.0),
            ego=_u(rng, 15.0, 40.0),
            window_emission=_u(rng, 0.4, 1.0),
            veil=_u(rng, VEIL[0], VEIL[1]),
            rays=int(rng.choice([4, 6, 8])),
            streak=_u(rng, 0.06, 0.2) if not sun_glare else _u(rng, 0.25, 0.5),
            streak_share=_u(rng, 0.1, 0.25) if not sun_glare else _u(rng, 0.2, 0.35),
            streak_angle=_u(rng, 0.0, 180.0),
            ring=bool(rng.random() < 0.5),
            beta=_u(rng, 0.002, 0.02),
            skyglow=rgb_tuple(np.array([1.0, 0.62, 0.3] if sodium else [0.7, 0.72, 0.8]) * _u(rng, 0.08, 0.2)),
            sun=_logu(rng, 10000.0, 40000.0),
            ghosts=int(rng.integers(3, 8)),
            ghost_share=_u(rng, 0.005, 0.02),
            gain=_u(rng, 0.7, 1.0) if sun_glare else _u(rng, 0.9, 1.6),
            read_noise=_u(rng, 0.004, 0.01) if sun_glare else _u(rng, 0.01, 0.03),
            shot_noise=_u(rng, 0.002, 0.006) if sun_glare else _u(rng, 0.005, 0.02),
        )


@dataclass(frozen=True)
class NightParams:
    """Dark night without glare: moonlight, the camera car's low beams, dim lamps, a noisy high gain."""

    ambient: float
    ego: float
    headlight: float
    lamp_emission: float
    window_emission: float
    gain: float
    read_noise: float
    shot_noise: float

    @staticmethod
    def sample(rng: Rng) -> NightParams:
        """Draw a dark night; no source is bright enough to saturate the sensor."""
        return NightParams(
            ambient=_u(rng, 0.006, 0.022),
            ego=_u(rng, 8.0, 25.0),
            headlight=_u(rng, 3.0, 10.0),
            lamp_emission=_u(rng, 0.25, 0.55),
            window_emission=_u(rng, 0.08, 0.25),
            gain=_u(rng, 0.9, 1.3),
            read_noise=_u(rng, 0.015, 0.04),
            shot_noise=_u(rng, 0.01, 0.03),
        )


@dataclass(frozen=True)
class RainParams:
    """Rain: overcast light, wet (darker, sky-reflecting) ground, spray haze, streaks, drops on the lens."""

    light: float
    wet: float
    beta: float
    airlight: tuple[float, float, float]
    density: float
    length: float
    angle: float
    drops: int
    gain: float
    read_noise: float
    shot_noise: float

    @staticmethod
    def sample(rng: Rng) -> RainParams:
        """Draw a shower from drizzle to a downpour."""
        grey = _u(rng, 0.42, 0.62)
        return RainParams(
            light=_u(rng, 0.35, 0.6),
            wet=_u(rng, 0.4, 0.9),
            beta=_u(rng, 0.004, 0.02),
            airlight=rgb_tuple(np.array([0.96, 0.99, 1.04]) * grey),
            density=_u(rng, 0.004, 0.012),
            length=_u(rng, 0.04, 0.12),
            angle=_u(rng, -20.0, 20.0),
            drops=int(rng.integers(0, 7)) if rng.random() < 0.5 else 0,
            gain=_u(rng, 0.9, 1.15),
            read_noise=_u(rng, 0.005, 0.012),
            shot_noise=_u(rng, 0.002, 0.006),
        )


@dataclass(frozen=True)
class SnowParams:
    """Snow: bright flat light, snow cover on the ground (with tyre tracks), bright haze, falling flakes."""

    light: float
    cover: float
    road_cover: float
    beta: float
    airlight: tuple[float, float, float]
    density: float
    flake: float
    gain: float
    read_noise: float
    shot_noise: float

    @staticmethod
    def sample(rng: Rng) -> SnowParams:
        """Draw a snowfall from light flurries to heavy snow."""
        grey = _u(rng, 0.78, 0.9)
        cover = _u(rng, 0.55, 0.95)
        return SnowParams(
            light=_u(rng, 0.75, 0.95),
            cover=cover,
            road_cover=cover * _u(rng, 0.3, 0.8),
            beta=_u(rng, 0.008, 0.03),
            airlight=rgb_tuple(np.array([0.97, 0.99, 1.03]) * grey),
            density=_u(rng, 0.003, 0.012),
            flake=_u(rng, 0.8, 1.6),
            gain=_u(rng, 0.9, 1.05),
            read_noise=_u(rng, 0.003, 0.008),
            shot_noise=_u(rng, 0.001, 0.004),
        )


PARAMS: dict[str, type] = {
    "clear": ClearParams,
    "fog": FogParams,
    "light_pollution": LightPollutionParams,
    "rain": RainParams,
    "snow": SnowParams,
    "night": NightParams,
}


# the sources bright enough to glare at night; tail lights (300-1,500) hardly lift the frame (docs/drivesynth.md)
NIGHT_GLARE_SOURCES = frozenset({"street_lamp", "headlight"})


def night_glare_source_in_view(raster: Raster) -> bool:
    """Whether a street lamp or a headlight is visible in the frame: what a glaring night needs."""
    return any(light.visible and light.kind in NIGHT_GLARE_SOURCES for light in raster.lights)


def sample_params(domain: str, rng: np.random.Generator, raster: Raster | None = None) -> Params:
    """Draw the physical parameters of `domain` for one image (from a block of `rng`'s uniforms).

    With the frame's `raster`, light pollution draws a low sun where no night source could glare.
    """
    if domain == "light_pollution" and raster is not None:
        return LightPollutionParams.sample(Draws(rng), night_glare_source_in_view(raster))
    return PARAMS[domain].sample(Draws(rng))


def five_digits(value: float) -> float:
    """A float as meta.json keeps it: 5 significant digits (stable bytes, readable files)."""
    return float(f"{value:.5g}")


def params_meta(params: Params) -> dict[str, Any]:
    """JSON-able parameters, floats rounded to 5 significant digits (stable bytes, readable files)."""

    def clean(v: Any) -> Any:
        if isinstance(v, float):
            return five_digits(v)
        if isinstance(v, tuple | list):
            return [clean(x) for x in v]
        return v

    out = {f.name: clean(getattr(params, f.name)) for f in fields(params)}
    if isinstance(params, FogParams) and params.beta > 0:
        out["visibility_m"] = clean(params.visibility)
    return out
