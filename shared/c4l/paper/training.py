"""Detector training and evaluation for the benchmark: pre-training (cached), replay fine-tuning (G), COCO eval."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import ConcatDataset, DataLoader

from c4l.ml.augment import AugmentationPolicy, build_augmentation
from c4l.ml.checkpoint import load_weights, save_weights
from c4l.ml.data import DetectionDataset, DetectionRecord, collate_detection, to_tensor_image
from c4l.ml.detectors import build_detector, training_defaults
from c4l.ml.engine import TrainConfig, fit, predict, replay_sampler, seed_everything
from c4l.ml.metrics import STAT_KEYS, coco_metrics
from c4l.ml.retention import RetentionRecipe, finish_round, loss_terms_for
from c4l.ml.strata import TERCILES, ap_by_tercile
from c4l.ml.synth import CATEGORIES
from c4l.paper.data import SynthSet, ground_truth
from c4l.paper.profiles import BenchProfile, digest

StateDict = dict[str, torch.Tensor]
Log = Callable[[str], None]


def make_detector(profile: BenchProfile) -> torch.nn.Module:
    """The profile's detector at its frame size (min/max side set so torchvision never rescales the frames)."""
    width, height = profile.size
    return build_detector(profile.detector, len(CATEGORIES) + 1, min_size=height, max_size=width)


def optimiser_defaults(profile: BenchProfile, *, finetune: bool) -> dict[str, Any]:
    """The detector's own weight decay, clip and warm-up (its lr and batch size are the profile's already)."""
    hyper = training_defaults(profile.detector).hyper(finetune=finetune)
    return {k: v for k, v in hyper.items() if k not in ("lr", "batch_size")}


def model_from(profile: BenchProfile, state: StateDict) -> torch.nn.Module:
    """A fresh detector holding `state`."""
    model = make_detector(profile)
    model.load_state_dict(state)
    return model


def _loader(records: Sequence[DetectionRecord], batch_size: int) -> DataLoader[Any]:
    return DataLoader(DetectionDataset(records), batch_size=batch_size, shuffle=False, collate_fn=collate_detection)


def _percent(value: float) -> float:
    return value * 100.0 if value >= 0 else -1.0


def _stats(gt: dict[str, Any], detections: list[dict[str, Any]]) -> dict[str, float]:
    """The 12 COCO stats in percent (−1 stays −1: undefined)."""
    raw = coco_metrics(gt, detections, per_class=False)
    return {k: _percent(raw[k]) for k in STAT_KEYS}


def evaluate(
    model: torch.nn.Module, test_sets: Mapping[str, Sequence[DetectionRecord]], batch_size: int = 16,
    *, severity: Mapping[int, float] | None = None,
) -> dict[str, dict[str, Any]]:
    """COCO AP/AR (percent) of the model on every named test set.

    With `severity` (image id → fog beta / glare lift), a set whose every image has one also gets
    "terciles": AP and AP50 (percent) per severity tercile (c4l.ml.strata.ap_by_tercile).
    """
    out: dict[str, dict[str, Any]] = {}
    for name, records in test_sets.items():
        gt, detections = ground_truth(records), predict(model, _loader(records, batch_size))
        out[name] = _stats(gt, detections)
        if severity and sum(r.image_id in severity for r in records) >= len(TERCILES):
            terciles = ap_by_tercile(gt, detections, severity)
            out[name]["terciles"] = {
                t: {**terciles[t], **{k: _percent(terciles[t][k]) for k in ("ap", "ap50")}} for t in TERCILES
            }
            out[name]["terciles"]["unstratified_images"] = terciles["unstratified_images"]
    return out


class MeanValAP:
    """Model selection: mean COCO AP over the val sets of every task seen so far (one prediction pass)."""

    def __init__(self, val_sets: Mapping[str, Sequence[DetectionRecord]]) -> None:
        self.gts = {name: ground_truth(records) for name, records in val_sets.items()}
        self.ids = {name: {r.image_id for r in records} for name, records in val_sets.items()}
        self.history: list[dict[str, float]] = []

    def __call__(self, detections: list[dict[str, Any]]) -> float:
        per_set = {}
        for name, gt in self.gts.items():
            mine = [d for d in detections if d["image_id"] in self.ids[name]]
            per_set[name] = coco_metrics(gt, mine, per_class=False)["ap"] * 100.0
        self.history.append(per_set)
        return float(sum(per_set.values()) / len(per_set))


@dataclass
class TrainOutcome:
    """Weights selected by `train`, with what was trained on and how long it took."""

    state: StateDict
    summary: dict[str, Any]


def train(
    initial: StateDict | None,
    train_records: Sequence[DetectionRecord],
    core_records: Sequence[DetectionRecord],
    val_sets: Mapping[str, Sequence[DetectionRecord]],
    profile: BenchProfile,
    *,
    epochs: int,
    lr: float,
    seed: int,
    aug_copies: int,
    core_fraction: float | None,
    freeze_backbone: bool,
    retention: RetentionRecipe | None = None,
) -> TrainOutcome:
    """fit() on core ∪ A(train): replay batches, warm-up + cosine, best epoch by mean val AP of seen tasks.

    A retention recipe (c4l.ml.retention) adds its loss terms from the `initial` (previous round's) model and
    finishes the round with its interpolation / BatchNorm step; every choice it makes is on the val sets.
    """
    seed_everything(seed)
    model = make_detector(profile)
    if initial is not None:
        model.load_state_dict(initial)
    retention = retention if retention is not None and retention.active else None
    if aug_copies > 0:
        policy = AugmentationPolicy(copies=aug_copies)
        train_ds = DetectionDataset(train_records, transform=build_augmentation(policy), copies=aug_copies)
    else:
        train_ds = DetectionDataset(train_records)
    core_ds = DetectionDataset(core_records) if core_records else None
    val_ds = ConcatDataset([DetectionDataset(r) for r in val_sets.values()]) if val_sets else None
    selection = MeanValAP(val_sets) if val_sets else None
    config = TrainConfig(
        epochs=epochs, batch_size=profile.batch_size, lr=lr, seed=seed, freeze_backbone=freeze_backbone,
        core_fraction=core_fraction if core_ds is not None else None, epoch_unit=profile.epoch_unit,
        bn_mode="frozen" if retention is not None and retention.bn == "frozen" else "train",
        **optimiser_defaults(profile, finetune=initial is not None),
    )
    sampler = replay_sampler(train_ds, core_ds, config)
    started, cpu = time.perf_counter(), time.process_time()
    terms = []
    if retention is not None and initial is not None:
        previous_data = _loader(core_records, profile.batch_size) if core_records else None
        terms = loss_terms_for(retention, model_from(profile, initial), previous_data)
    result = fit(model, train_ds, val_ds, core_ds, config, val_metric=selection, loss_terms=terms)
    retention_record: dict[str, Any] = {}
    if retention is not None and initial is not None:
        retention_record = _finish_with(retention, initial, model, profile, val_sets, core_records, train_records)
    images = sum(e.train.images for e in result.epochs)
    summary = {
        # the equal-compute rule (docs/benchmark.md): with epoch_unit "images" every row of a round takes the
        # same optimizer steps and replays the core set as often, augmented or not
        "epoch_unit": config.epoch_unit, "optimizer_steps": result.global_step,
        "corner_samples_seen": result.global_step * sampler.corner_per_batch,
        "core_samples_seen": result.global_step * sampler.core_per_batch,
        "train_images": len(train_records), "train_samples_per_epoch": len(train_ds),
        "core_images": len(core_records),
        "epochs": epochs, "lr": lr, "freeze_backbone": freeze_backbone, "aug_copies": aug_copies,
        "core_fraction": config.core_fraction, "best_epoch": result.best_epoch,
        "best_val_mean_ap": result.best_metric, "val_history": selection.history if selection else [],
        "images_seen": images, "wall_s": round(time.perf_counter() - started, 1),
        "cpu_s": round(time.process_time() - cpu, 1),
        "loss_last_epoch": result.epochs[-1].train.loss if result.epochs else math.nan,
        **retention_record,
    }
    return TrainOutcome({k: v.detach().clone() for k, v in model.state_dict().items()}, summary)


def _finish_with(
    recipe: RetentionRecipe, initial: StateDict, model: torch.nn.Module, profile: BenchProfile,
    val_sets: Mapping[str, Sequence[DetectionRecord]], core_records: Sequence[DetectionRecord],
    train_records: Sequence[DetectionRecord],
) -> dict[str, Any]:
    """The recipe's after-training step: α chosen by mean val AP, BatchNorm re-estimated on core + corner."""
    val_metric = None
    if val_sets:
        records = [r for rs in val_sets.values() for r in rs]

        def val_metric(state: StateDict) -> float:
            return MeanValAP(val_sets)(predict(model_from(profile, state), _loader(records, profile.batch_size)))

    # a seeded interleave of core and corner images, decoded batch by batch (memory stays flat)
    mix = list(core_records) + list(train_records)
    order = np.random.default_rng(len(mix)).permutation(len(mix))
    bn_images = (
        [to_tensor_image(mix[j].image()) for j in order[i : i + profile.batch_size]]
        for i in range(0, len(mix), profile.batch_size)
    )
    started = time.perf_counter()
    record = finish_round(recipe, initial, model, val_metric=val_metric, bn_images=bn_images)
    record["retention_s"] = round(time.perf_counter() - started, 1)
    return record


def base_model(profile: BenchProfile, seed: int, routine_train: SynthSet, routine_val: SynthSet,
               cache_dir: Path, data_key: str, log: Log) -> tuple[StateDict, dict[str, Any]]:
    """θ(1): the profile's detector pre-trained on the routine train split from scratch (cached per seed and data)."""
    # a detector's own optimiser settings join the key only when it has any, so fcos_tiny's caches stay valid
    optimiser = optimiser_defaults(profile, finetune=False)
    key = digest("base", profile.detector, data_key, seed, profile.pretrain_epochs, profile.pretrain_lr,
                 profile.batch_size, *([optimiser] if optimiser else []))
    path = cache_dir / f"base-{key}.safetensors"
    if path.is_file():
        state, meta = load_weights(path)
        return state, {**meta, "cached": True}
    log(f"seed {seed}: pre-training {profile.detector} on {len(routine_train)} routine images x "
        f"{profile.pretrain_epochs} epochs ...")
    outcome = train(
        None, routine_train.records("routine"), [], {"routine_val": routine_val.records("routine")}, profile,
        epochs=profile.pretrain_epochs, lr=profile.pretrain_lr, seed=seed, aug_copies=0, core_fraction=None,
        freeze_backbone=False,
    )
    meta = {"detector": profile.detector, "key": key, "seed": seed, **outcome.summary}
    save_weights(outcome.state, path, meta)
    log(f"seed {seed}: base model done in {outcome.summary['wall_s']:.0f} s "
        f"(val AP {outcome.summary['best_val_mean_ap']:.1f}, best epoch {outcome.summary['best_epoch']})")
    return outcome.state, {**meta, "cached": False}
