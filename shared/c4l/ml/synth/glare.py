"""Lens stray light: a few percent of every source's light spread as a veiling halo, streaks and ghosts.

A real lens images most of a source's light where it belongs and scatters a small share, its veiling glare
(ISO 9358's veiling glare index: a few percent for camera lenses), into a wide, heavy-tailed halo. The
functions here return only that stray light, with its energy bookkept, so a caller keeps `1 - veil` of the
source in place and adds these. See docs/drivesynth.md ("Glare and the sensor").
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from . import sensor
from .optics import mul_rgb, rgb3

# Glare spread function: (share of the halo, sigma in px at 320 px width, pyramid level it is blurred at).
# About equal shares per factor of 3 in sigma make the sum fall off roughly as r^-2 between 3 and 100 px, the
# shape of measured glare spread functions; the widest term is the near-uniform veil over the whole frame.
HALO: tuple[tuple[float, float, int], ...] = ((0.2, 2.5, 1), (0.2, 8.0, 2), (0.3, 25.0, 3), (0.3, 80.0, 4))
BORDER = cv2.BORDER_CONSTANT  # light scattered past the sensor's edge is lost, not folded back


def _down(image: np.ndarray) -> np.ndarray:
    """Half resolution, mean-preserving: a level of the pyramid holds 1/4 of the pixels.

    Bilinear at exactly half size averages each 2x2 block, as INTER_AREA does, at a quarter of its cost.
    """
    h, w = image.shape[:2]
    exact = h % 2 == 0 and w % 2 == 0
    return cv2.resize(
        image, (max(w // 2, 1), max(h // 2, 1)), interpolation=cv2.INTER_LINEAR if exact else cv2.INTER_AREA
    )


def _up(image: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Bilinear upsample to (h, w): mean-preserving, so a level's energy is kept."""
    return cv2.resize(image, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


@functools.lru_cache(maxsize=512)
def _star_kernel(rays: int, length: int, angle_deg: int, ring: int) -> np.ndarray:
    """Diffraction star (aperture blades) with 1/r falloff along each ray, plus an optional halo ring; sum 1."""
    size = 2 * length + 1
    k = np.zeros((size, size), np.float32)
    pairs = max(rays // 2, 1)
    angles = np.radians(angle_deg) + np.pi * np.arange(pairs) / pairs
    r = np.arange(1, length + 1, dtype=np.float64)
    weight = np.tile((1.0 / r).astype(np.float32), pairs)
    for sign in (1.0, -1.0):  # each blade pair gives two opposite rays
        x = np.rint(length + sign * r[None, :] * np.cos(angles)[:, None]).astype(int).ravel()
        y = np.rint(length + sign * r[None, :] * np.sin(angles)[:, None]).astype(int).ravel()
        k[y, x] = weight  # rays only meet at the centre, which the source itself covers
    if ring > 0:
        cv2.circle(k, (length, length), min(ring, length), 0.08, 1)
    return k / max(float(k.sum()), 1e-6)


def veiling_glare(
    emission: np.ndarray,
    veil: float,
    scale: float = 1.0,
    rays: int = 0,
    length: int = 0,
    angle: float = 0.0,
    ring: int = 0,
    streak_share: float = 0.0,
) -> np.ndarray:
    """Stray light of an emission map: a share `veil` of its energy, spread by the lens (H, W, 3).

    The halo takes `1 - streak_share` of it over the glare spread function `HALO` (sigmas times `scale`); the
    streaks take `streak_share` along a `rays`-blade diffraction star with 1/r falloff over `length` px (and
    an optional ring of radius `ring`). Each term is blurred at the coarsest pyramid level its width allows
    and the levels are summed coarse to fine, so the cost is about one full-resolution upsample. The result
    sums to `veil * emission.sum()` less what is scattered past the frame.
    """
    h, w = emission.shape[:2]
    levels = [emission]
    for _ in range(max(level for _, _, level in HALO)):
        levels.append(_down(levels[-1]))
    halo = np.float32(veil * (1.0 - streak_share))
    acc = None
    for share, sigma, level in sorted(HALO, key=lambda t: -t[2]):  # coarse to fine
        blurred = cv2.GaussianBlur(levels[level], (0, 0), sigma * scale / 2**level, borderType=BORDER)
        blurred *= np.float32(share) * halo
        if acc is not None:
            blurred += _up(acc, blurred.shape)
        if level == 2 and rays and length > 0 and streak_share > 0:
            blurred += _streaks(levels[2], veil * streak_share, rays, length, angle, ring)
        acc = blurred
    assert acc is not None
    return _up(acc, (h, w))


def _streaks(
    quarter: np.ndarray, energy_share: float, rays: int, length: int, angle: float, ring: int
) -> np.ndarray:
    """Diffraction streaks at quarter resolution, carrying `energy_share` of the light (per channel)."""
    colour = np.asarray(cv2.sumElems(quarter)[:3])
    grey = cv2.cvtColor(quarter, cv2.COLOR_RGB2GRAY)
    total = cv2.sumElems(grey)[0]
    if total <= 0:
        return np.zeros_like(quarter)
    kernel = _star_kernel(rays, max(length // 4, 2), int(angle) % 180 // 3 * 3, ring // 4)
    star = cv2.filter2D(grey, -1, kernel, borderType=BORDER)
    return mul_rgb(rgb3(star), colour * (energy_share / total))


def ghosts(
    shape: tuple[int, int],
    source: tuple[float, float],
    energy: tuple[float, float, float],
    rng: np.random.Generator,
    count: int,
    scale: float,
) -> np.ndarray:
    """Lens ghosts: soft discs on the line from the source through the image centre, together `energy` (RGB).

    Each ghost is a reflection off a pair of lens surfaces; it gets a random share of the energy and a random
    tint. Drawn at half resolution (they are soft) and upsampled.
    """
    h, w = shape
    hh, hw = max(h // 2, 1), max(w // 2, 1)
    layer = np.zeros((hh, hw, 3), np.float32)
    sx, sy = source
    shares = rng.dirichlet(np.ones(count))
    for share in shares.tolist():
        t = rng.uniform(0.25, 1.3)  # 0.5 is the image centre, 1.0 the source mirrored through it
        x, y = sx + t * 2 * (0.5 * w - sx), sy + t * 2 * (0.5 * h - sy)
        radius = max(1.0, rng.uniform(5, 24) * scale)
        tint = rng.uniform(0.4, 1.0, 3)
        # radiance over the disc's full-resolution area (the upsample spreads each half-resolution pixel on 4)
        value = tint * np.asarray(energy) * share / (tint.mean() * np.pi * radius * radius)
        centre, r = (int(x / 2), int(y / 2)), max(1, int(radius / 2))
        cv2.circle(layer, centre, r, tuple(value.tolist()), -1, cv2.LINE_AA)
    return _up(cv2.GaussianBlur(layer, (0, 0), 0.75 * scale), (h, w))


GLARE_LIFT_DOWNSCALE = 4  # the stray light is smooth: a quarter-size frame measures its lift within noise


def glare_lift(radiance: np.ndarray, stray: np.ndarray, gain: float) -> float:
    """How much the lens's stray light brightens the displayed frame: mean display value with it minus without.

    The visible severity of glare (0: none, 1: a white frame). Measured on the noise-free exposure at a
    quarter of the size; the sources' own pixels are in both terms, so only their halo, streaks, ghosts and
    veil count. A parameter such as veil x emission hardly shows in the image (docs/drivesynth.md).
    """
    h, w = radiance.shape[:2]
    size = (max(w // GLARE_LIFT_DOWNSCALE, 1), max(h // GLARE_LIFT_DOWNSCALE, 1))
    without = cv2.resize(radiance, size, interpolation=cv2.INTER_AREA)
    stray_small = cv2.resize(stray, size, interpolation=cv2.INTER_AREA)
    without *= np.float32(gain)
    with_stray = cv2.scaleAdd(stray_small, float(gain), without)
    lifted = sensor.display_codes(with_stray).astype(np.float32) - sensor.display_codes(without)
    return float(lifted.mean()) / 255.0
