"""Image formation after the scene: atmospheric scattering, lens glare (bloom, streaks, ghosts), sensor."""

from __future__ import annotations

import functools

import cv2
import numpy as np

_NOISE_BANK = 1 << 21


def rgb3(plane: np.ndarray) -> np.ndarray:
    """(H, W) plane as an (H, W, 3) image; same-shape numpy ops are far faster than (H, W, 1) broadcasts."""
    return cv2.merge([plane, plane, plane])


def _scalar(rgb: tuple[float, ...] | np.ndarray) -> tuple[float, float, float, float]:
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 0.0)


def mul_rgb(image: np.ndarray, rgb: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """Per-channel scaling; numpy's broadcast over a trailing axis of 3 is ~10x slower than OpenCV here."""
    return cv2.multiply(image, _scalar(rgb))


def scatter(radiance: np.ndarray, depth: np.ndarray, beta: float, airlight: tuple[float, ...]) -> np.ndarray:
    """Koschmieder's model: I = J * t + A * (1 - t), t = exp(-beta * d), on the per-pixel distance d (m)."""
    t = rgb3(np.exp(depth * np.float32(-beta)))
    a = _scalar(airlight)
    out = cv2.subtract(radiance, a)
    out *= t
    return cv2.add(out, a, dst=out)


def sky_gradient(
    height: int, width: int, horizon: float, low: tuple[float, ...], high: tuple[float, ...]
) -> np.ndarray:
    """Sky radiance: `low` at the horizon blending to `high` at the top of the frame, (height, width, 3)."""
    rows = np.clip((horizon - np.arange(height, dtype=np.float32)) / max(horizon, 1.0), 0.0, 1.0) ** 0.7
    lo, hi = np.asarray(low, np.float32), np.asarray(high, np.float32)
    col = lo[None, :] + rows[:, None] * (hi - lo)[None, :]
    return np.repeat(col[:, None, :], width, axis=1)


def _down(image: np.ndarray) -> np.ndarray:
    """Half resolution, energy-preserving average (INTER_AREA)."""
    h, w = image.shape[:2]
    return cv2.resize(image, (max(w // 2, 1), max(h // 2, 1)), interpolation=cv2.INTER_AREA)


def _up(image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear upsample to (h, w)."""
    return cv2.resize(image, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


@functools.lru_cache(maxsize=512)
def _star_kernel(rays: int, length: int, angle_deg: int, ring: int) -> np.ndarray:
    """Diffraction star (aperture blades) with 1/r falloff along each ray, plus an optional halo ring."""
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


def glare(
    emission: np.ndarray,
    scale: float,
    bloom: float,
    rays: int = 0,
    length: int = 0,
    angle: float = 0.0,
    ring: int = 0,
    threshold: float = 3.0,
    streak_energy: float = 0.15,
) -> np.ndarray:
    """Lens glare of an emission map: bloom (core, halo, veil) plus flare streaks and halo rings.

    The point-spread is heavy-tailed: Gaussians of sigma 1.2 / 5 / 18 px (times `scale`) with weights
    0.5 / 0.3 / 0.2 of `bloom`. Streaks carry `streak_energy` of the light above `threshold` along a
    `rays`-blade diffraction star with 1/r falloff over `length` px. All of it is computed at half
    resolution or below and upsampled once: glare is smooth, and full-resolution passes dominate the cost.
    """
    h, w = emission.shape[:2]
    half = _down(emission)
    shape = half.shape[:2]
    out = cv2.GaussianBlur(half, (0, 0), 0.6 * scale) * np.float32(0.5 * bloom)
    out += cv2.GaussianBlur(half, (0, 0), 2.5 * scale) * np.float32(0.3 * bloom)
    eighth = _down(_down(half))
    out += _up(cv2.GaussianBlur(eighth, (0, 0), 2.25 * scale), shape) * np.float32(0.2 * bloom)
    if rays and length > 0:
        bright = np.maximum(half - np.float32(threshold / 4.0), 0.0)  # a source's energy spreads over 4 px
        colour = bright.reshape(-1, 3).sum(axis=0)
        if colour.sum() > 0:
            quarter = _down(cv2.cvtColor(bright, cv2.COLOR_RGB2GRAY))
            kernel = _star_kernel(rays, max(length // 4, 2), int(angle) % 180 // 3 * 3, ring // 4)
            star = cv2.filter2D(
                quarter, -1, kernel * np.float32(4.0 * streak_energy), borderType=cv2.BORDER_CONSTANT
            )
            out += mul_rgb(rgb3(_up(star, shape)), colour / float(colour.max()))
    return _up(out, (h, w))


def ghosts(
    shape: tuple[int, int], source: tuple[float, float], rng: np.random.Generator, count: int, scale: float
) -> np.ndarray:
    """Lens ghosts: soft coloured discs on the line from the source through the image centre (and beyond)."""
    h, w = shape
    layer = np.zeros((h, w, 3), np.float32)
    sx, sy = source
    for _ in range(count):
        t = rng.uniform(0.25, 1.3)  # 0.5 is the image centre, 1.0 the source mirrored through it
        x, y = sx + t * 2 * (0.5 * w - sx), sy + t * 2 * (0.5 * h - sy)
        radius = max(1, int(rng.uniform(3, 20) * scale))
        colour = tuple(float(c) for c in rng.uniform(0.02, 0.12, 3))
        cv2.circle(layer, (int(x), int(y)), radius, colour, -1, cv2.LINE_AA)
    return cv2.GaussianBlur(layer, (0, 0), 1.5 * scale)


@functools.lru_cache(maxsize=1)
def _noise_bank() -> np.ndarray:
    """A fixed bank of standard normal samples; slicing it is 30x cheaper than fresh draws per frame."""
    return np.random.default_rng(0x5EED).standard_normal(_NOISE_BANK, dtype=np.float32)


def gaussian_noise(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Standard normal noise of `shape`, cut from the bank at random offsets (deterministic given rng)."""
    bank = _noise_bank()
    size = int(np.prod(shape))
    parts, left = [], size
    while left > 0:
        take = min(left, _NOISE_BANK // 2)
        start = int(rng.integers(0, _NOISE_BANK - take))
        parts.append(bank[start : start + take])
        left -= take
    flat = parts[0] if len(parts) == 1 else np.concatenate(parts)
    return flat.reshape(shape)


def sensor(
    radiance: np.ndarray, gain: float, read_noise: float, shot_noise: float, rng: np.random.Generator
) -> np.ndarray:
    """Exposure, Poisson-Gaussian noise (variance read^2 + shot * signal), clipping and 8-bit quantisation."""
    signal = radiance * np.float32(gain)
    # noise before clipping: a pixel far above full well stays saturated, as on a real sensor
    sigma = np.sqrt(np.clip(signal, 0.0, 1.0) * np.float32(shot_noise) + np.float32(read_noise**2))
    signal += sigma * gaussian_noise(signal.shape, rng)
    np.clip(signal, 0.0, 1.0, out=signal)
    return cv2.convertScaleAbs(signal, alpha=255.0)
