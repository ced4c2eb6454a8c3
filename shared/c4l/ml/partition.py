"""Train/val/test partitioning of images: mean partitioning (the paper's M) and a random baseline."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from fractions import Fraction
from itertools import combinations

import numpy as np
from scipy.stats import ks_2samp

SPLITS: tuple[str, ...] = ("train", "val", "test")
DEFAULT_RATIOS: tuple[float, float, float] = (4, 3, 3)


def integer_ratios(ratios: Sequence[float]) -> tuple[int, ...]:
    """Smallest integers with the same proportions as positive ratios, e.g. (0.8, 0.1, 0.1) → (8, 1, 1)."""
    if len(ratios) != len(SPLITS):
        raise ValueError(f"ratios must have {len(SPLITS)} entries (train, val, test), got {len(ratios)}")
    fractions = []
    for r in ratios:
        if isinstance(r, bool) or not isinstance(r, numbers.Real) or not (math.isfinite(r) and r > 0):
            raise ValueError(f"ratios must be positive finite numbers, got {tuple(ratios)}")
        # limit_denominator keeps float noise (0.1 + 0.2) from exploding the block size
        fractions.append(Fraction(float(r)).limit_denominator(1000))
    common = math.lcm(*(f.denominator for f in fractions))
    ints = [int(f * common) for f in fractions]
    divisor = math.gcd(*ints)
    return tuple(i // divisor for i in ints)


def dealing_order(ratios: Sequence[int]) -> list[int]:
    """Split indices for one block, each prefix as proportional as possible: pick argmax_i (k+1)·p_i − c_i."""
    total = sum(ratios)
    counts = [0] * len(ratios)
    order: list[int] = []
    for k in range(total):
        # largest deficit first keeps every prefix's count within one of k·p_i, so partial blocks stay fair
        deficits = [(k + 1) * r / total - c for r, c in zip(ratios, counts, strict=True)]
        best = max(range(len(ratios)), key=lambda i: (deficits[i], -i))
        counts[best] += 1
        order.append(best)
    return order


def split_sizes(n: int, ratios: Sequence[float] = DEFAULT_RATIOS) -> dict[str, int]:
    """Split sizes both partitions give n items: exact ratios per full block, dealing order for the rest."""
    ints = integer_ratios(ratios)
    full, rest = divmod(n, sum(ints))
    sizes = [full * r for r in ints]
    for split in dealing_order(ints)[:rest]:
        sizes[split] += 1
    return dict(zip(SPLITS, sizes, strict=True))


def mean_partition(
    confidences: Sequence[float], *, ratios: Sequence[float] = DEFAULT_RATIOS, seed: int
) -> list[str]:
    """Sort by C, cut into blocks of sum(ratios), deal each block's split labels by a seeded shuffle.

    The last partial block of m items receives the first m labels of the dealing order (see `dealing_order`),
    shuffled the same way, so split sizes are exact when n divides by sum(ratios) and within one otherwise.
    Returns one of "train" / "val" / "test" per input index.
    """
    ints = integer_ratios(ratios)
    block = sum(ints)
    scores = np.asarray(confidences, dtype=np.float64)
    if scores.ndim != 1 or not np.all(np.isfinite(scores)):
        raise ValueError("confidences must be a flat sequence of finite numbers")
    # stable sort: ties keep input order, so the same inputs and seed always give the same splits
    ranked = np.argsort(scores, kind="stable")
    rng = np.random.default_rng(seed)
    order = np.asarray(dealing_order(ints))
    labels = np.empty(len(scores), dtype=np.int64)
    for start in range(0, len(ranked), block):
        members = ranked[start : start + block]
        labels[members] = rng.permutation(order[: len(members)])
    return [SPLITS[i] for i in labels]


def random_partition(n: int, *, ratios: Sequence[float] = DEFAULT_RATIOS, seed: int) -> list[str]:
    """Baseline: a seeded shuffle of split labels, with the same split sizes as `mean_partition`."""
    if n < 0:
        raise ValueError(f"n must be non-negative, got {n}")
    sizes = split_sizes(n, ratios)
    labels = np.repeat(np.arange(len(SPLITS)), [sizes[s] for s in SPLITS])
    labels = np.random.default_rng(seed).permutation(labels)
    return [SPLITS[i] for i in labels]


def _summary(values: np.ndarray) -> dict[str, float | int | None]:
    """Count, mean and quartiles of one split's confidences (None where the split is empty)."""
    if values.size == 0:
        return {"count": 0, "mean": None, "min": None, "q1": None, "median": None, "q3": None, "max": None}
    q = np.quantile(values, [0.0, 0.25, 0.5, 0.75, 1.0])
    return {
        "count": int(values.size),
        "mean": float(values.mean()),
        "min": float(q[0]),
        "q1": float(q[1]),
        "median": float(q[2]),
        "q3": float(q[3]),
        "max": float(q[4]),
    }


def split_statistics(confidences: Sequence[float], splits: Sequence[str]) -> dict[str, dict]:
    """Per split count, mean and quartiles; two-sample KS statistic and p-value between each pair of splits.

    Returns {"splits": {name: summary}, "ks": {"train/val": {"statistic", "pvalue"}, ...}}; JSON-able.
    """
    scores = np.asarray(confidences, dtype=np.float64)
    names = np.asarray(splits)
    if scores.shape != names.shape:
        raise ValueError(f"{len(scores)} confidences but {len(names)} split labels")
    unknown = set(names.tolist()) - set(SPLITS)
    if unknown:
        raise ValueError(f"unknown split label(s): {sorted(unknown)}")
    by_split = {s: scores[names == s] for s in SPLITS}
    ks: dict[str, dict[str, float | None]] = {}
    for a, b in combinations(SPLITS, 2):
        if by_split[a].size and by_split[b].size:
            result = ks_2samp(by_split[a], by_split[b])
            ks[f"{a}/{b}"] = {"statistic": float(result.statistic), "pvalue": float(result.pvalue)}
        else:
            ks[f"{a}/{b}"] = {"statistic": None, "pvalue": None}
    return {"splits": {s: _summary(v) for s, v in by_split.items()}, "ks": ks}


def mean_ks(stats: dict[str, dict]) -> float:
    """Mean KS statistic over the split pairs of `split_statistics` output (NaN if none is defined)."""
    values = [v["statistic"] for v in stats["ks"].values() if v["statistic"] is not None]
    return float(np.mean(values)) if values else float("nan")
