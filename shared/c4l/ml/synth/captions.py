"""Captions: the domain in several phrasings a CLIP prompt would use, plus what is on the road."""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .scene import SceneObject

NUMBERS = (
    "no",
    "a",
    "two",
    "three",
    "four",
    "five",
    "six",
    "seven",
    "eight",
    "nine",
    "ten",
    "eleven",
    "twelve",
)

# (singular, plural) per counted noun, in the order captions list them
NOUNS = {
    "car": ("car", "cars"),
    "van": ("van", "vans"),
    "truck": ("truck", "trucks"),
    "bus": ("bus", "buses"),
    "pedestrian": ("pedestrian", "pedestrians"),
    "cyclist": ("cyclist", "cyclists"),
}
KIND_NOUN = {
    "sedan": "car",
    "suv": "car",
    "van": "van",
    "truck": "truck",
    "bus": "bus",
    "pedestrian": "pedestrian",
    "cyclist": "cyclist",
}

# {c}: content ("two cars and a pedestrian"), {r}: "road" or "street"
TEMPLATES: dict[str, tuple[str, ...]] = {
    "clear": (
        "a photo of a {r} on a clear day with {c}",
        "a sunny {r} with {c}",
        "{c} on a {r} in bright daylight",
        "a {r} in clear weather with good visibility and {c}",
        "a clear sunny day, {c} on the {r}",
    ),
    # fog by degree (FOG_DEGREES): the caption names how thick the fog is, so the text side learns a scale
    "fog_light": (
        "a {r} in light haze with {c}",
        "a hazy {r} in thin mist with {c}",
        "{c} on a {r} in light haze",
        "a photo of a {r} in light haze and mist with {c}",
    ),
    "fog_moderate": (
        "a photo of a {r} in fog with {c}",
        "a foggy {r} with {c}",
        "{c} on a {r} in moderate fog",
        "a {r} in fog with reduced visibility and {c}",
    ),
    "fog_dense": (
        "a photo of a {r} in dense fog with {c}",
        "a {r} in thick fog with very low visibility and {c}",
        "{c} in dense fog on a {r}",
        "a {r} covered in thick dense fog with {c}",
    ),
    # night glare by degree (GLARE_DEGREES)
    "glare_faint": (
        "a {r} at night with faint glare from headlights and {c}",
        "{c} on a {r} at night with a little glare from street lamps",
        "a photo of a {r} at night with faint light glare, {c}",
    ),
    "glare_strong": (
        "a photo of a {r} at night with glaring headlights and {c}",
        "a {r} at night with strong glare from headlights and street lamps, {c}",
        "light pollution and lens flare on a {r} at night with {c}",
        "{c} at night in the glare of headlights and street lamps",
    ),
    "glare_blinding": (
        "a {r} at night with blinding glare and light pollution, {c}",
        "{c} on a {r} at night, blinded by glaring headlights and lens flare",
        "a photo of a {r} at night with blinding glare from headlights and street lamps, {c}",
    ),
    # a low sun in the lens, by degree
    "sun_glare_faint": (
        "a {r} facing a low sun with faint glare, {c}",
        "{c} on a {r} with a low sun and a little glare",
        "a photo of a {r} with faint sun glare, {c}",
    ),
    "sun_glare_strong": (
        "a {r} facing a low sun with strong glare and lens flare, {c}",
        "{c} on a {r} with glaring low sun and light flare",
        "a photo of a {r} with strong sun glare, {c}",
    ),
    "sun_glare_blinding": (
        "a {r} with blinding sun glare and lens flare, {c}",
        "{c} on a {r} facing a blinding low sun and its glare",
        "a photo of a {r} with blinding sun glare and light flare, {c}",
    ),
    "rain": (
        "a photo of a {r} in heavy rain with {c}",
        "a rainy {r} with wet asphalt and {c}",
        "{c} on a wet {r} in the rain",
        "a {r} in the rain with rain streaks and {c}",
    ),
    "snow": (
        "a photo of a {r} in falling snow with {c}",
        "a snowy {r} with {c}",
        "{c} on a snow-covered {r} during snowfall",
        "a {r} in snow with snowflakes in the air and {c}",
    ),
    "night": (
        "a photo of a dark {r} at night with {c}",
        "a {r} at night in the dark with {c}",
        "{c} on an unlit {r} in the dark of night",
        "a dark night scene on a {r} with {c}",
    ),
}

# Degrees of a corner case, weakest first, with the severity edges between them. Fog: extinction beta (1/m),
# drawn log-uniform in [0.01, 0.12]; the edges are its log-terciles (visibility ~130 m and ~57 m). Glare
# captions follow `glare_strength` (the stray light of the brightest source through the lens), edges at the
# terciles of what LightPollutionParams draws. Glare *severity* is the glare lift instead (what the stray light
# adds to the displayed frame, meta.json's "glare_lift"): captions keyed to the lift were tried and cost
# recall (docs/vlm.md, "Graded confidence").
FOG_DEGREES = ("light", "moderate", "dense")
FOG_EDGES = (0.0229, 0.0524)
GLARE_DEGREES = ("faint", "strong", "blinding")
GLARE_EDGES = (2.63, 2.83)
SUN_EMISSION = 20000.0  # geometric mean of the low sun's emission range (LightPollutionParams)


def _count(n: int, noun: str) -> str:
    singular, plural = NOUNS[noun]
    return f"{NUMBERS[n] if n < len(NUMBERS) else n} {singular if n == 1 else plural}"


def content(objects: list[SceneObject], rng: np.random.Generator) -> str:
    """What is on the road, e.g. "two cars, a bus and a pedestrian"; vehicles are sometimes lumped."""
    counts = {noun: 0 for noun in NOUNS}
    for o in objects:
        counts[KIND_NOUN[o.kind]] += 1
    if not objects:
        return str(rng.choice(["no traffic", "no cars or people", "nobody"]))
    parts = []
    vehicles = sum(counts[k] for k in ("car", "van", "truck", "bus"))
    if vehicles and rng.random() < 0.3:
        singular = "vehicle" if vehicles == 1 else "vehicles"
        parts.append(f"{NUMBERS[vehicles] if vehicles < len(NUMBERS) else vehicles} {singular}")
        nouns = ["pedestrian", "cyclist"]
    else:
        nouns = list(NOUNS)
    parts += [_count(counts[n], n) for n in nouns if counts[n]]
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def caption_set(key: str, objects: list[SceneObject], rng: np.random.Generator) -> list[str]:
    """1-3 distinct captions from template family `key` (a domain, or a degree of one: fog_dense, glare_faint)."""
    templates = TEMPLATES[key]
    k = int(rng.integers(1, 4))
    chosen = rng.choice(len(templates), size=min(k, len(templates)), replace=False)
    what = content(objects, rng)
    road = "street" if rng.random() < 0.35 else "road"
    return [templates[int(i)].format(c=what, r=road) for i in chosen]


def glare_strength(params: Any) -> float:
    """log10 of the stray light of the brightest source: the lens's veil x that source's emission.

    Night: the brighter of lamp and headlight emission. A low sun: the veil x SUN_EMISSION (the sun's own
    emission varies only 4x, and meta.json's "sun" is its position). Reads LightPollutionParams or the
    image's meta.json dict. It picks the caption's degree; how strongly the glare shows is `severity`.
    """
    get = params.get if isinstance(params, Mapping) else lambda key: getattr(params, key)
    source = SUN_EMISSION if get("sun_glare") else max(get("lamp_emission"), get("headlight_emission"))
    return math.log10(max(float(get("veil")) * float(source), 1e-12))


# names how `severity` measures, so a cache of severities taken another way is recognised (c4l.paper.data)
SEVERITY_MEASURE = "fog:beta;light_pollution:glare_lift"


def severity(domain: str, record: Any) -> float | None:
    """How strongly an image shows its corner case: fog beta, glare lift; None for other domains.

    `record` is the image's meta.json record (or the shading's meta: the parameters' names and the shader's
    measurements); a fog record may also be its FogParams. None where the record lacks the value (a meta.json
    written before the glare lift existed).
    """
    get = record.get if isinstance(record, Mapping) else lambda key: getattr(record, key, None)
    value = get("beta") if domain == "fog" else get("glare_lift") if domain == "light_pollution" else None
    return None if value is None else float(value)


def degree(value: float, edges: tuple[float, ...], names: tuple[str, ...]) -> str:
    """The degree whose severity interval holds `value` (edges ascending; a value on an edge goes up)."""
    if len(names) != len(edges) + 1:
        raise ValueError("need one more degree name than edges")
    return names[bisect.bisect_right(edges, value)]


def template_key(domain: str, params: Any) -> str:
    """Template family for a domain and its sampled parameters (fog and glare name their degree)."""
    if domain == "fog":
        return f"fog_{degree(params.beta, FOG_EDGES, FOG_DEGREES)}"
    if domain == "light_pollution":
        kind = "sun_glare" if params.sun_glare else "glare"
        return f"{kind}_{degree(glare_strength(params), GLARE_EDGES, GLARE_DEGREES)}"
    return domain
