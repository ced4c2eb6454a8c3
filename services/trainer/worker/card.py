"""The model card: where a trained detector came from (parent, data versions, hyper-parameters, code)."""

from __future__ import annotations

import subprocess
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch

import c4l
from c4l.ml.engine import FitResult


@lru_cache
def code_version() -> dict[str, Any]:
    """c4l's version, and the git commit of the source tree when it is a checkout."""
    commit = None
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(c4l.__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        commit = (out.stdout.strip() or None) if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        pass
    return {"c4l": c4l.__version__, "git_commit": commit, "torch": torch.__version__}


def weights_metadata(
    params: dict[str, Any], *, classes: list[str], input_size: tuple[int, int]
) -> dict[str, Any]:
    """What the weights file itself carries: enough to rebuild the detector, and nothing run-specific.

    Timings and job ids stay out, so the same seed on the same machine gives byte-identical weights blobs.
    """
    return {
        "architecture": params["detector"],
        "classes": classes,
        "num_classes": len(classes) + 1,
        "input_size": {"width": input_size[0], "height": input_size[1]},
        "parent_model_id": params.get("base_model_id"),
        "dataset_id": params.get("dataset_id"),
        "core_set_version_id": params.get("core_set_version_id"),
        "seed": params["hyper"]["seed"],
        "code_version": code_version(),
    }


def epoch_rows(fit: FitResult) -> list[dict[str, Any]]:
    """Per-epoch losses, val AP and throughput for the card."""
    return [
        {
            "epoch": e.epoch,
            "loss": round(e.train.loss, 6),
            "losses": {k: round(v, 6) for k, v in e.train.losses.items()},
            "val_ap": e.val_metric,
            "images": e.train.images,
            "train_seconds": round(e.train.seconds, 3),
            "images_per_s": round(e.train.images_per_s, 2),
        }
        for e in fit.epochs
    ]


def model_card(
    *,
    job_id: int,
    params: dict[str, Any],
    weights_meta: dict[str, Any],
    fit: FitResult,
    dataset: dict[str, Any],
    core_set_version: dict[str, Any] | None,
    replay: dict[str, Any],
    augmentation: dict[str, Any] | None,
    wall_time_s: float,
    attempts: int,
    resumed_from_epoch: int | None,
    torch_threads: int,
) -> dict[str, Any]:
    """The full card stored on the model row (the weights file holds its run-independent part)."""
    epochs = epoch_rows(fit)
    return {
        **weights_meta,
        "kind": params["kind"],
        "job_id": job_id,
        "dataset": dataset,
        "core_set_version": core_set_version,
        "hyper": params["hyper"],
        "weights": params.get("weights"),
        "replay": replay,
        "augmentation": augmentation,
        "best_val": {"metric": "ap", "value": fit.best_metric, "epoch": fit.best_epoch},
        "epochs": epochs,
        "training_time_s": round(sum(e["train_seconds"] for e in epochs), 3),
        "wall_time_s": round(wall_time_s, 3),
        "attempts": attempts,
        "resumed_from_epoch": resumed_from_epoch,
        "torch_threads": torch_threads,
    }
