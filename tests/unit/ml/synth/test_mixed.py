"""`mixed` holds exactly the requested proportions (largest remainder), in a seeded order."""

from __future__ import annotations

from collections import Counter

import pytest

from c4l.ml.synth import DEFAULT_MIX, DOMAINS, SynthInputError, generate, mixed_domains

pytestmark = pytest.mark.unit


def test_default_mix_is_documented_and_sums_to_one() -> None:
    assert set(DEFAULT_MIX) == set(DOMAINS)
    assert sum(DEFAULT_MIX.values()) == pytest.approx(1.0)


@pytest.mark.parametrize("n", [1, 7, 50, 1003])
def test_counts_follow_the_mix(n: int) -> None:
    counts = Counter(mixed_domains(n, 0, DEFAULT_MIX))
    assert sum(counts.values()) == n
    for d in DOMAINS:
        assert abs(counts[d] - n * DEFAULT_MIX[d]) < 1


def test_generate_mixed_uses_the_requested_mix_and_true_domains() -> None:
    samples = generate("mixed", 12, 1, mix={"fog": 0.5, "light_pollution": 0.25, "night": 0.25})
    counts = Counter(s.domain for s in samples)
    assert counts == {"fog": 6, "light_pollution": 3, "night": 3}
    assert all(s.meta["domain"] == s.domain for s in samples)
    assert [s.domain for s in samples] != sorted(s.domain for s in samples)  # shuffled, not in blocks


def test_order_is_seeded() -> None:
    assert mixed_domains(40, 1, DEFAULT_MIX) == mixed_domains(40, 1, DEFAULT_MIX)
    assert mixed_domains(40, 1, DEFAULT_MIX) != mixed_domains(40, 2, DEFAULT_MIX)


@pytest.mark.parametrize(
    ("domain", "mix"),
    [("mixed", {"tornado": 1.0}), ("mixed", {"fog": -1.0}), ("mixed", {"fog": 0.0}), ("fog", {"fog": 1.0})],
)
def test_bad_mix_is_refused(domain: str, mix: dict) -> None:
    with pytest.raises(SynthInputError):
        generate(domain, 2, 0, mix=mix)
