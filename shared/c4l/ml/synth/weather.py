"""Precipitation in front of the lens: rain streaks (motion-blurred drops), snowflakes, drops on the glass."""

from __future__ import annotations

import math

import cv2
import numpy as np

from .optics import rgb3


def rain_streaks(
    shape: tuple[int, int], rng: np.random.Generator, density: float, length: float, angle: float
) -> np.ndarray:
    """(H, W) streak opacity: drops falling during the exposure, longer and wider when nearer the lens."""
    h, w = shape
    n = int(density * h * w)
    near = rng.random(n) ** 3  # most drops are far (short, faint), a few are close
    lengths = length * (0.35 + 1.3 * near)
    tilt = math.radians(angle) + rng.normal(0.0, 0.05, n)
    x0 = rng.uniform(-0.1 * w, 1.1 * w, n)
    y0 = rng.uniform(-0.1 * h, h, n)
    x1, y1 = x0 + lengths * np.sin(tilt), y0 + lengths * np.cos(tilt)
    layer = np.zeros((h, w), np.float32)
    faint = near < 0.5
    for sel, value, thick in ((faint, 0.35, 1), (~faint, 0.7, 1 + int(h >= 300))):
        if sel.any():
            pts = np.stack([np.stack([x0[sel], y0[sel]], 1), np.stack([x1[sel], y1[sel]], 1)], 1)
            # plain lines: the blur below antialiases them at a fraction of LINE_AA's cost
            cv2.polylines(layer, list(np.round(pts * 8).astype(np.int32)), False, value, thick, cv2.LINE_8, 3)
    return cv2.GaussianBlur(layer, (3, 3), 0.6)


def snowflakes(shape: tuple[int, int], rng: np.random.Generator, density: float, size: float) -> np.ndarray:
    """(H, W) flake opacity: many one-pixel far flakes and a few large, defocused near ones."""
    h, w = shape
    n = int(density * h * w)
    layer = np.zeros((h, w), np.float32)
    ys, xs = rng.integers(0, h, n), rng.integers(0, w, n)
    layer[ys, xs] = rng.uniform(0.5, 1.0, n).astype(np.float32)
    layer = cv2.GaussianBlur(layer, (0, 0), 0.7) * 2.2
    big = max(1, n // 25)
    for x, y, r in zip(
        rng.integers(0, w, big), rng.integers(0, h, big), rng.uniform(1.0, 2.5, big) * size, strict=True
    ):
        cv2.circle(layer, (int(x), int(y)), max(1, int(r)), 0.8, -1, cv2.LINE_AA)
    return np.minimum(cv2.GaussianBlur(layer, (0, 0), 0.6 * size), 1.0)


def lens_drops(image: np.ndarray, rng: np.random.Generator, count: int, scale: float) -> np.ndarray:
    """Water drops on the windscreen: blurred, slightly brightened discs (the drop refracts a wide view)."""
    h, w = image.shape[:2]
    out = image
    for _ in range(count):
        r = int(rng.uniform(4, 14) * scale)
        cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
        x0, y0, x1, y1 = max(cx - r, 0), max(cy - r, 0), min(cx + r + 1, w), min(cy + r + 1, h)
        if x1 - x0 < 3 or y1 - y0 < 3:
            continue
        roi = out[y0:y1, x0:x1]
        soft = cv2.GaussianBlur(roi, (0, 0), max(1.0, r / 3)) * np.float32(1.08)
        mask = np.zeros(roi.shape[:2], np.float32)
        cv2.circle(mask, (cx - x0, cy - y0), r, 1.0, -1, cv2.LINE_AA)
        roi += (soft - roi) * rgb3(mask)
    return out
