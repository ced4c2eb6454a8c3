"""The six domains: each one's physical parameters (sampled per image) and how it lights the raster."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import cv2
import numpy as np

from . import glare, lighting, optics, sensor, weather
from . import materials as mat
from .draws import Draws
from .ground import ground_quads
from .raster import Raster
from .scene import Scene
from .sprites import SHIFT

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


def _rgb(values: np.ndarray | tuple[float, ...]) -> tuple[float, float, float]:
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
            sky_low=_rgb(np.array([0.72, 0.80, 0.92]) * _u(rng, 0.85, 1.0)),
            sky_high=_rgb(np.array([0.22, 0.42, 0.82]) * _u3(rng, 0.8, 1.1)),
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
            airlight=_rgb(grey * _u3(rng, 0.98, 1.02)),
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
            skyglow=_rgb(np.array([1.0, 0.62, 0.3] if sodium else [0.7, 0.72, 0.8]) * _u(rng, 0.08, 0.2)),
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
            airlight=_rgb(np.array([0.96, 0.99, 1.04]) * grey),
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
            airlight=_rgb(np.array([0.97, 0.99, 1.03]) * grey),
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


def _ground_mask(raster: Raster) -> np.ndarray:
    """Road, markings, sidewalk and verge pixels (materials 1..4)."""
    m = raster.material
    return (m >= mat.ROAD) & (m <= mat.VERGE)


def _reflect(albedo: np.ndarray, factor: np.ndarray, rgb: tuple[float, ...] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """albedo * factor * rgb for a per-pixel (H, W) factor and a per-channel rgb, in one full-frame multiply."""
    if rgb[:3] == (1.0, 1.0, 1.0):
        return cv2.multiply(albedo, optics.rgb3(factor))
    return cv2.multiply(albedo, cv2.merge([factor * np.float32(c) for c in rgb[:3]]))


def _shading(raster: Raster, shadow: float, darken: np.ndarray | None = None) -> np.ndarray:
    """(H, W) factor on the albedo by day: texture, contact shadows under road users, optional `darken`."""
    occlusion = np.float32(1.0) - np.float32(shadow) * raster.shadow * _ground_mask(raster)
    occlusion *= raster.texture
    if darken is not None:
        occlusion *= darken
    return occlusion


def _daylight(raster: Raster, light: float, tint: tuple[float, float, float], shadow: float) -> np.ndarray:
    """Albedo under a uniform light with contact/cast shadows darkening the ground under road users."""
    return _reflect(raster.albedo, _shading(raster, shadow), tuple(light * c for c in tint))


def _paint_sky(radiance: np.ndarray, raster: Raster, scene: Scene, low: tuple, high: tuple) -> None:
    """Replace the sky pixels (rows above the horizon only) with a vertical gradient."""
    rows = min(int(math.ceil(scene.camera.horizon)) + 1, radiance.shape[0])
    sky = (raster.material[:rows] == mat.SKY).view(np.uint8)
    grad = optics.sky_gradient(rows, radiance.shape[1], scene.camera.horizon, low, high)
    cv2.copyTo(grad, sky, radiance[:rows])


def shade_clear(raster: Raster, scene: Scene, p: ClearParams, rng: np.random.Generator) -> dict:
    """Sunlit day with hard ground shadows and faint aerial perspective."""
    light = tuple(p.sun * c for c in p.tint)
    hazed = optics.hazed_reflection(raster.albedo, _shading(raster, p.shadow), light, raster.depth, p.beta, p.sky_low)
    _paint_sky(hazed, raster, scene, p.sky_low, p.sky_high)  # after the haze: the sky is not behind any
    return {"radiance": hazed}


def shade_fog(raster: Raster, scene: Scene, p: FogParams, rng: np.random.Generator) -> dict:
    """Overcast day through homogeneous fog: I = J t + A (1 - t); the sky is pure airlight."""
    light = (p.light, p.light, p.light)
    return {
        "radiance": optics.hazed_reflection(
            raster.albedo, _shading(raster, 0.15), light, raster.depth, p.beta, p.airlight
        )
    }


_LENS_DIM = np.ones(256, np.float32)
_LENS_DIM[mat.LAMP] = 0.25  # after dark a lamp lens's light is the emission drawn on top, not reflection


def _night_reflectance(raster: Raster, irradiance: np.ndarray) -> np.ndarray:
    """Textured albedo under `irradiance`, with lamp lenses dimmed (their light is emission, drawn on top)."""
    factor = cv2.LUT(raster.material, _LENS_DIM)
    factor *= raster.texture
    radiance = _reflect(raster.albedo, factor)
    radiance *= irradiance
    return radiance


def _lens(radiance: np.ndarray, emission: np.ndarray, scale: float, p: LightPollutionParams) -> np.ndarray:
    """Put 1 - veil of the sources' light in place in `radiance`; return the veil share as stray light (H, W, 3).

    The caller adds the stray light (after any ghosts), so `glare.glare_lift` can measure what it adds.
    """
    length = max(int(p.streak * emission.shape[1]), 4)
    stray = glare.veiling_glare(
        emission,
        p.veil * (1.0 - (p.ghost_share if p.sun_glare else 0.0)),
        scale,
        p.rays,
        length,
        p.streak_angle,
        int(0.35 * length) if p.ring else 0,
        p.streak_share,
    )
    cv2.scaleAdd(emission, 1.0 - p.veil, radiance, dst=radiance)
    return stray


def _sun_position(raster: Raster, scene: Scene, rng: np.random.Generator) -> tuple[float, float]:
    """A sky pixel just above the horizon (a low sun), falling back to any sky pixel."""
    h, w = raster.material.shape
    top = max(int(scene.camera.horizon - 0.2 * h), 0)
    band = raster.material[top : max(int(scene.camera.horizon), top + 1)] == mat.SKY
    ys, xs = np.nonzero(band)
    if len(xs) == 0:
        ys, xs = np.nonzero(raster.material == mat.SKY)
        top = 0
    if len(xs) == 0:
        return 0.5 * w, 0.0
    i = int(rng.integers(len(xs)))
    return float(xs[i]) + 0.5, float(ys[i] + top) + 0.5


def shade_light_pollution(
    raster: Raster, scene: Scene, p: LightPollutionParams, rng: np.random.Generator
) -> dict:
    """Glaring night (lamps, headlights, lit windows, bloom, streaks, skyglow), or a low sun in the lens."""
    h, w = raster.zbuf.shape
    scale = w / 320.0
    cam = scene.camera
    if p.sun_glare:
        radiance = _daylight(raster, p.ambient, (1.0, 0.85, 0.65), 0.2)
        _paint_sky(radiance, raster, scene, (1.0, 0.8, 0.55), (0.35, 0.45, 0.7))
        sx, sy = _sun_position(raster, scene, rng)
        emission = np.zeros((h, w, 3), np.float32)
        sun_rgb = (p.sun, 0.9 * p.sun, 0.7 * p.sun)
        cv2.circle(emission, (int(sx * 8), int(sy * 8)), int(max(2.0, 0.012 * w) * 8), sun_rgb, -1, cv2.LINE_AA, 3)
        stray = _lens(radiance, emission, scale, p)
        energy = np.asarray(cv2.sumElems(emission)[:3]) * (p.veil * p.ghost_share)
        ghosts = glare.ghosts((h, w), (sx, sy), _rgb(energy), rng, p.ghosts, scale)
        lift = glare.glare_lift(radiance, stray + ghosts, p.gain)
        # stray light, then ghosts: the additions in the order (and so the pixels) of before the lift existed
        cv2.add(radiance, stray, dst=radiance)
        radiance += ghosts
        return {"radiance": radiance, "sun": [round(sx, 1), round(sy, 1)], "lights": [],
                "glare_lift": five_digits(lift)}
    emitters = lighting.street_lamps(raster, tuple(p.lamp * c for c in p.lamp_rgb))
    emitters += lighting.vehicle_emitters(raster, p.headlight, 0.02 * p.tail_emission)
    emitters += lighting.ego_headlights(p.ego)
    ambient = _rgb(np.asarray(p.skyglow) * (p.ambient / max(p.skyglow[0], 1e-3)))
    radiance = _night_reflectance(raster, lighting.irradiance(raster, cam, emitters, ambient))
    lighting.add_lit_windows(
        radiance, raster, (p.window_emission, 0.8 * p.window_emission, 0.5 * p.window_emission)
    )
    _paint_sky(radiance, raster, scene, p.skyglow, (0.01, 0.012, 0.03))
    radiance = optics.scatter(radiance, raster.depth, p.beta, p.skyglow)
    sources = {
        "street_lamp": tuple(p.lamp_emission * c for c in p.lamp_rgb),
        "headlight": (p.headlight_emission, p.headlight_emission, 0.92 * p.headlight_emission),
        "tail_light": (p.tail_emission, 0.06 * p.tail_emission, 0.04 * p.tail_emission),
    }
    # each lamp dimmed by the haze over its own distance, then through the lens (windows are too dim to glare)
    stray = _lens(radiance, lighting.draw_sources((h, w), raster, sources, beta=p.beta), scale, p)
    lift = glare.glare_lift(radiance, stray, p.gain)
    cv2.add(radiance, stray, dst=radiance)
    return {"radiance": radiance, "lights": _lights_meta(raster), "glare_lift": five_digits(lift)}



def shade_night(raster: Raster, scene: Scene, p: NightParams, rng: np.random.Generator) -> dict:
    """Moonlit dark night lit by the camera car's low beams; lamps are dim points that never saturate."""
    h, w = raster.zbuf.shape
    emitters = lighting.vehicle_emitters(raster, p.headlight, 0.0) + lighting.ego_headlights(p.ego)
    ambient = _rgb(np.asarray((0.75, 0.85, 1.0)) * p.ambient)
    radiance = _night_reflectance(raster, lighting.irradiance(raster, scene.camera, emitters, ambient))
    e = p.lamp_emission
    radiance += lighting.draw_sources(
        (h, w), raster, {"headlight": (e, e, 0.92 * e), "tail_light": (e, 0.08 * e, 0.05 * e)}
    )
    lighting.add_lit_windows(
        radiance, raster, (p.window_emission, 0.8 * p.window_emission, 0.5 * p.window_emission)
    )
    _paint_sky(radiance, raster, scene, (0.02, 0.025, 0.045), (0.004, 0.005, 0.012))
    return {"radiance": radiance, "lights": _lights_meta(raster)}


def shade_rain(raster: Raster, scene: Scene, p: RainParams, rng: np.random.Generator) -> dict:
    """Overcast rain: wet ground darkens and mirrors the sky, spray haze, streaks, drops on the windscreen."""
    h, w = raster.zbuf.shape
    # wet ground: darker (water fills the texture) and mirroring the overcast sky
    wet = _ground_mask(raster).astype(np.float32) * np.float32(p.wet)
    factor = _shading(raster, 0.2, np.float32(1.0) - np.float32(0.45) * wet)
    light = tuple(p.light * c for c in (0.95, 0.98, 1.03))
    mirror = [wet * np.float32(0.3 * c) for c in p.airlight]
    radiance = optics.hazed_reflection(raster.albedo, factor, light, raster.depth, p.beta, p.airlight, mirror)
    streak = weather.rain_streaks((h, w), rng, p.density, p.length * h, p.angle)
    optics.blend_towards(radiance, streak * np.float32(0.5), 0.85)
    if p.drops:
        radiance = weather.lens_drops(radiance, rng, p.drops, w / 320.0)
    return {"radiance": radiance}


def _tyre_tracks(raster: Raster, scene: Scene) -> np.ndarray:
    """(H, W) uint8 mask: road pixels on the wheel paths of each lane, where traffic has cleared the snow.

    The paths are 0.6 m ground strips 0.8 m either side of each lane's centre, drawn as ground polygons.
    """
    cam, road = scene.camera, scene.road
    centres = np.array([road.lane_centre(lane) + side for lane in range(road.lanes) for side in (-0.8, 0.8)])
    near = cam.focal * cam.mount / max(cam.height - cam.horizon, 1.0) * 0.6
    tracks = np.zeros(raster.zbuf.shape, np.uint8)
    # a filled polygon keeps its edge pixels: 0.28 m half-width covers what 0.3 m did by pixel centres
    cv2.fillPoly(tracks, ground_quads(cam, centres - 0.28, centres + 0.28, near, 3000.0), 1, cv2.LINE_8, SHIFT)
    return tracks & (raster.material == mat.ROAD).view(np.uint8)


# snow cover by material, as a share of the frame's `cover` (sidewalk, verge), `road_cover` or foliage's
_ON_COVER = np.zeros(256, np.float32)
_ON_COVER[[mat.SIDEWALK, mat.VERGE]] = 1.0
_ON_ROAD = np.zeros(256, np.float32)
_ON_ROAD[[mat.ROAD, mat.MARKING]] = 1.0
_ON_COVER[mat.FOLIAGE] = 0.45


def shade_snow(raster: Raster, scene: Scene, p: SnowParams, rng: np.random.Generator) -> dict:
    """Snowfall: snow-covered ground and trees, bright haze, falling flakes."""
    h, w = raster.zbuf.shape
    table = _ON_COVER * np.float32(p.cover) + _ON_ROAD * np.float32(p.road_cover)
    cover = cv2.LUT(raster.material, table)
    cv2.copyTo(np.full((h, w), 0.1 * p.road_cover, np.float32), _tyre_tracks(raster, scene), cover)
    light = (0.97 * p.light, 0.99 * p.light, 1.04 * p.light)
    bare = (np.float32(1.0) - cover) * raster.texture
    snow = [cover * np.float32(white * c) for white, c in zip((0.9, 0.92, 0.95), light, strict=True)]
    radiance = optics.hazed_reflection(raster.albedo, bare, light, raster.depth, p.beta, p.airlight, snow)
    flakes = weather.snowflakes((h, w), rng, p.density, p.flake * w / 320.0)
    optics.blend_towards(radiance, flakes * np.float32(0.9), 0.95)
    return {"radiance": radiance}


SHADERS = {
    "clear": shade_clear,
    "fog": shade_fog,
    "light_pollution": shade_light_pollution,
    "rain": shade_rain,
    "snow": shade_snow,
    "night": shade_night,
}


def _lights_meta(raster: Raster) -> list[dict]:
    """The visible light sources, for meta.json."""
    return [
        {"kind": li.kind, "u": round(li.u, 1), "v": round(li.v, 1), "z": round(li.z, 2)}
        for li in raster.lights
        if li.visible
    ]


def shade(
    domain: str, raster: Raster, scene: Scene, params: Params, rng: np.random.Generator
) -> tuple[np.ndarray, dict]:
    """Light the raster in `domain` and expose it: (H, W, 3) uint8 RGB and the extra meta of the shading."""
    out = SHADERS[domain](raster, scene, params, rng)
    image = sensor.sensor(out.pop("radiance"), params.gain, params.read_noise, params.shot_noise, rng)
    return image, out
