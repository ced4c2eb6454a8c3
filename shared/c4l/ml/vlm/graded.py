"""Graded scenario targets: train the demo VLM's C_s to rise with how strongly the corner case shows.

Contrastive training alone teaches the demo VLM which condition a frame shows, and its C_s saturates near 1 for
any clear case (docs/vlm.md, "Graded confidence"). Mean partitioning needs C_s to say *how clearly* a frame
shows its corner case, so training adds one term: for every built-in scenario, the binary cross-entropy
between C_s (computed exactly as the scorer does: prompt ensemble t_s against the neutrals, softmax at the
model's logit scale) and a soft target —

- a frame of the scenario's own domain with a severity (fog β, glare lift; `captions.severity`):
  floor + (ceiling − floor) × q (GRADED_FLOOR, GRADED_CEILING by default), where q is the frame's severity
  quantile among the training frames of its domain (so the mildest haze is still extracted and only the
  strongest cases come near 1);
- a frame of the scenario's own domain without a severity (rain, snow, night): 1;
- any other frame: 0.

Cross-entropy to soft targets sets the level of C_s but orders the frames of a domain only weakly (fog's C_s
stayed flat past beta 0.03), so each graded scenario adds a pairwise ranking term over the batch's frames of
its domain (`rank_term`). Severity comes from the training frames' own DriveSynth record, never from an
evaluation or benchmark set.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS, ScenarioPrompts

# Floor, ceiling, weight and the ranking weight were chosen on validation frames (docs/vlm.md, "Graded C_s").
GRADED_FLOOR = 0.85  # target C_s of a graded scenario's mildest training frame: over the 0.5 threshold
GRADED_CEILING = 0.93  # ... and of its strongest
GRADED_WEIGHT = 2.0  # the term's weight beside ClipLoss
# The pairwise ranking term (recipe 3): cross-entropy to soft targets alone left fog's C_s flat past beta 0.03
# (Spearman 0.34); ordering the frames of a batch by severity directly lifts it.
GRADED_RANK_WEIGHT = 0.3
GRADED_RANK_SOFTNESS = 0.25
# Which held-out rows the logit scale is calibrated on (recipe 4). "positives": only each scenario's own frames
# (soft target > 0). A correctly scored negative (target 0) only ever asks for a larger scale, so with
# "all" the four negative rows per frame outvote its one positive and the fitted scale pushes graded frames
# past 0.95; extraction precision hardly moves with the scale (docs/vlm.md, "Calibrated on the positives").
CALIBRATION_ROWS = ("positives", "all")
GRADED_CALIBRATION_ROWS = "positives"


def _severity(domain: str, meta: Mapping[str, Any]) -> float | None:
    from c4l.ml.synth.captions import severity  # DriveSynth is only needed to train

    return severity(domain, meta)


@dataclass(frozen=True)
class SeverityScale:
    """Per graded domain the sorted severities of the training frames; `quantile` places a value among them.

    `floor` and `ceiling` are the soft targets of the mildest and the strongest (`scenario_targets`).
    """

    sorted_values: dict[str, np.ndarray]
    floor: float = GRADED_FLOOR
    ceiling: float = GRADED_CEILING

    def __post_init__(self) -> None:
        if not 0.5 < self.floor <= self.ceiling < 1.0:
            raise ValueError(f"graded targets need 0.5 < floor <= ceiling < 1, got {self.floor}, {self.ceiling}")

    @classmethod
    def from_samples(
        cls, samples: Sequence[Any], floor: float = GRADED_FLOOR, ceiling: float = GRADED_CEILING
    ) -> SeverityScale:
        """The scale of a training set (samples with `.domain` and `.meta`)."""
        values: dict[str, list[float]] = {}
        for s in samples:
            v = _severity(s.domain, s.meta)
            if v is not None:
                values.setdefault(s.domain, []).append(v)
        return cls({d: np.sort(np.asarray(v, np.float64)) for d, v in values.items()}, floor, ceiling)

    def quantile(self, domain: str, value: float) -> float:
        """Mid-rank quantile in [0, 1] of `value` among the domain's training severities (ties share one)."""
        ref = self.sorted_values[domain]
        if len(ref) == 1:
            return 0.5
        below = np.searchsorted(ref, value, side="left")
        upto = np.searchsorted(ref, value, side="right")
        return float(np.clip((0.5 * (below + upto) - 0.5) / (len(ref) - 1), 0.0, 1.0))


def scenario_targets(
    samples: Sequence[Any], scale: SeverityScale, scenarios: Mapping[str, ScenarioPrompts] = BUILTIN_SCENARIOS
) -> np.ndarray:
    """(n, len(scenarios)) float32 soft targets of C_s, in the order of `scenarios` (module docstring)."""
    out = np.zeros((len(samples), len(scenarios)), np.float32)
    names = list(scenarios)
    for i, s in enumerate(samples):
        if s.domain not in names:
            continue
        value = _severity(s.domain, s.meta)
        if value is None or s.domain not in scale.sorted_values:
            out[i, names.index(s.domain)] = 1.0
        else:
            q = scale.quantile(s.domain, value)
            out[i, names.index(s.domain)] = scale.floor + (scale.ceiling - scale.floor) * q
    return out


@dataclass(frozen=True)
class ScenarioPromptTokens:
    """Every scenario's prompts tokenized once: unique prompt rows, and per scenario its rows' indices."""

    tokens: torch.Tensor  # (P, context) token ids of the unique prompts
    positive: tuple[torch.Tensor, ...]  # per scenario: indices of its positive prompts (ensemble t_s)
    neutral: tuple[torch.Tensor, ...]  # per scenario: indices of its neutral prompts

    @classmethod
    def build(
        cls, tokenizer: Callable[[list[str]], torch.Tensor],
        scenarios: Mapping[str, ScenarioPrompts] = BUILTIN_SCENARIOS,
    ) -> ScenarioPromptTokens:
        """Tokenize the scenarios' prompts (a prompt shared by several scenarios is encoded once per step)."""
        unique = list(dict.fromkeys(p for s in scenarios.values() for p in (*s.positive, *s.neutral)))
        row = {p: i for i, p in enumerate(unique)}

        def rows(prompts: Sequence[str]) -> torch.Tensor:
            return torch.tensor([row[p] for p in prompts], dtype=torch.long)

        return cls(
            tokens=tokenizer(unique),
            positive=tuple(rows(s.positive) for s in scenarios.values()),
            neutral=tuple(rows(s.neutral) for s in scenarios.values()),
        )


def rank_term(
    margin: torch.Tensor, targets: torch.Tensor, softness: float = GRADED_RANK_SOFTNESS, weight: float = 1.0
) -> torch.Tensor | None:
    """Pairwise ranking loss over a batch's graded frames of one scenario (0 < target < 1); None without a pair.

    For every pair whose targets say a is stronger than b: s · softplus(−(m_a − m_b) / s) on the logits m of
    their C_s, averaged over the pairs and times `weight`. A small softness s is satisfied by a small gap in the
    right order, so the term orders the frames without spreading their C_s far apart (which would push the
    mildest under the extraction threshold and the strongest to 1).
    """
    graded = (targets > 0) & (targets < 1)
    if int(graded.sum()) < 2:
        return None
    m, y = margin[graded], targets[graded]
    order = (y[:, None] > y[None, :]).float()
    if order.sum() == 0:
        return None
    pair = softness * torch.nn.functional.softplus(-(m[:, None] - m[None, :]) / softness)
    return weight * (pair * order).sum() / order.sum()


def graded_loss(
    image_features: torch.Tensor, text_features: torch.Tensor, logit_scale: torch.Tensor,
    prompts: ScenarioPromptTokens, targets: torch.Tensor, rank_weight: float = 0.0,
    rank_softness: float = GRADED_RANK_SOFTNESS,
) -> torch.Tensor:
    """Mean binary cross-entropy of every scenario's C_s against its soft target, with optional ranking terms.

    With `rank_weight` > 0, each graded scenario with an ordered pair in the batch adds `rank_weight` ×
    `rank_term` of its C_s logits as one more term of the mean (so the cross-entropies and the ranking terms
    are averaged together).

    `image_features` (B, d) and `text_features` (P, d) are L2-normalised (the prompts' rows of `prompts`),
    `logit_scale` the model's exp(logit_scale), `targets` (B, S). C_s is the scorer's: softmax over
    [v·t_s, v·t_n1, ...] with t_s the renormalised mean of the positive prompts' embeddings.
    """
    losses = []
    for j, (pos, neu) in enumerate(zip(prompts.positive, prompts.neutral, strict=True)):
        ensemble = torch.nn.functional.normalize(text_features[pos].mean(dim=0), dim=-1)
        texts = torch.cat([ensemble[None], text_features[neu]])
        logits = logit_scale * image_features @ texts.T
        log_all = torch.logsumexp(logits, dim=1)
        log_p = logits[:, 0] - log_all  # log C_s
        log_not_p = torch.logsumexp(logits[:, 1:], dim=1) - log_all  # log (1 - C_s), without cancellation
        y = targets[:, j]
        losses.append(-(y * log_p + (1 - y) * log_not_p).mean())
        if rank_weight > 0:
            ranked = rank_term(log_p - log_not_p, y, rank_softness, rank_weight)
            if ranked is not None:
                losses.append(ranked)
    return torch.stack(losses).mean()

