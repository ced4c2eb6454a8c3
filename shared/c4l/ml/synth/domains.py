"""The six domains: how each one lights the raster (their parameters are in params.py)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from . import glare, lighting, optics, sensor, weather
from . import materials as mat
from .ground import ground_quads
from .params import (
    ClearParams,
    FogParams,
    LightPollutionParams,
    NightParams,
    Params,
    RainParams,
    SnowParams,
    five_digits,
    rgb_tuple,
)
from .raster import Raster
from .scene import Scene
from .sprites import SHIFT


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
        ghosts = glare.ghosts((h, w), (sx, sy), rgb_tuple(energy), rng, p.ghosts, scale)
        lift = glare.glare_lift(radiance, stray + ghosts, p.gain)
        # stray light, then ghosts: the additions in the order (and so the pixels) of before the lift existed
        cv2.add(radiance, stray, dst=radiance)
        radiance += ghosts
        return {"radiance": radiance, "sun": [round(sx, 1), round(sy, 1)], "lights": [],
                "glare_lift": five_digits(lift)}
    emitters = lighting.street_lamps(raster, tuple(p.lamp * c for c in p.lamp_rgb))
    emitters += lighting.vehicle_emitters(raster, p.headlight, 0.02 * p.tail_emission)
    emitters += lighting.ego_headlights(p.ego)
    ambient = rgb_tuple(np.asarray(p.skyglow) * (p.ambient / max(p.skyglow[0], 1e-3)))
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
    ambient = rgb_tuple(np.asarray((0.75, 0.85, 1.0)) * p.ambient)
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
