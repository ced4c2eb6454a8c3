"""Mean partitioning keeps the three splits' confidence distributions alike; random is the baseline."""

from __future__ import annotations

import numpy as np
import pytest

from c4l.ml.partition import (
    integer_ratios,
    mean_ks,
    mean_partition,
    random_partition,
    split_sizes,
    split_statistics,
)


def _counts(labels: list[str]) -> tuple[int, int, int]:
    return labels.count("train"), labels.count("val"), labels.count("test")


@pytest.mark.parametrize("n", [0, 10, 20, 100, 1000])
def test_sizes_are_exactly_4_3_3_when_count_divides_by_10(n: int) -> None:
    conf = np.random.default_rng(0).random(n)
    assert _counts(mean_partition(conf, seed=1)) == (4 * n // 10, 3 * n // 10, 3 * n // 10)
    assert _counts(random_partition(n, seed=1)) == (4 * n // 10, 3 * n // 10, 3 * n // 10)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 7, 9, 11, 13, 99, 101, 1003])
@pytest.mark.parametrize("ratios", [(4, 3, 3), (8, 1, 1), (0.7, 0.15, 0.15), (1, 1, 1), (5, 2, 1)])
def test_sizes_are_within_one_of_the_ratios_otherwise(n: int, ratios: tuple[float, ...]) -> None:
    conf = np.random.default_rng(n).random(n)
    counts = _counts(mean_partition(conf, ratios=ratios, seed=3))
    assert sum(counts) == n
    for count, r in zip(counts, ratios, strict=True):
        assert abs(count - n * r / sum(ratios)) < 1.0
    assert counts == _counts(random_partition(n, ratios=ratios, seed=3))
    assert counts == tuple(split_sizes(n, ratios).values())


def test_each_block_of_ten_by_confidence_is_dealt_4_3_3() -> None:
    conf = np.random.default_rng(5).random(200)
    labels = np.asarray(mean_partition(conf, seed=9))
    ranked = labels[np.argsort(conf, kind="stable")]
    for block in ranked.reshape(-1, 10):
        assert _counts(block.tolist()) == (4, 3, 3)


def test_same_seed_same_splits_and_different_seed_differs() -> None:
    conf = np.random.default_rng(1).random(300)
    assert mean_partition(conf, seed=4) == mean_partition(conf, seed=4)
    assert mean_partition(conf, seed=4) != mean_partition(conf, seed=5)
    assert random_partition(300, seed=4) == random_partition(300, seed=4)


def test_ratios_reduce_to_smallest_integers() -> None:
    assert integer_ratios((4, 3, 3)) == (4, 3, 3)
    assert integer_ratios((0.8, 0.1, 0.1)) == (8, 1, 1)
    assert integer_ratios((40, 30, 30)) == (4, 3, 3)


@pytest.mark.parametrize("ratios", [(4, 3, 0), (4, -3, 3), (4, 3), (float("nan"), 1, 1)])
def test_non_positive_or_malformed_ratios_are_rejected(ratios: tuple[float, ...]) -> None:
    with pytest.raises(ValueError, match="ratios"):
        mean_partition([0.5] * 10, ratios=ratios, seed=0)


def test_mean_partition_balances_confidence_better_than_random_over_20_seeds() -> None:
    mean_stats, random_stats = [], []
    for seed in range(20):
        # skewed confidences, like extracted corner cases bunched near the threshold
        conf = np.random.default_rng(100 + seed).beta(5, 2, size=300)
        mean_stats.append(mean_ks(split_statistics(conf, mean_partition(conf, seed=seed))))
        random_stats.append(mean_ks(split_statistics(conf, random_partition(len(conf), seed=seed))))
    assert np.mean(mean_stats) < 0.5 * np.mean(random_stats)


def test_split_statistics_reports_counts_quartiles_and_ks_per_pair() -> None:
    conf = np.linspace(0, 1, 100)
    stats = split_statistics(conf, mean_partition(conf, seed=0))
    assert {s: v["count"] for s, v in stats["splits"].items()} == {"train": 40, "val": 30, "test": 30}
    train = stats["splits"]["train"]
    assert train["min"] <= train["q1"] <= train["median"] <= train["q3"] <= train["max"]
    assert set(stats["ks"]) == {"train/val", "train/test", "val/test"}
    # mean partitioning must not make a KS test reject
    assert all(v["pvalue"] > 0.5 for v in stats["ks"].values())


def test_split_statistics_handles_an_empty_split() -> None:
    stats = split_statistics([0.2, 0.9], ["train", "train"])
    assert stats["splits"]["val"] == {
        "count": 0, "mean": None, "min": None, "q1": None, "median": None, "q3": None, "max": None
    }
    assert stats["ks"]["train/val"]["statistic"] is None
