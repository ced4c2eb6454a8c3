"""Training jobs on the worker: read the data from the database, call the core engine, store the model.

`pretrain` trains a detector from scratch on a dataset's train split; `replay_finetune` starts from a base
model's weights and replays a core-set version in every batch (the paper's G). Both select on val AP, write a
resumable checkpoint every epoch (kept or dropped as `hyper.keep` says), and end with exactly one model row.
"""

from __future__ import annotations

import copy
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from sqlalchemy.orm import Session
from torch.utils.data import DataLoader

from c4l.ml.augment import AugmentationPolicy, build_augmentation
from c4l.ml.data import DetectionDataset, DetectionRecord, collate_detection, to_tensor_image
from c4l.ml.detectors import build_detector
from c4l.ml.engine import (
    EpochResult,
    FitResult,
    StepInfo,
    TrainConfig,
    TrainingCancelled,
    TrainState,
    fit,
    predict,
    replay_sampler,
    seed_everything,
)
from c4l.ml.retention import RetentionRecipe, finish_round, loss_terms_for, retention_recipe
from c4l.platform.blobs import BlobStore
from c4l.platform.db.base import as_utc, utcnow
from c4l.platform.db.models import CoreSetVersion, Dataset, DetectorModel, Job
from c4l.platform.jobs.lifecycle import JobCancelled, JobContext
from c4l.platform.model_store import choose_device, fetch_weights, size_kwargs, stored_input_size
from c4l.platform.runtime import Runtime
from c4l.platform.schemas.jobs import TrainHyperParams
from c4l.platform.scratch import scratch_dir
from trainer.worker.artifacts import (
    fetch_train_state,
    insert_model,
    model_of_job,
    store_train_state,
    store_weights,
)
from trainer.worker.card import model_card, weights_metadata
from trainer.worker.data import TrainingData, coco_ground_truth, load_training_data
from trainer.worker.retention import CheckpointRetention

log = logging.getLogger(__name__)

# one job at a time per process, whatever pool the worker runs (the prefork pool is -c 1 already)
_ONE_JOB = threading.Lock()


@dataclass
class JobInputs:
    """A training job's world as read from the database at its start."""

    params: dict[str, Any]
    hyper: TrainHyperParams
    data: TrainingData
    dataset: dict[str, Any]
    core_set_version: dict[str, Any] | None
    base: DetectorModel | None
    augmentation: dict[str, Any] | None  # the dataset's policy
    started_at: float  # epoch seconds of the job's first start (all attempts)
    progress: dict[str, Any]  # as the last attempt left it


def run_training(ctx: JobContext, runtime: Runtime) -> dict[str, Any]:
    """Run a pretrain or replay_finetune job; a job whose model already exists returns it at once."""
    with _ONE_JOB:
        torch.set_num_threads(max(1, runtime.settings.torch_threads))
        with runtime.sessions() as session:
            done = model_of_job(session, ctx.job_id)
        if done is not None:
            log.info("job %s: model %s already stored; nothing to do", ctx.job_id, done.id)
            return _result(done)
        with scratch_dir(runtime.settings, f"c4l-job{ctx.job_id}-") as tmp:
            return _train(ctx, runtime, tmp)


def _read_inputs(session: Session, ctx: JobContext, runtime: Runtime) -> JobInputs:
    params = ctx.params
    hyper = TrainHyperParams.model_validate(params["hyper"])
    base = session.get(DetectorModel, params["base_model_id"]) if params.get("base_model_id") else None
    if params.get("base_model_id") and base is None:
        raise LookupError(f"model {params['base_model_id']} not found")
    data = load_training_data(
        session,
        runtime.blobs,
        dataset_id=params["dataset_id"],
        core_set_version_id=params.get("core_set_version_id"),
        classes=list(base.classes) if base is not None else None,
        val_dataset_ids=params.get("val_dataset_ids") or (),
    )
    if not data.train:
        raise ValueError(f"dataset {params['dataset_id']} has no training images")
    dataset = session.get(Dataset, params["dataset_id"])
    dataset_info = {
        "id": dataset.id,
        "name": dataset.name,
        "kind": dataset.kind,
        "scenario_id": dataset.scenario_id,
        "partition": dataset.partition,
        "seed": dataset.seed,
        "split_counts": data.split_counts,
        "categories": dataset.categories,
    }
    core_info = None
    if params.get("core_set_version_id") is not None:
        version = session.get(CoreSetVersion, params["core_set_version_id"])
        if version is None:
            raise LookupError(f"core-set version {params['core_set_version_id']} not found")
        core_info = {
            "id": version.id,
            "core_set_id": version.core_set_id,
            "version": version.version,
            "n_members": len(data.core),
        }
    job = session.get(Job, ctx.job_id)
    started = as_utc(job.started_at).timestamp() if job is not None and job.started_at else time.time()
    previous = dict(job.progress or {}) if job is not None else {}
    return JobInputs(
        params, hyper, data, dataset_info, core_info, base, dataset.augmentation, started, previous
    )


def _augmentation(inputs: JobInputs) -> AugmentationPolicy | None:
    """The dataset's policy for corner training samples, or None (hyper.augment off, or zero copies)."""
    if not inputs.hyper.augment or inputs.augmentation is None:
        return None
    policy = AugmentationPolicy.from_dict(dict(inputs.augmentation))
    return policy if policy.copies > 0 and policy.transforms else None


def _build_model(inputs: JobInputs, blobs: BlobStore) -> tuple[torch.nn.Module, tuple[int, int]]:
    """The detector to train and its (width, height) input size: a fine-tune keeps its base model's, a
    pretrain takes the data's native size so nothing is resized."""
    base_state, input_size = None, inputs.data.input_size
    if inputs.base is not None:
        base_state, base_meta = fetch_weights(blobs, inputs.base.weights_sha256)
        input_size = stored_input_size(base_meta) or input_size
    seed_everything(inputs.hyper.seed)  # initial weights depend on the seed only
    model = build_detector(
        inputs.params["detector"],
        len(inputs.data.classes) + 1,
        weights=inputs.params.get("weights"),
        **size_kwargs(input_size),
    )
    if base_state is not None:
        model.load_state_dict(base_state)
    model.to(choose_device())
    return model, input_size


def _train_config(hyper: TrainHyperParams, *, replay: bool) -> TrainConfig:
    """The engine's config from the job's hyper-parameters (core_fraction only matters with a core set)."""
    fields = hyper.model_dump(exclude={"augment", "core_fraction", "keep"})
    return TrainConfig(**fields, core_fraction=hyper.core_fraction if replay else None)


def _replay_summary(
    core_set: DetectionDataset | None, train_set: DetectionDataset, config: TrainConfig
) -> dict[str, Any]:
    """How every batch is mixed, for the card (the engine builds the same sampler)."""
    n_core = len(core_set) if core_set is not None else 0
    sampler = replay_sampler(train_set, core_set, config)
    return {
        "n_core": n_core,
        "n_corner": len(train_set),
        "corner_images": sampler.corner_images,
        "epoch_unit": config.epoch_unit,
        "core_per_batch": sampler.core_per_batch,
        "corner_per_batch": sampler.corner_per_batch,
        "core_fraction": config.core_fraction,
        "steps_per_epoch": len(sampler),
    }


def _resume_state(ctx: JobContext, blobs: BlobStore, workdir: Path) -> TrainState | None:
    """The last epoch's training state when this job ran before (redelivered or requeued), else None."""
    if not ctx.checkpoint:
        return None
    state = fetch_train_state(blobs, ctx.checkpoint, workdir)
    if state is not None:
        log.info(
            "job %s attempt %s: resuming from the epoch-%s checkpoint", ctx.job_id, ctx.attempts, state.epoch
        )
    return state


@dataclass
class TrainingRun:
    """One attempt of a training job, ready to fit: the model, its data, its config and where it resumes."""

    inputs: JobInputs
    model: torch.nn.Module
    input_size: tuple[int, int]
    policy: AugmentationPolicy | None
    train_set: DetectionDataset
    val_set: DetectionDataset | None
    core_set: DetectionDataset | None
    config: TrainConfig
    resume: TrainState | None
    checkpoints: CheckpointRetention  # which epoch checkpoints stay (hyper.keep)
    # the job's recipe against forgetting (params.retention) and the base model's weights it keeps close to
    recipe: RetentionRecipe | None = None
    previous: dict[str, torch.Tensor] | None = None
    retention_record: dict[str, Any] | None = None  # what the recipe did after fit (α, BatchNorm batches)

    @property
    def resumed_from(self) -> int | None:
        return self.resume.epoch if self.resume is not None else None


def _train(ctx: JobContext, runtime: Runtime, workdir: Path) -> dict[str, Any]:
    ctx.progress(stage="loading")
    run = _prepare(ctx, runtime, workdir)
    outcome = _fit(ctx, run, runtime.blobs, workdir)
    ctx.progress(stage="saving")
    row = _save_model(ctx, runtime, run, outcome, workdir)
    ctx.progress(stage="done", eta_s=0.0)
    log.info(
        "job %s: model %s stored (weights %s, best val AP %s at epoch %s)",
        ctx.job_id,
        row.id,
        (row.weights_sha256 or "")[:12],
        outcome.best_metric,
        outcome.best_epoch,
    )
    return _result(row, outcome)


def _prepare(ctx: JobContext, runtime: Runtime, workdir: Path) -> TrainingRun:
    """Read the job's world, build the model and its datasets, and find the checkpoint to resume from."""
    with runtime.read_sessions() as session:  # decoding the images takes seconds: hold no write lock
        inputs = _read_inputs(session, ctx, runtime)
    data, policy = inputs.data, _augmentation(inputs)
    model, input_size = _build_model(inputs, runtime.blobs)
    name = inputs.params.get("retention")
    recipe = retention_recipe(name) if name and name != "none" and inputs.base is not None else None
    # the base model as it is before any training (a resumed attempt loads its checkpoint only inside fit)
    previous = {k: v.detach().clone() for k, v in model.state_dict().items()} if recipe else None
    train_set = (
        DetectionDataset(data.train, build_augmentation(policy), copies=policy.copies)
        if policy
        else DetectionDataset(data.train)
    )
    val_records = _union_by_image(data.selection_sets())
    core_set = DetectionDataset(data.core) if data.core else None
    resume = _resume_state(ctx, runtime.blobs, workdir)
    checkpoints = CheckpointRetention(
        ctx,
        runtime.blobs,
        inputs.hyper.keep,
        resumed_from=resume.epoch if resume is not None else None,
        previous=inputs.progress,
    )
    config = _train_config(inputs.hyper, replay=core_set is not None)
    if recipe is not None and recipe.bn == "frozen":
        config = TrainConfig(**{**config.to_dict(), "bn_mode": "frozen"})
    return TrainingRun(
        inputs=inputs,
        model=model,
        input_size=input_size,
        policy=policy,
        train_set=train_set,
        val_set=DetectionDataset(val_records) if val_records else None,
        core_set=core_set,
        config=config,
        resume=resume,
        checkpoints=checkpoints,
        recipe=recipe,
        previous=previous,
    )


def _fit(ctx: JobContext, run: TrainingRun, blobs: BlobStore, workdir: Path) -> FitResult:
    """Train, storing a checkpoint every epoch (kept as the job's policy says); a cancel raises JobCancelled."""
    progress = _Progress(ctx, run.resumed_from, run.inputs.progress)

    def on_epoch_end(result: EpochResult, state: TrainState) -> None:
        sha = store_train_state(blobs, state, workdir, result.epoch)
        run.checkpoints.epoch_stored(result.epoch, sha, best_epoch=state.best_epoch or result.epoch,
                                     progress=progress.epoch_done(result))

    ctx.check_cancelled()
    terms = _retention_terms(run)
    try:
        result = fit(
            run.model,
            run.train_set,
            run.val_set,
            run.core_set,
            run.config,
            on_step=progress.step,
            on_epoch_end=on_epoch_end,
            resume=run.resume,
            val_metric=_val_ap(run.inputs.data),
            loss_terms=terms,
        )
    except TrainingCancelled as exc:
        log.info("job %s cancelled at epoch %s, step %s", ctx.job_id, exc.epoch, exc.step)
        raise JobCancelled(str(exc)) from exc
    if run.recipe is not None and run.previous is not None:
        ctx.progress(stage="retention")
        run.retention_record = _finish_retention(run)
    return result


def _retention_terms(run: TrainingRun) -> list[Any]:
    """The recipe's loss terms (distillation from the base model, EWC on the core set), or none."""
    if run.recipe is None or run.previous is None:
        return []
    previous_model = copy.deepcopy(run.model)
    previous_model.load_state_dict(run.previous)
    core = None
    if run.core_set is not None:
        core = DataLoader(run.core_set, batch_size=run.config.batch_size, shuffle=False, collate_fn=collate_detection)
    return loss_terms_for(run.recipe, previous_model, core)


def _finish_retention(run: TrainingRun) -> dict[str, Any]:
    """After fit: α chosen on the job's val sets, BatchNorm re-estimated on core + corner images."""
    assert run.recipe is not None and run.previous is not None
    metric = _val_ap(run.inputs.data)
    val_metric = None
    if metric is not None and run.val_set is not None:
        loader = DataLoader(run.val_set, batch_size=run.config.batch_size, shuffle=False,
                            collate_fn=collate_detection)
        scratch = copy.deepcopy(run.model)

        def val_metric(state: dict[str, torch.Tensor]) -> float:
            scratch.load_state_dict(state)
            return metric(predict(scratch, loader))

    mix = [*(run.core_set.records if run.core_set is not None else []), *run.train_set.records]
    batch = run.config.batch_size
    device = next(run.model.parameters()).device
    bn_images = (
        [to_tensor_image(r.image()).to(device) for r in mix[i : i + batch]] for i in range(0, len(mix), batch)
    )
    return finish_round(run.recipe, run.previous, run.model, val_metric=val_metric, bn_images=bn_images)


def _save_model(
    ctx: JobContext, runtime: Runtime, run: TrainingRun, outcome: FitResult, workdir: Path
) -> DetectorModel:
    """Store the selected weights and insert the job's one model row; then drop the checkpoints not kept."""
    inputs, data, blobs = run.inputs, run.inputs.data, runtime.blobs
    params = inputs.params
    meta = weights_metadata(params, classes=data.classes, input_size=run.input_size)
    sha = store_weights(blobs, {k: v.detach().cpu() for k, v in run.model.state_dict().items()}, meta, workdir)
    kept = run.checkpoints.after_success(outcome.best_epoch)
    card = model_card(
        job_id=ctx.job_id,
        params=params,
        weights_meta=meta,
        fit=outcome,
        dataset=inputs.dataset,
        core_set_version=inputs.core_set_version,
        replay=_replay_summary(run.core_set, run.train_set, run.config),
        augmentation=run.policy.to_dict() if run.policy else None,
        wall_time_s=time.time() - inputs.started_at,
        attempts=ctx.attempts,
        resumed_from_epoch=run.resumed_from,
        torch_threads=torch.get_num_threads(),
    )
    # what "best val AP" averaged over: each val set and its image count
    card["best_val"]["sets"] = {name: len(records) for name, records in data.selection_sets().items()}
    card["checkpoints"] = run.checkpoints.card(kept)
    if run.recipe is not None:
        card["retention"] = run.retention_record or {"retention": run.recipe.name}
    row = insert_model(
        runtime.sessions,
        job_id=ctx.job_id,
        name=params.get("name") or f"{params['detector']}-job{ctx.job_id}",
        architecture=params["detector"],
        classes=data.classes,
        card=card,
        weights_sha256=sha,
        parent_id=inputs.base.id if inputs.base is not None else None,
    )
    # the card names what stays; a crash before this line leaves the rest to `c4l gc`
    run.checkpoints.keep_only(kept)
    return row


def _union_by_image(sets: dict[str, list[DetectionRecord]]) -> list[DetectionRecord]:
    """Every selection record once: an image in two val sets is predicted once and scored in both."""
    union: dict[int, DetectionRecord] = {}
    for records in sets.values():
        for record in records:
            union.setdefault(record.image_id, record)
    return list(union.values())


def _val_ap(data: TrainingData) -> Callable[[list[dict[str, Any]]], float] | None:
    """Model selection metric: the mean COCO AP over the val sets with boxes, or None when none has any.

    One set is the job's own val split; with `val_dataset_ids`, each named dataset's val split counts as one
    more task, equally weighted, so a fine-tune keeps the epoch that is best on average over old and new tasks.
    """
    truths = []
    for records in data.selection_sets().values():
        gt = coco_ground_truth(records, data.sizes, data.classes)
        if gt["annotations"]:
            truths.append((gt, {r.image_id for r in records}))
    if not truths:
        return None
    from c4l.ml.metrics import coco_metrics

    def val_ap(detections: list[dict[str, Any]]) -> float:
        aps = [
            float(coco_metrics(gt, [d for d in detections if d["image_id"] in ids], per_class=False)["ap"])
            for gt, ids in truths
        ]
        return sum(aps) / len(aps)

    return val_ap


class _Progress:
    """Per-step progress for GET /jobs/{id}, and the cancel check: stop within one step of seeing it."""

    def __init__(self, ctx: JobContext, resumed_from: int | None, previous: dict[str, Any]) -> None:
        self.ctx = ctx
        self.images = 0
        self.seconds = 0.0
        self.steps = 0
        history = list(previous.get("epoch_history") or []) if resumed_from else []
        self.history = [h for h in history if h["epoch"] <= (resumed_from or 0)]
        if resumed_from is not None:
            resumes = list(previous.get("resumes") or [])
            resumes.append({"attempt": ctx.attempts, "from_epoch": resumed_from, "at": utcnow().isoformat()})
            ctx.progress(resumed_from_epoch=resumed_from, resumes=resumes, epoch_history=self.history)
        ctx.progress(stage="train", attempt=ctx.attempts)

    def step(self, info: StepInfo) -> bool:
        self.images += info.images
        self.seconds += info.seconds
        self.steps += 1
        per_step = self.seconds / self.steps
        self.ctx.progress(
            epoch=info.epoch,
            epochs=info.epochs,
            step=info.step,
            total_steps=info.total_steps,
            epoch_step=info.epoch_step,
            epoch_steps=info.epoch_steps,
            loss=round(info.loss, 5),
            losses={k: round(v, 5) for k, v in info.losses.items()},
            lr=info.lr,
            eta_s=round(per_step * (info.total_steps - info.step), 1),
            images_per_s=round(self.images / self.seconds, 2) if self.seconds > 0 else None,
            train_images=self.images,
            train_seconds=round(self.seconds, 3),
        )
        return not self.ctx.cancelled()

    def epoch_done(self, result: EpochResult) -> dict[str, Any]:
        """The progress that goes with a finished epoch, written with its checkpoint in one transaction: what
        the job shows after an epoch (its history, the kept checkpoints, the resume point) always agrees."""
        self.history.append(
            {
                "epoch": result.epoch,
                "loss": round(result.train.loss, 5),
                "val_ap": result.val_metric,
                "images_per_s": round(result.train.images_per_s, 2),
                "train_seconds": round(result.train.seconds, 3),
            }
        )
        return {"epoch_history": list(self.history), "checkpoint_epoch": result.epoch}


def _result(row: DetectorModel, outcome: FitResult | None = None) -> dict[str, Any]:
    best = (row.card or {}).get("best_val") or {}
    result = {
        "model_id": row.id,
        "weights_sha256": row.weights_sha256,
        "best_val_ap": best.get("value"),
        "best_epoch": best.get("epoch"),
    }
    if outcome is not None:
        result["global_step"] = outcome.global_step
    return result
