"""Core sets: k-center greedy, initial selection strategies, union and budget semantics, determinism."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from c4l.ml.coreset import Member, accept_proposal, k_center_greedy, select_initial

pytestmark = pytest.mark.unit


def clusters(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """30 embeddings in 3 tight clusters on orthogonal directions, rows of random length; and their labels."""
    rng = np.random.default_rng(seed)
    centres = np.eye(3, 16) * 5
    labels = rng.permutation(np.repeat(np.arange(3), 10))
    x = centres[labels] + rng.normal(0, 0.05, size=(30, 16))
    return x * rng.uniform(0.5, 3.0, size=(30, 1)), labels


# --- k-center greedy ----------------------------------------------------------------------------------------


def test_k_center_greedy_covers_every_cluster() -> None:
    x, labels = clusters()
    for seed in range(5):
        picked = k_center_greedy(x, 3, seed=seed)
        assert sorted(labels[picked]) == [0, 1, 2]


def test_k_center_greedy_uses_cosine_distance() -> None:
    x, _ = clusters()
    scaled = x * np.random.default_rng(1).uniform(0.1, 10, size=(len(x), 1))
    assert k_center_greedy(x, 7, seed=3) == k_center_greedy(scaled, 7, seed=3)


def test_k_center_greedy_is_deterministic_and_never_repeats() -> None:
    x, _ = clusters()
    assert k_center_greedy(x, 12, seed=4) == k_center_greedy(x, 12, seed=4)
    same = np.ones((6, 4))  # all distances 0: still k distinct rows
    assert sorted(k_center_greedy(same, 6, seed=0)) == list(range(6))
    assert k_center_greedy(x, 0) == []
    with pytest.raises(ValueError):
        k_center_greedy(x, 31)
    with pytest.raises(ValueError):
        k_center_greedy(np.full((3, 2), np.nan), 1)


# --- initial selection --------------------------------------------------------------------------------------

IDS = list(range(100, 130))


def test_random_selection_is_seeded() -> None:
    first = select_initial("random", IDS, 10, seed=7)
    assert first == select_initial("random", IDS, 10, seed=7)
    assert first != select_initial("random", IDS, 10, seed=8)
    assert len(set(first)) == 10 and set(first) <= set(IDS)


def test_uncertainty_selection_takes_highest_sigma_first() -> None:
    sigmas = [(i % 8) / 8 for i in range(len(IDS))]  # ties, as σ really has
    picked = select_initial("uncertainty", IDS, 8, seed=0, sigmas=sigmas)
    picked_sigmas = [sigmas[IDS.index(i)] for i in picked]
    assert picked_sigmas == sorted(picked_sigmas, reverse=True)
    assert min(picked_sigmas) >= sorted(sigmas, reverse=True)[7]
    assert picked == select_initial("uncertainty", IDS, 8, seed=0, sigmas=sigmas)
    # among the three images with σ = 7/8 and five with 6/8 the seed decides, not the id
    orders = {tuple(select_initial("uncertainty", IDS, 8, seed=s, sigmas=sigmas)) for s in range(10)}
    assert len(orders) > 1


def test_diverse_selection_maps_k_center_onto_ids() -> None:
    x, labels = clusters()
    picked = select_initial("diverse", IDS, 3, seed=0, embeddings=x)
    assert sorted(labels[[IDS.index(i) for i in picked]]) == [0, 1, 2]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(strategy="newest", ids=IDS, size=3), "unknown core-set strategy 'newest'"),
        (dict(strategy="random", ids=IDS, size=31), "between 0 and the 30"),
        (dict(strategy="random", ids=[1, 1, 2], size=1), "duplicates"),
        (dict(strategy="uncertainty", ids=IDS, size=3), "one sigma per id"),
        (dict(strategy="uncertainty", ids=IDS, size=3, sigmas=[0.1]), "one sigma per id"),
        (dict(strategy="diverse", ids=IDS, size=3), "one embedding row per id"),
    ],
)
def test_select_initial_refuses_bad_arguments(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        select_initial(seed=0, **kwargs)


# --- accepting proposals ------------------------------------------------------------------------------------


def m(image_id: int, scenario: str | None = "fog", sigma: float | None = 0.5, **source: object) -> Member:
    return Member(image_id, scenario, sigma, dict(source or {"proposal": 1}))


def test_union_keeps_the_original_provenance() -> None:
    current = [m(1, sigma=0.6, proposal=1), m(2, sigma=0.7, proposal=1)]
    additions = [m(2, sigma=0.9, proposal=2), m(3, sigma=0.5, proposal=2), m(3, sigma=0.1, proposal=3)]
    result = accept_proposal(current, additions, budget=None)
    assert [x.image_id for x in result] == [1, 2, 3]
    assert result[1] == current[1]  # already a member: its σ and provenance stay those it joined with
    assert result[2] == additions[1]  # first occurrence among the additions wins


def test_inputs_are_not_modified() -> None:
    current, additions = [m(1), m(2)], [m(3, sigma=0.1)]
    before = copy.deepcopy((current, additions))
    accept_proposal(current, additions, budget={"fog": 1})
    assert (current, additions) == before


def test_budget_evicts_lowest_sigma_first_per_scenario() -> None:
    current = [m(1, sigma=0.5), m(2, sigma=0.9), m(10, "glare", 0.1)]
    additions = [m(3, sigma=0.7), m(4, sigma=0.6), m(11, "glare", 0.2), m(20, "rain", 0.0)]
    result = accept_proposal(current, additions, budget={"fog": 2, "glare": 5})
    assert [x.image_id for x in result] == [2, 10, 3, 11, 20]  # fog keeps 0.9 and 0.7; glare, rain untouched


def test_budget_applies_to_the_current_set_too() -> None:
    current = [m(1, sigma=0.5), m(2, sigma=0.9), m(3, sigma=0.7)]
    assert [x.image_id for x in accept_proposal(current, [], budget={"fog": 1})] == [2]
    assert accept_proposal(current, [], budget={"fog": 0}) == []


def test_members_without_sigma_count_as_zero() -> None:
    current = [m(1, sigma=None), m(2, sigma=0.05)]
    assert [x.image_id for x in accept_proposal(current, [m(3, sigma=0.01)], budget={"fog": 2})] == [2, 3]
    # an unscored member ties with σ = 0, and then the tie rule decides
    tied = accept_proposal([m(1, sigma=None)], [m(2, sigma=0.0)], budget={"fog": 1})
    assert [x.image_id for x in tied] == [1]


def test_ties_evict_the_member_that_joined_last() -> None:
    current = [m(1, sigma=0.5), m(2, sigma=0.5)]
    additions = [m(3, sigma=0.5), m(4, sigma=0.5)]
    assert [x.image_id for x in accept_proposal(current, additions, budget={"fog": 3})] == [1, 2, 3]
    assert [x.image_id for x in accept_proposal(current, additions, budget={"fog": 1})] == [1]


def test_accepting_is_deterministic_and_independent_of_budget_order() -> None:
    rng = np.random.default_rng(0)
    scenarios = ["fog", "glare", "rain"]
    current = [m(i, scenarios[i % 3], float(rng.integers(0, 8)) / 8) for i in range(40)]
    additions = [m(i, scenarios[i % 3], float(rng.integers(0, 8)) / 8) for i in range(30, 80)]
    a = accept_proposal(current, additions, budget={"fog": 10, "glare": 5})
    b = accept_proposal(current, additions, budget={"glare": 5, "fog": 10})
    assert a == b == accept_proposal(current, additions, budget={"fog": 10, "glare": 5})
    assert sum(x.scenario == "fog" for x in a) == 10 and sum(x.scenario == "glare" for x in a) == 5
    assert sum(x.scenario == "rain" for x in a) == sum(i % 3 == 2 for i in range(80))


def test_bad_sets_and_budgets_are_refused() -> None:
    with pytest.raises(ValueError, match="image 1 twice"):
        accept_proposal([m(1), m(1)], [], budget=None)
    with pytest.raises(ValueError, match="'fog'"):
        accept_proposal([m(1)], [], budget={"fog": -1})
    with pytest.raises(ValueError):
        Member(1, "fog", float("nan"), {})
    with pytest.raises(ValueError):
        Member(True, "fog", 0.5, {})  # type: ignore[arg-type]


def test_members_are_frozen_and_hashable() -> None:
    member = m(1)
    with pytest.raises(AttributeError):
        member.sigma = 0.9  # type: ignore[misc]
    assert len({member, m(1)}) == 1
