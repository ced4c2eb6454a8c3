"""DriveSynth's fixed vocabulary: domains, categories, default mix, size limits, and request checks."""

from __future__ import annotations

import math

import numpy as np

DOMAINS: tuple[str, ...] = ("clear", "fog", "light_pollution", "rain", "snow", "night")
MIXED = "mixed"

CATEGORIES: list[dict[str, object]] = [
    {"id": 1, "name": "vehicle"},
    {"id": 2, "name": "pedestrian"},
    {"id": 3, "name": "cyclist"},
]
CATEGORY_ID: dict[str, int] = {"vehicle": 1, "pedestrian": 2, "cyclist": 3}

# A corner pool as the benchmark uploads it: mostly routine-looking frames, the two corner cases of the
# paper (light pollution, fog) at a fifth each, and the distractors that a VLM must not confuse with them.
DEFAULT_MIX: dict[str, float] = {
    "clear": 0.3,
    "fog": 0.2,
    "light_pollution": 0.2,
    "rain": 0.1,
    "snow": 0.1,
    "night": 0.1,
}

# Below 96x64 the horizon band is a few rows and most objects shrink under the 8 px detector floor.
MIN_SIZE: tuple[int, int] = (96, 64)
MAX_SIZE: tuple[int, int] = (4096, 4096)
DEFAULT_SIZE: tuple[int, int] = (320, 192)

# What (domain, seed, index, size) renders: bumped whenever the same request draws other pixels or labels, so a
# dataset cached on disk (the demo's sets, the benchmark's data) is rendered again rather than reused.
# 2: a light-pollution frame without a street lamp or headlight in view faces a low sun.
RENDER_VERSION = 2


class SynthInputError(ValueError):
    """A generation request that cannot be served; the message says what to fix."""


def check_domain(domain: str) -> None:
    """Raise SynthInputError unless `domain` is one of DOMAINS or "mixed"."""
    if domain not in DOMAINS and domain != MIXED:
        raise SynthInputError(f"unknown domain {domain!r}: use one of {', '.join(DOMAINS + (MIXED,))}")


def check_size(size: tuple[int, int]) -> tuple[int, int]:
    """Return (W, H) as ints, or raise SynthInputError when outside MIN_SIZE..MAX_SIZE."""
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise SynthInputError(f"size must be (width, height), got {size!r}") from None
    if width < MIN_SIZE[0] or height < MIN_SIZE[1]:
        raise SynthInputError(
            f"size {width}x{height} is below the minimum {MIN_SIZE[0]}x{MIN_SIZE[1]}: use a larger --size"
        )
    if width > MAX_SIZE[0] or height > MAX_SIZE[1]:
        raise SynthInputError(
            f"size {width}x{height} is above the maximum {MAX_SIZE[0]}x{MAX_SIZE[1]}: use a smaller --size"
        )
    return width, height


def parse_size(text: str) -> tuple[int, int]:
    """Parse "WxH" (e.g. "320x192") into a checked (W, H)."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise SynthInputError(f"size {text!r} is not WxH: write it like 320x192")
    return check_size((int(parts[0]), int(parts[1])))


def check_count(n: int) -> int:
    """Return n, or raise SynthInputError unless it is a positive integer."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n <= 0:
        raise SynthInputError(f"n must be a positive number of images, got {n!r}")
    return n


def normalise_mix(mix: dict[str, float] | None) -> dict[str, float]:
    """Mix proportions over DOMAINS summing to 1 (DEFAULT_MIX when None); raise on unknown or bad weights."""
    if mix is None:
        mix = DEFAULT_MIX
    unknown = sorted(set(mix) - set(DOMAINS))
    if unknown:
        raise SynthInputError(f"mix names unknown domains {unknown}: use only {', '.join(DOMAINS)}")
    weights = {d: float(mix.get(d, 0.0)) for d in DOMAINS}
    if any(not math.isfinite(w) or w < 0 for w in weights.values()) or sum(weights.values()) <= 0:
        raise SynthInputError(f"mix weights must be finite, >= 0 and not all 0, got {dict(mix)}")
    total = sum(weights.values())
    return {d: w / total for d, w in weights.items()}


def check_seed(seed: int) -> int:
    """Return seed, or raise SynthInputError unless it is an integer >= 0."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise SynthInputError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def check_request(
    domain: str, n: int, size: tuple[int, int], mix: dict[str, float] | None, seed: int = 0
) -> tuple[tuple[int, int], dict[str, float] | None]:
    """Validate a whole request; return the checked size and the normalised mix (None unless mixed)."""
    check_domain(domain)
    check_count(n)
    check_seed(seed)
    checked = check_size(size)
    if domain != MIXED:
        if mix is not None:
            raise SynthInputError(f"a mix only applies to domain {MIXED!r}, not {domain!r}")
        return checked, None
    return checked, normalise_mix(mix)
