"""Captions: the domain in several phrasings a CLIP prompt would use, plus what is on the road."""

from __future__ import annotations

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
    "fog_dense": (
        "a photo of a {r} in dense fog with {c}",
        "a foggy {r} with low visibility and {c}",
        "{c} in thick fog on a {r}",
        "a {r} covered in thick fog and haze with {c}",
    ),
    "fog_light": (
        "a {r} in light fog with {c}",
        "a hazy, foggy {r} with {c}",
        "{c} on a misty {r} in fog",
        "a photo of a {r} in fog with {c}",
    ),
    "light_pollution": (
        "a photo of a {r} at night with glaring headlights and {c}",
        "a {r} at night with glaring headlights and street lamps, {c}",
        "light pollution and lens flare on a {r} at night with {c}",
        "{c} at night in the glare of headlights and street lamps",
        "a night {r} with bright glare and light pollution, {c}",
    ),
    "sun_glare": (
        "a {r} with blinding sun glare and lens flare, {c}",
        "{c} on a {r} facing a low sun with strong glare",
        "a photo of a {r} with glaring low sun and light flare, {c}",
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

DENSE_FOG_BETA = 0.04  # visibility under ~75 m: captions say "dense fog", above they say "light fog" / "haze"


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
    """1-3 distinct captions from template family `key` (a domain, or fog_dense / fog_light / sun_glare)."""
    templates = TEMPLATES[key]
    k = int(rng.integers(1, 4))
    chosen = rng.choice(len(templates), size=min(k, len(templates)), replace=False)
    what = content(objects, rng)
    road = "street" if rng.random() < 0.35 else "road"
    return [templates[int(i)].format(c=what, r=road) for i in chosen]


def template_key(domain: str, params: Any) -> str:
    """Template family for a domain and its sampled parameters."""
    if domain == "fog":
        return "fog_dense" if params.beta >= DENSE_FOG_BETA else "fog_light"
    if domain == "light_pollution" and params.sun_glare:
        return "sun_glare"
    return domain
