"""Scenario confidence is DESIGN.md's softmax formula, computed from stored embeddings."""

from __future__ import annotations

import numpy as np
import pytest

from c4l.ml.vlm.confidence import confidence, extract, normalise, prompt_ensemble


def _unit(v: list[float]) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def test_confidence_of_a_prompt_ensemble_equals_the_formula_on_hand_made_embeddings() -> None:
    # two positive prompts, averaged then renormalised; two neutral classes
    p1, p2 = _unit([1, 0, 0, 0]), _unit([1, 1, 0, 0])
    t_s = (p1 + p2) / np.linalg.norm(p1 + p2)
    n1, n2 = _unit([0, 0, 1, 0]), _unit([0, 1, 0, 1])
    v = np.stack([_unit([1, 0.5, 0.1, 0]), _unit([0, 0.1, 1, 0.2]), _unit([0.3, 0.3, 0.3, 0.3])])
    scale = 100.0
    logits = scale * np.stack([v @ t_s, v @ n1, v @ n2], axis=1)
    expected = np.exp(logits[:, 0]) / np.exp(logits).sum(axis=1)

    ensemble = prompt_ensemble(np.stack([p1, p2]))
    np.testing.assert_allclose(ensemble, t_s, atol=1e-6)
    got = confidence(v.astype(np.float32), ensemble, np.stack([n1, n2]), scale)
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-6)
    assert got.dtype == np.float32 and got.shape == (3,)


def test_prompt_ensemble_normalises_each_prompt_before_the_mean() -> None:
    # a long vector must not dominate: the mean is over unit vectors
    ensemble = prompt_ensemble(np.array([[10.0, 0.0], [0.0, 1.0]]))
    np.testing.assert_allclose(ensemble, [np.sqrt(0.5), np.sqrt(0.5)], atol=1e-6)


def test_confidence_accepts_float16_pools_larger_than_one_chunk() -> None:
    rng = np.random.default_rng(0)
    pool = normalise(rng.standard_normal((70_000, 16))).astype(np.float16)
    texts = normalise(rng.standard_normal((3, 16)))
    got = confidence(pool, texts[0], texts[1:], 50.0)
    logits = 50.0 * pool.astype(np.float64) @ texts.T.astype(np.float64)
    expected = 1.0 / np.exp(logits - logits[:, :1]).sum(axis=1)
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-6)


def test_confidence_is_stable_at_large_logit_scale() -> None:
    v = np.array([[1.0, 0.0]], dtype=np.float32)
    got = confidence(v, np.array([1.0, 0.0]), np.array([[-1.0, 0.0]]), 1e4)
    assert np.isfinite(got).all() and got[0] == pytest.approx(1.0)


def test_confidence_needs_a_neutral_and_2d_embeddings() -> None:
    with pytest.raises(ValueError, match="neutral"):
        confidence(np.ones((2, 3)), np.ones(3), np.zeros((0, 3)), 10.0)
    with pytest.raises(ValueError, match=r"\(n, d\)"):
        confidence(np.ones(3), np.ones(3), np.ones((1, 3)), 10.0)


def test_extract_is_confidence_at_or_above_threshold() -> None:
    assert extract(np.array([0.2, 0.5, 0.9]), 0.5).tolist() == [False, True, True]
    with pytest.raises(ValueError, match="threshold"):
        extract(np.array([0.2]), 1.5)
