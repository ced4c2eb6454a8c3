"""Training jobs on the worker: read the data from the database, call the core engine, store the model."""

from __future__ import annotations

from typing import Any

from c4l.jobs import JobContext
from c4l.runtime import Runtime


def run_training(ctx: JobContext, runtime: Runtime) -> dict[str, Any]:
    """Run a pretrain or replay_finetune job."""
    raise RuntimeError("training jobs are not wired yet")
