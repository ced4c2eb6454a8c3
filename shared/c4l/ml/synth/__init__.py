"""DriveSynth: synthetic street scenes with exact boxes and depth, rendered in physical weather and light.

Domains are made by physics on the scene (fog by I = J t + A (1 - t) on the depth, light pollution by lamps,
headlights, bloom and flare on a low-exposure sensor), never by the augmentation code. See docs/drivesynth.md.
"""

from .generate import generate, iter_samples, mixed_domains
from .params import (
    ClearParams,
    FogParams,
    LightPollutionParams,
    NightParams,
    RainParams,
    SnowParams,
    sample_params,
)
from .raster import MIN_VISIBLE, SKY_DEPTH, rasterize
from .render import render
from .sample import SynthSample
from .scene import Scene, SceneObject, sample_scene
from .spec import (
    CATEGORIES,
    DEFAULT_MIX,
    DEFAULT_SIZE,
    DOMAINS,
    MAX_SIZE,
    MIN_SIZE,
    MIXED,
    RENDER_VERSION,
    SynthInputError,
    check_request,
    parse_size,
)
from .writer import write_dataset

__all__ = [
    "CATEGORIES",
    "DEFAULT_MIX",
    "DEFAULT_SIZE",
    "DOMAINS",
    "MAX_SIZE",
    "MIN_SIZE",
    "MIN_VISIBLE",
    "MIXED",
    "RENDER_VERSION",
    "SKY_DEPTH",
    "ClearParams",
    "FogParams",
    "LightPollutionParams",
    "NightParams",
    "RainParams",
    "Scene",
    "SceneObject",
    "SnowParams",
    "SynthInputError",
    "SynthSample",
    "check_request",
    "generate",
    "iter_samples",
    "mixed_domains",
    "parse_size",
    "rasterize",
    "render",
    "sample_params",
    "sample_scene",
    "write_dataset",
]
