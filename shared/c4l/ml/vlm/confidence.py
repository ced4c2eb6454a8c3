"""Scenario confidence from stored embeddings (DESIGN.md section 2, E_VLM); pure numpy, no model needed."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# rows converted to float32 per step: bounds the temporary to ~128 MB at d=512 for any pool size
_CHUNK_ROWS = 65536


@dataclass(frozen=True)
class ScenarioEmbeddings:
    """Text side of a scenario: positive prompt ensemble t_s (d,) and one row per neutral prompt (k, d)."""

    positive: np.ndarray
    neutrals: np.ndarray


def normalise(vectors: np.ndarray, axis: int = -1) -> np.ndarray:
    """L2-normalise along an axis (float32); zero vectors stay zero."""
    vectors = np.asarray(vectors, dtype=np.float32)
    norms = np.linalg.norm(vectors, axis=axis, keepdims=True)
    return vectors / np.maximum(norms, np.finfo(np.float32).tiny)


def prompt_ensemble(prompt_embeddings: np.ndarray) -> np.ndarray:
    """t = normalise(mean_i normalise(e_i)): the ensemble of several prompts for one concept."""
    rows = np.atleast_2d(prompt_embeddings)
    if rows.shape[0] == 0:
        raise ValueError("a prompt ensemble needs at least one prompt")
    return normalise(normalise(rows).mean(axis=0))


def confidence(
    image_embeddings: np.ndarray,
    positive: np.ndarray,
    neutrals: np.ndarray | Sequence[np.ndarray],
    logit_scale: float,
) -> np.ndarray:
    """C_s(x) = softmax(logit_scale · [v·t_s, v·t_n1, ..., v·t_nk])[0] for each image embedding row v.

    Works on stored (n, d) float16 embeddings: re-scoring a scenario over a pool is one matrix product.
    Returns float32 (n,).
    """
    images = np.asarray(image_embeddings)
    if images.ndim != 2:
        raise ValueError(f"image_embeddings must be (n, d), got shape {images.shape}")
    neutral_rows = np.asarray(neutrals, dtype=np.float32).reshape(-1, images.shape[1])
    if neutral_rows.shape[0] == 0:
        raise ValueError("confidence needs at least one neutral prompt (softmax over one class is always 1)")
    texts = np.vstack([np.asarray(positive, dtype=np.float32).reshape(1, -1), neutral_rows])
    out = np.empty(images.shape[0], dtype=np.float32)
    for start in range(0, images.shape[0], _CHUNK_ROWS):
        block = images[start : start + _CHUNK_ROWS].astype(np.float32, copy=False)
        logits = np.float32(logit_scale) * (block @ texts.T)
        # subtract the row max before exp: logit_scale up to 100 would overflow float32 otherwise
        logits -= logits.max(axis=1, keepdims=True)
        weights = np.exp(logits)
        out[start : start + block.shape[0]] = weights[:, 0] / weights.sum(axis=1)
    return out


def score_scenario(
    image_embeddings: np.ndarray, scenario: ScenarioEmbeddings, logit_scale: float
) -> np.ndarray:
    """`confidence` for a scenario's text embeddings."""
    return confidence(image_embeddings, scenario.positive, scenario.neutrals, logit_scale)


def extract(confidences: np.ndarray, threshold: float) -> np.ndarray:
    """Extraction mask: C_s(x) ≥ threshold_s."""
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold must be in [0, 1], got {threshold}")
    return np.asarray(confidences) >= threshold


def scenario_similarities(image_embeddings: np.ndarray, scenario: ScenarioEmbeddings) -> np.ndarray:
    """(n, 1 + k) cosine similarities [v·t_s, v·t_n1, ..., v·t_nk]: what `confidence` scales and softmaxes."""
    images = normalise(np.asarray(image_embeddings, dtype=np.float32))
    neutral_rows = np.asarray(scenario.neutrals, dtype=np.float32).reshape(-1, images.shape[1])
    texts = np.vstack([np.asarray(scenario.positive, dtype=np.float32).reshape(1, -1), neutral_rows])
    return images @ texts.T


def _softmax_first(similarities: np.ndarray, logit_scale: float) -> np.ndarray:
    """softmax(logit_scale · row)[0] per row, as `confidence` computes it."""
    logits = np.float64(logit_scale) * np.asarray(similarities, dtype=np.float64)
    logits -= logits.max(axis=1, keepdims=True)
    weights = np.exp(logits)
    return weights[:, 0] / weights.sum(axis=1)


def expected_calibration_error(confidences: np.ndarray, labels: np.ndarray, bins: int = 10) -> float:
    """ECE of a binary score: Σ_b (n_b / n) |mean label_b − mean confidence_b| over equal-width bins."""
    conf = np.asarray(confidences, dtype=np.float64).ravel()
    truth = np.asarray(labels, dtype=np.float64).ravel()
    if conf.shape != truth.shape or conf.size == 0:
        raise ValueError("confidences and labels must be non-empty and of the same length")
    index = np.minimum((conf * bins).astype(int), bins - 1)
    total = 0.0
    for b in range(bins):
        inside = index == b
        if inside.any():
            total += inside.mean() * abs(truth[inside].mean() - conf[inside].mean())
    return float(total)


def fit_logit_scale(
    similarities: np.ndarray, labels: np.ndarray, *, low: float = 1.0, high: float = 100.0, steps: int = 400
) -> float:
    """Temperature scaling for C_s: the logit scale in [low, high] with the least binary log loss.

    `similarities` are `scenario_similarities` rows (several scenarios may be stacked), `labels` whether the
    image truly shows that row's scenario, or a soft target in [0, 1] per row. A log-spaced grid: the loss
    is smooth in one variable and the grid is deterministic and cheap (n × steps softmaxes).
    """
    sims = np.asarray(similarities, dtype=np.float64)
    truth = np.asarray(labels, dtype=np.float64).ravel()
    if not np.all((truth >= 0) & (truth <= 1)):
        raise ValueError("labels must be booleans or soft targets in [0, 1]")
    if sims.ndim != 2 or sims.shape[0] != truth.size or truth.size == 0:
        raise ValueError("similarities must be (n, 1 + k) with one label per row")
    best, best_loss = low, np.inf
    for scale in np.geomspace(low, high, steps):
        p = np.clip(_softmax_first(sims, scale), 1e-7, 1 - 1e-7)
        loss = -np.mean(truth * np.log(p) + (1 - truth) * np.log1p(-p))
        if loss < best_loss:
            best, best_loss = float(scale), loss
    return best
