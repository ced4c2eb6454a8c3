"""Core sets D_core: initial selection (random, uncertainty, diverse) and accepting proposals, budgeted."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from numbers import Integral
from typing import Any, Literal

import numpy as np

STRATEGIES: tuple[str, ...] = ("random", "uncertainty", "diverse")


@dataclass(frozen=True)
class Member:
    """One core-set image: its scenario, its σ (None if never scored), its provenance (proposal, model, τ)."""

    image_id: int
    scenario: str | None
    sigma: float | None
    source: dict[str, Any] = field(hash=False)  # excluded from the hash: a dict is unhashable

    def __post_init__(self) -> None:
        if isinstance(self.image_id, bool) or not isinstance(self.image_id, Integral):
            raise ValueError(f"image_id must be an integer, got {self.image_id!r}")
        if self.sigma is not None and not math.isfinite(self.sigma):
            raise ValueError(f"image {self.image_id}: sigma must be finite or None, got {self.sigma}")


def k_center_greedy(embeddings: np.ndarray, k: int, *, seed: int = 0) -> list[int]:
    """k-center greedy on L2-normalised v_i: seeded start, then add argmax_i min_{j∈S} (1 − v_i·v_j)."""
    x = np.asarray(embeddings, dtype=np.float32)
    if x.ndim != 2:
        raise ValueError(f"embeddings must be a 2-D array [n, d], got shape {x.shape}")
    n = len(x)
    if not 0 <= k <= n:
        raise ValueError(f"k must be between 0 and the {n} embeddings, got {k}")
    if k == 0:
        return []
    if not np.isfinite(x).all():
        raise ValueError("embeddings contain NaN or inf")
    norms = np.linalg.norm(x, axis=1, keepdims=True)
    x = x / np.where(norms > 0, norms, 1.0)  # a zero row stays zero: cosine distance 1 to every other row

    first = int(np.random.default_rng(seed).integers(n))
    selected = [first]
    min_dist = 1.0 - x @ x[first]
    min_dist[first] = -np.inf  # chosen rows never win again, even against exact duplicates at distance 0
    for _ in range(k - 1):
        nxt = int(np.argmax(min_dist))  # ties: lowest index
        selected.append(nxt)
        np.minimum(min_dist, 1.0 - x @ x[nxt], out=min_dist)
        min_dist[nxt] = -np.inf
    return selected


def select_initial(
    strategy: Literal["random", "uncertainty", "diverse"],
    ids: Sequence[int],
    size: int,
    *,
    seed: int,
    sigmas: Sequence[float] | None = None,
    embeddings: np.ndarray | None = None,
) -> list[int]:
    """D_core(1): `size` ids by seeded shuffle, by highest σ (seeded order on ties), or by k-center greedy."""
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown core-set strategy {strategy!r}; known: {', '.join(STRATEGIES)}")
    ids = list(ids)
    if len(set(ids)) != len(ids):
        raise ValueError("ids contain duplicates")
    if not 0 <= size <= len(ids):
        raise ValueError(f"core-set size must be between 0 and the {len(ids)} candidate images, got {size}")
    rng = np.random.default_rng(seed)

    if strategy == "random":
        return [ids[i] for i in rng.permutation(len(ids))[:size]]
    if strategy == "uncertainty":
        if sigmas is None or len(sigmas) != len(ids):
            raise ValueError("strategy 'uncertainty' needs one sigma per id")
        sig = np.asarray(sigmas, dtype=np.float64)
        if not np.isfinite(sig).all():
            raise ValueError("sigmas contain NaN or inf")
        # σ takes few values (multiples of 1/N): a seeded random rank breaks ties instead of favouring low ids
        tie_rank = rng.permutation(len(ids))
        order = np.lexsort((tie_rank, -sig))
        return [ids[i] for i in order[:size]]
    if embeddings is None or len(embeddings) != len(ids):
        raise ValueError("strategy 'diverse' needs one embedding row per id")
    return [ids[i] for i in k_center_greedy(embeddings, size, seed=seed)]


def _check_budget(budget: dict[str, int]) -> None:
    for scenario, quota in budget.items():
        if isinstance(quota, bool) or not isinstance(quota, Integral) or quota < 0:
            raise ValueError(f"budget for scenario {scenario!r} must be an integer >= 0, got {quota!r}")


def accept_proposal(
    current: list[Member], additions: list[Member], *, budget: dict[str, int] | None
) -> list[Member]:
    """D_core(t+1) = current ∪ additions, each budgeted scenario then trimmed to its quota, lowest σ first.

    Union: members keep their order, additions follow in theirs; an image already present (in current or
    earlier in additions) keeps its first Member, so its original provenance and σ. Budget: for each
    scenario s in budget with more than budget[s] members, evict by ascending σ (σ None counts as 0: an
    unscored image shows no uncertainty); among equal σ the member that joined last goes first, so an
    accepted version changes as little as possible. Scenarios not in budget are not limited. Inputs are
    never modified.
    """
    seen: set[int] = set()
    for member in current:
        if member.image_id in seen:
            raise ValueError(f"current core set lists image {member.image_id} twice")
        seen.add(member.image_id)
    union = list(current)
    for member in additions:
        if member.image_id not in seen:
            seen.add(member.image_id)
            union.append(member)
    if not budget:
        return union

    _check_budget(budget)
    evicted: set[int] = set()  # positions in union
    for scenario, quota in budget.items():
        positions = [i for i, m in enumerate(union) if m.scenario == scenario]
        excess = len(positions) - quota
        if excess <= 0:
            continue
        # ascending σ, then descending position (joined last = evicted first)
        positions.sort(key=lambda i: (union[i].sigma or 0.0, -i))
        evicted.update(positions[:excess])
    return [m for i, m in enumerate(union) if i not in evicted]
