"""Image formation between the scene and the lens: atmospheric scattering, sky radiance, and fast RGB helpers.

Lens stray light is in `glare`, the camera behind the lens in `sensor`.
"""

from __future__ import annotations

import cv2
import numpy as np


def rgb3(plane: np.ndarray) -> np.ndarray:
    """(H, W) plane as an (H, W, 3) image; same-shape numpy ops are far faster than (H, W, 1) broadcasts.

    A grey-to-RGB conversion copies the plane into each channel, as a merge of three would, at half its cost.
    """
    return cv2.cvtColor(plane, cv2.COLOR_GRAY2RGB)


def _scalar(rgb: tuple[float, ...] | np.ndarray) -> tuple[float, float, float, float]:
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 0.0)


def mul_rgb(image: np.ndarray, rgb: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """Per-channel scaling; numpy's broadcast over a trailing axis of 3 is ~10x slower than OpenCV here."""
    return cv2.multiply(image, _scalar(rgb))


def blend_towards(radiance: np.ndarray, weight: np.ndarray, value: float) -> None:
    """radiance += weight * (value - radiance) in place, for an (H, W) weight: r (1 - w) + value w."""
    cv2.multiply(radiance, rgb3(np.float32(1.0) - weight), dst=radiance)
    cv2.add(radiance, rgb3(weight * np.float32(value)), dst=radiance)


def transmittance(depth: np.ndarray, beta: float) -> np.ndarray:
    """(H, W, 3) t = exp(-beta * d) of the per-pixel distance d (m), floored at exp(-80).

    The floor changes no output value (t * J < 1e-34) but keeps t out of float32's denormal range, where
    every multiply by it is ~6x slower (fog with beta near 0.1 on 1000 m sky pixels).
    """
    exponent = depth * np.float32(-beta)
    np.maximum(exponent, np.float32(-80.0), out=exponent)
    return rgb3(np.exp(exponent))


def attenuate(radiance: np.ndarray, t: np.ndarray, airlight: tuple[float, ...]) -> np.ndarray:
    """I = J * t + A * (1 - t) for a transmittance map t from `transmittance`."""
    a = _scalar(airlight)
    out = cv2.subtract(radiance, a)
    out *= t
    return cv2.add(out, a, dst=out)


def scatter(radiance: np.ndarray, depth: np.ndarray, beta: float, airlight: tuple[float, ...]) -> np.ndarray:
    """Koschmieder's model: I = J * t + A * (1 - t), t = exp(-beta * d), on the per-pixel distance d (m)."""
    return attenuate(radiance, transmittance(depth, beta), airlight)


def hazed_reflection(
    albedo: np.ndarray,
    factor: np.ndarray,
    rgb: tuple[float, ...],
    depth: np.ndarray,
    beta: float,
    airlight: tuple[float, ...],
    glow: list[np.ndarray] | None = None,
) -> np.ndarray:
    """I = J t + A (1 - t) with J = albedo * factor * rgb (+ glow), t = exp(-beta * d), in two full-frame passes.

    `factor` is a per-pixel (H, W) plane, `rgb` a per-channel light, `glow` three optional (H, W) planes of
    light added to J (wet ground mirroring the sky, snow cover). The same sum as `scatter` on the reflected
    radiance, folded so the per-pixel work runs on single planes (full-frame passes here are memory-bound).
    """
    exponent = depth * np.float32(-beta)
    np.maximum(exponent, np.float32(-80.0), out=exponent)  # see transmittance
    t = np.exp(exponent)
    ft = factor * t
    veiled = np.float32(1.0) - t
    gain = cv2.merge([ft * np.float32(c) for c in rgb[:3]])
    light = [veiled * np.float32(a) for a in airlight[:3]]
    if glow is not None:
        for plane, extra in zip(light, glow, strict=True):
            plane += extra * t
    out = cv2.multiply(albedo, gain)
    return cv2.add(out, cv2.merge(light), dst=out)


def sky_gradient(
    height: int, width: int, horizon: float, low: tuple[float, ...], high: tuple[float, ...]
) -> np.ndarray:
    """Sky radiance: `low` at the horizon blending to `high` at the top of the frame, (height, width, 3)."""
    rows = np.clip((horizon - np.arange(height, dtype=np.float32)) / max(horizon, 1.0), 0.0, 1.0) ** 0.7
    lo, hi = np.asarray(low, np.float32), np.asarray(high, np.float32)
    col = lo[None, :] + rows[:, None] * (hi - lo)[None, :]
    return np.repeat(col[:, None, :], width, axis=1)
