"""The demo VLM's training step: contrastive (CLIP) loss on DriveSynth captions plus the graded C_s loss."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from open_clip.loss import ClipLoss
from PIL import Image

from c4l.ml.engine import build_scheduler
from c4l.ml.vlm.graded import (
    GRADED_CALIBRATION_ROWS,
    GRADED_CEILING,
    GRADED_FLOOR,
    GRADED_RANK_SOFTNESS,
    GRADED_RANK_WEIGHT,
    GRADED_WEIGHT,
    ScenarioPromptTokens,
    SeverityScale,
    graded_loss,
    scenario_targets,
)
from c4l.ml.vlm.recipe import DEMO_RECIPE
from c4l.ml.vlm.text_tower import text_features as text_features_of


@dataclass(frozen=True)
class CaptionedSet:
    """Preprocessed pixels, their tokenized captions (a ragged list per image), true domains and C_s targets."""

    pixels: torch.Tensor
    captions: list[torch.Tensor]
    domains: list[str]
    targets: torch.Tensor | None = None  # (n, S) soft targets of the built-in scenarios' C_s (c4l.ml.vlm.graded)


def captioned_set(
    samples: Sequence[Any], preprocess: Callable[[Image.Image], torch.Tensor], tokenizer: Callable,
    severity_scale: SeverityScale | None = None,
) -> CaptionedSet:
    """Run the eval transform once per image and tokenize every caption once, so epochs only do math.

    With a `severity_scale` the set also carries every image's graded C_s targets.
    """
    pixels = torch.stack([preprocess(Image.fromarray(s.image)) for s in samples])
    captions = [tokenizer(list(s.captions)) for s in samples]
    targets = None if severity_scale is None else torch.from_numpy(scenario_targets(samples, severity_scale))
    return CaptionedSet(pixels=pixels, captions=captions, domains=[s.domain for s in samples], targets=targets)


def train_contrastive_epoch(
    model: torch.nn.Module,
    data: CaptionedSet,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    loss_fn: ClipLoss,
    *,
    batch_size: int,
    generator: torch.Generator,
    prompts: ScenarioPromptTokens | None = None,
    graded_weight: float = GRADED_WEIGHT,
    rank_weight: float = GRADED_RANK_WEIGHT,
) -> float:
    """One pass of contrastive (CLIP) training with one random caption per image; returns the mean loss.

    With `prompts` (and `data.targets`) each step adds `graded_weight` × the graded C_s loss
    (`c4l.ml.vlm.graded.graded_loss`, with its ranking terms at `rank_weight`) on the same image features.
    """
    if prompts is not None and data.targets is None:
        raise ValueError("graded training needs the set's C_s targets (a severity scale)")
    model.train()
    order = torch.randperm(len(data.pixels), generator=generator)
    losses = []
    # drop the ragged last batch: a contrastive batch of a handful of pairs is mostly noise
    for start in range(0, len(order) - batch_size + 1, batch_size):
        index = order[start : start + batch_size]
        images = data.pixels[index]
        # horizontal flip keeps every caption true (no caption says left or right)
        flip = torch.rand(len(index), generator=generator) < 0.5
        images = torch.where(flip[:, None, None, None], images.flip(-1), images)
        picks = [int(torch.randint(len(data.captions[i]), (1,), generator=generator)) for i in index.tolist()]
        texts = torch.stack([data.captions[i][p] for i, p in zip(index.tolist(), picks, strict=True)])
        image_features, text_features, logit_scale = model(images, texts)
        loss = loss_fn(image_features, text_features, logit_scale)
        if prompts is not None:
            prompt_features = text_features_of(model, prompts.tokens, normalize=True)
            loss = loss + graded_weight * graded_loss(
                image_features, prompt_features, logit_scale, prompts, data.targets[index], rank_weight=rank_weight
            )
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        scheduler.step()
        with torch.no_grad():
            # CLIP's clamp: a temperature above 100 makes training unstable
            model.logit_scale.clamp_(0, math.log(100))
        losses.append(loss.item())
    return float(np.mean(losses)) if losses else float("nan")


def demo_optimizer(model: torch.nn.Module, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """AdamW without decay on gains, biases and logit_scale, as open_clip's training script does."""
    decay, no_decay = [], []
    for name, param in model.named_parameters():
        exclude = param.ndim < 2 or "bn" in name or "ln" in name or "bias" in name or "logit_scale" in name
        (no_decay if exclude else decay).append(param)
    groups = [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    return torch.optim.AdamW(groups, lr=lr, betas=(0.9, 0.98), eps=1e-6)


def fit_demo_vlm(
    model: torch.nn.Module,
    data: CaptionedSet,
    *,
    epochs: int,
    batch_size: int,
    lr: float,
    seed: int,
    prompts: ScenarioPromptTokens | None = None,
    graded_weight: float = GRADED_WEIGHT,
    rank_weight: float = GRADED_RANK_WEIGHT,
    on_epoch: Callable[[int], None] | None = None,
) -> float:
    """Train `model` for `epochs` on `data` (AdamW, warm-up + cosine, seeded batches); the last epoch's loss."""
    optimizer = demo_optimizer(model, lr, weight_decay=0.1)
    loss_fn = ClipLoss()
    generator = torch.Generator().manual_seed(seed)
    total_steps = epochs * (len(data.pixels) // batch_size)
    # the detectors' schedule: linear warm-up over the first 5% of steps, then cosine to zero
    scheduler = build_scheduler(optimizer, total_steps=total_steps, warmup_steps=max(1, total_steps // 20))
    loss = float("nan")
    for epoch in range(epochs):
        loss = train_contrastive_epoch(
            model, data, optimizer, scheduler, loss_fn, batch_size=batch_size, generator=generator,
            prompts=prompts, graded_weight=graded_weight, rank_weight=rank_weight,
        )
        if on_epoch is not None:
            on_epoch(epoch + 1)
    return loss


# recipe 2's graded settings (weight, (floor, ceiling), ranking weight), so its cards keep their number
RECIPE_2_GRADED = (2.0, (0.8, 0.97), 0.0)


def recipe_number(graded_weight: float, graded_range: tuple[float, float],
                  rank_weight: float = GRADED_RANK_WEIGHT,
                  calibration_rows: str = GRADED_CALIBRATION_ROWS) -> int | str:
    """The card's `recipe` for these graded settings: 1 without the graded loss, DEMO_RECIPE with the defaults.

    2 is the graded cross-entropy of the recipe before DEMO_RECIPE 3 (`RECIPE_2_GRADED`: targets 0.8-0.97,
    weight 2, no ranking term), 3 the current training calibrated on every held-out row (`calibration_rows`
    "all"; recipe 4 calibrates on the positives). Other graded settings are experiments
    (`bench/vlm_confidence.py --graded`), not a recipe any cache should take for the current one: "custom".
    """
    if graded_weight == 0:
        return 1
    settings = (graded_weight, tuple(graded_range), rank_weight)
    if settings == (GRADED_WEIGHT, (GRADED_FLOOR, GRADED_CEILING), GRADED_RANK_WEIGHT):
        return {GRADED_CALIBRATION_ROWS: DEMO_RECIPE, "all": 3}.get(calibration_rows, "custom")
    if calibration_rows != "all":
        return "custom"
    return 2 if settings == RECIPE_2_GRADED else "custom"


def loss_description(graded_weight: float, graded_range: tuple[float, float],
                     rank_weight: float = GRADED_RANK_WEIGHT) -> str:
    """What the card's `training.loss` says was minimised."""
    if graded_weight == 0:
        return "open_clip.loss.ClipLoss"
    ranking = (f" and {rank_weight:g} x pairwise severity ranking (softness {GRADED_RANK_SOFTNESS:g})"
               if rank_weight > 0 else "")
    return (f"open_clip.loss.ClipLoss + {graded_weight:g} x graded C_s cross-entropy (c4l.ml.vlm.graded: targets "
            f"{graded_range[0]:g}-{graded_range[1]:g} by severity quantile{ranking})")
