"""Graded C_s targets: severity quantiles, soft targets per scenario, and a loss that is the scorer's C_s."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import open_clip
import pytest
import torch

from c4l.ml.vlm.confidence import confidence, fit_logit_scale, prompt_ensemble
from c4l.ml.vlm.graded import (
    GRADED_CEILING,
    GRADED_FLOOR,
    ScenarioPromptTokens,
    SeverityScale,
    graded_loss,
    scenario_targets,
)
from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS


def _frame(domain: str, **meta: float) -> SimpleNamespace:
    return SimpleNamespace(domain=domain, meta={"domain": domain, **meta})


def test_severity_quantile_is_the_mid_rank_among_the_training_frames() -> None:
    scale = SeverityScale.from_samples([_frame("fog", beta=b) for b in (0.01, 0.02, 0.02, 0.04)] + [_frame("rain")])
    assert set(scale.sorted_values) == {"fog"}  # rain has no severity
    assert scale.quantile("fog", 0.01) == 0.0 and scale.quantile("fog", 0.04) == 1.0
    assert scale.quantile("fog", 0.02) == pytest.approx(0.5)  # two tied frames share one quantile
    assert scale.quantile("fog", 0.001) == 0.0 and scale.quantile("fog", 1.0) == 1.0  # outside: clamped
    assert scale.quantile("fog", 0.03) == pytest.approx(2.5 / 3)  # halfway between the 3rd and 4th


def test_targets_grade_the_own_scenario_by_severity_and_zero_every_other() -> None:
    train = [_frame("fog", beta=b) for b in np.geomspace(0.01, 0.1, 9)]
    train += [_frame("light_pollution", glare_lift=g) for g in (0.0, 0.1, 0.2)]
    scale = SeverityScale.from_samples(train)
    frames = [_frame("fog", beta=0.01), _frame("fog", beta=0.03), _frame("fog", beta=0.1),
              _frame("light_pollution", glare_lift=0.2), _frame("rain"), _frame("clear", beta=0.001)]
    targets = scenario_targets(frames, scale)
    names = list(BUILTIN_SCENARIOS)
    fog, glare, rain = names.index("fog"), names.index("light_pollution"), names.index("rain")
    assert targets[0, fog] == pytest.approx(GRADED_FLOOR) and targets[2, fog] == pytest.approx(GRADED_CEILING)
    assert GRADED_FLOOR < targets[1, fog] < GRADED_CEILING
    assert targets[3, glare] == pytest.approx(GRADED_CEILING)
    assert targets[4, rain] == 1.0  # a scenario without a severity keeps the 0/1 label
    assert not targets[5].any()  # clear is no scenario's positive
    own = np.zeros_like(targets, dtype=bool)
    own[[0, 1, 2], fog] = own[3, glare] = own[4, rain] = True
    assert not targets[~own].any()


def test_graded_loss_is_the_cross_entropy_of_the_scorers_confidence() -> None:
    tokenizer = open_clip.get_tokenizer("ViT-B-32")
    prompts = ScenarioPromptTokens.build(tokenizer)
    # every scenario's prompts are rows of the shared table, each prompt tokenized once
    unique = list(dict.fromkeys(p for s in BUILTIN_SCENARIOS.values() for p in (*s.positive, *s.neutral)))
    assert prompts.tokens.shape[0] == len(unique)
    for (name, scenario), pos, neu in zip(BUILTIN_SCENARIOS.items(), prompts.positive, prompts.neutral,
                                          strict=True):
        assert [unique[i] for i in pos.tolist()] == list(scenario.positive), name
        assert [unique[i] for i in neu.tolist()] == list(scenario.neutral), name

    gen = torch.Generator().manual_seed(0)
    text = torch.nn.functional.normalize(torch.randn(len(unique), 16, generator=gen, dtype=torch.float64), dim=-1)
    images = torch.nn.functional.normalize(torch.randn(5, 16, generator=gen, dtype=torch.float64), dim=-1)
    targets = torch.rand(5, len(BUILTIN_SCENARIOS), generator=gen, dtype=torch.float64)
    scale = 7.5
    loss = graded_loss(images, text, torch.tensor(scale, dtype=torch.float64), prompts, targets)

    expected = []
    for j, (pos, neu) in enumerate(zip(prompts.positive, prompts.neutral, strict=True)):
        c = confidence(images.numpy(), prompt_ensemble(text[pos].numpy()), text[neu].numpy(), scale)
        y = targets[:, j].numpy()
        expected.append(-np.mean(y * np.log(c) + (1 - y) * np.log1p(-c)))
    assert float(loss) == pytest.approx(float(np.mean(expected)), rel=1e-4)


def test_graded_loss_sends_gradient_to_both_towers_and_the_scale() -> None:
    tokenizer = open_clip.get_tokenizer("ViT-B-32")
    prompts = ScenarioPromptTokens.build(tokenizer)
    text = torch.randn(prompts.tokens.shape[0], 8, requires_grad=True)
    images = torch.randn(4, 8, requires_grad=True)
    log_scale = torch.tensor(2.0, requires_grad=True)
    targets = torch.full((4, len(BUILTIN_SCENARIOS)), 0.7)
    graded_loss(torch.nn.functional.normalize(images, dim=-1), torch.nn.functional.normalize(text, dim=-1),
                log_scale.exp(), prompts, targets).backward()
    assert images.grad.abs().sum() > 0 and text.grad.abs().sum() > 0 and log_scale.grad != 0


def test_temperature_scaling_fits_soft_targets_and_refuses_values_outside_0_1() -> None:
    rng = np.random.default_rng(0)
    sims = np.stack([rng.uniform(-0.3, 0.3, 400), np.zeros(400)], axis=1)
    soft = 1.0 / (1.0 + np.exp(-6.0 * sims[:, 0]))  # exactly C_s at scale 6
    assert fit_logit_scale(sims, soft) == pytest.approx(6.0, rel=0.02)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        fit_logit_scale(sims, soft + 1.0)


@pytest.mark.parametrize("floor, ceiling", [(0.4, 0.9), (0.9, 0.8), (0.8, 1.0)])
def test_a_target_range_that_could_not_be_extracted_or_reached_is_refused(floor: float, ceiling: float) -> None:
    with pytest.raises(ValueError, match="0.5 < floor <= ceiling < 1"):
        SeverityScale({}, floor, ceiling)


def test_the_card_recipe_is_current_only_for_the_default_graded_settings() -> None:
    from c4l.ml.vlm.demo_training import recipe_number
    from c4l.ml.vlm.graded import GRADED_WEIGHT
    from c4l.ml.vlm.recipe import DEMO_RECIPE

    defaults = (GRADED_FLOOR, GRADED_CEILING)
    assert recipe_number(GRADED_WEIGHT, defaults) == DEMO_RECIPE
    assert recipe_number(0.0, defaults) == 1  # ClipLoss alone: recipe 1
    assert recipe_number(GRADED_WEIGHT, (0.8, 0.99)) == "custom"  # an experiment, never a cache's recipe
    assert recipe_number(GRADED_WEIGHT + 1, defaults) == "custom"
    # the cross-entropy alone, calibrated on every row: recipe 2
    assert recipe_number(2.0, (0.8, 0.97), rank_weight=0.0, calibration_rows="all") == 2
    assert recipe_number(GRADED_WEIGHT, defaults, rank_weight=0.0) == "custom"
    assert recipe_number(GRADED_WEIGHT, defaults, rank_weight=1.0) == "custom"
    assert recipe_number(GRADED_WEIGHT, defaults, calibration_rows="all") == 3  # recipe 3 calibrated on every row
    assert recipe_number(2.0, (0.8, 0.97), rank_weight=0.0, calibration_rows="positives") == "custom"


def test_correctly_scored_negatives_only_ever_raise_the_fitted_scale() -> None:
    # why recipe 4 calibrates on the positives (graded.CALIBRATION_ROWS): graded frames whose C_s is exactly
    # their soft target at scale 6, plus four times as many clear negatives, fit a scale well above 6
    rng = np.random.default_rng(1)
    positives = np.stack([rng.uniform(0.3, 0.5, 100), np.zeros(100)], axis=1)
    soft = 1.0 / (1.0 + np.exp(-6.0 * positives[:, 0]))
    negatives = np.stack([np.zeros(400), rng.uniform(0.3, 0.5, 400)], axis=1)
    own_only = fit_logit_scale(positives, soft)
    with_negatives = fit_logit_scale(np.vstack([positives, negatives]), np.concatenate([soft, np.zeros(400)]))
    assert own_only == pytest.approx(6.0, rel=0.02)
    assert with_negatives > 1.5 * own_only  # 10.4


def test_the_rank_term_penalises_frames_out_of_severity_order_and_ignores_ungraded_frames() -> None:
    from c4l.ml.vlm.graded import rank_term

    targets = torch.tensor([0.8, 0.9, 0.97, 1.0, 0.0])  # three graded frames, a rain-like 1 and a negative
    ordered = torch.tensor([1.0, 2.0, 3.0, -5.0, 9.0])
    reversed_ = torch.tensor([3.0, 2.0, 1.0, -5.0, 9.0])
    in_order, out_of_order = rank_term(ordered, targets), rank_term(reversed_, targets)
    assert in_order is not None and out_of_order is not None
    assert float(in_order) < 0.01 < float(out_of_order)  # a gap of 1 in the right order is (almost) free
    # frames outside (0, 1) take no part: moving them changes nothing
    moved = rank_term(torch.tensor([1.0, 2.0, 3.0, 50.0, -50.0]), targets)
    assert moved is not None and float(moved) == pytest.approx(float(in_order))
    assert rank_term(ordered, torch.tensor([0.8, 1.0, 1.0, 0.0, 0.0])) is None  # one graded frame: no pair
    assert rank_term(ordered[:2], torch.tensor([0.9, 0.9])) is None  # tied targets: no order to learn
    doubled = rank_term(reversed_, targets, weight=2.0)
    assert doubled is not None and float(doubled) == pytest.approx(2 * float(out_of_order))


def test_the_rank_term_joins_the_mean_of_the_graded_loss_and_moves_it_only_with_a_weight() -> None:
    tokenizer = open_clip.get_tokenizer("ViT-B-32")
    prompts = ScenarioPromptTokens.build(tokenizer)
    generator = torch.Generator().manual_seed(0)
    image = torch.nn.functional.normalize(torch.randn(6, 16, generator=generator), dim=-1)
    text = torch.nn.functional.normalize(torch.randn(len(prompts.tokens), 16, generator=generator), dim=-1)
    targets = torch.zeros(6, len(BUILTIN_SCENARIOS))
    targets[:4, list(BUILTIN_SCENARIOS).index("fog")] = torch.tensor([0.8, 0.85, 0.9, 0.97])
    scale = torch.tensor(10.0)
    plain = graded_loss(image, text, scale, prompts, targets)
    assert torch.equal(graded_loss(image, text, scale, prompts, targets, rank_weight=0.0), plain)
    assert not torch.equal(graded_loss(image, text, scale, prompts, targets, rank_weight=0.3), plain)
