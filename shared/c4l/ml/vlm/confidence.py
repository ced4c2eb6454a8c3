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
