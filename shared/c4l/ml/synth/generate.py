"""Datasets in memory: per-image seeding, the mixed-domain quota, and the sample stream."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from .render import render
from .sample import SynthSample
from .scene import sample_scene
from .spec import DEFAULT_SIZE, DOMAINS, MIXED, check_request

# Keys that make datasets of different domains with the same seed hold different scenes (no leakage between
# a clear training set and a fog test set). Append only: changing a key changes every dataset of it.
DOMAIN_KEYS: dict[str, int] = {d: i for i, d in enumerate((*DOMAINS, MIXED))}


def image_seed(domain: str, seed: int, index: int) -> np.random.SeedSequence:
    """Seed of image `index`: depends on (domain, seed, index) only, so image i is the same for any n."""
    return np.random.SeedSequence(entropy=[seed, DOMAIN_KEYS[domain]], spawn_key=(index,))


def mixed_domains(n: int, seed: int, mix: dict[str, float]) -> list[str]:
    """The domain of each of n images: exact quotas (largest remainder of n * p), then a seeded shuffle."""
    raw = {d: n * mix.get(d, 0.0) for d in DOMAINS}
    counts = {d: math.floor(v) for d, v in raw.items()}
    short = n - sum(counts.values())
    for d in sorted(DOMAINS, key=lambda d: (-(raw[d] - counts[d]), DOMAINS.index(d)))[:short]:
        counts[d] += 1
    order = [d for d in DOMAINS for _ in range(counts[d])]
    rng = np.random.default_rng(
        np.random.SeedSequence(entropy=[seed, DOMAIN_KEYS[MIXED]], spawn_key=(2**31,))
    )
    return [order[i] for i in rng.permutation(n)]


def sample_at(domain: str, seed: int, index: int, size: tuple[int, int], image_domain: str) -> SynthSample:
    """Image `index` of the dataset (domain, seed), rendered in `image_domain` (differs only for mixed)."""
    scene_seq, render_seq = image_seed(domain, seed, index).spawn(2)
    scene = sample_scene(np.random.default_rng(scene_seq), size)
    sample = render(
        scene, image_domain, np.random.default_rng(render_seq), file_name=f"{domain}_{index:06d}.png"
    )
    sample.meta.update(seed=seed, index=index)
    return sample


def iter_samples(
    domain: str, n: int, seed: int, size: tuple[int, int] = DEFAULT_SIZE, mix: dict[str, float] | None = None
) -> Iterator[SynthSample]:
    """Stream the n samples of a dataset (validated first; nothing is drawn for a bad request)."""
    size, weights = check_request(domain, n, size, mix, seed)
    domains = mixed_domains(n, seed, weights) if weights is not None else [domain] * n
    for i, image_domain in enumerate(domains):
        yield sample_at(domain, seed, i, size, image_domain)


def generate(
    domain: str, n: int, seed: int, size: tuple[int, int] = DEFAULT_SIZE, mix: dict[str, float] | None = None
) -> list[SynthSample]:
    """n samples of `domain` ("mixed": weights `mix`, default DEFAULT_MIX); same arguments, same pixels."""
    return list(iter_samples(domain, n, seed, size, mix))
