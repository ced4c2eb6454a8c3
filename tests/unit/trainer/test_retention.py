"""Checkpoint retention on a real blob store and database: exactly the best (and, while running, the last) stay."""

from __future__ import annotations

import pytest
from sqlalchemy import event, select

from c4l.platform.db.engine import transaction
from c4l.platform.db.models import DetectorModel, Image, Job
from c4l.platform.jobs.lifecycle import JobContext, claim, create_job, run_job
from c4l.platform.runtime import Runtime
from c4l.platform.settings import Settings
from tests.integration.trainer_data import add_dataset, add_images
from trainer.worker.retention import CheckpointRetention, kept_epochs
from trainer.worker.training import run_training

pytestmark = pytest.mark.unit


@pytest.mark.parametrize(
    ("keep", "finished", "expected"),
    [
        ("best", False, {2, 4}),
        ("best", True, {2}),
        ("best+last", False, {2, 4}),
        ("best+last", True, {2, 4}),
        ("all", True, {1, 2, 3, 4}),
    ],
)
def test_kept_epochs(keep: str, finished: bool, expected: set[int]) -> None:
    assert kept_epochs({1, 2, 3, 4}, best=2, last=4, keep=keep, finished=finished) == expected  # type: ignore[arg-type]


@pytest.fixture
def runtime(tmp_path) -> Runtime:  # type: ignore[no-untyped-def]
    runtime = Runtime(Settings(data_dir=tmp_path))
    runtime.migrate()
    yield runtime
    runtime.close()


def _running(runtime: Runtime, keep: str) -> JobContext:
    with transaction(runtime.sessions) as session:
        job, _ = create_job(session, kind="pretrain", params={"hyper": {"keep": keep}})
    return JobContext(runtime.sessions, claim(runtime.sessions, job.id, "test", 60), heartbeat_interval_s=60)


def _stored(runtime: Runtime) -> set[str]:
    return {b.sha256 for b in runtime.blobs.iter_blobs()}


@pytest.mark.parametrize(("keep", "after_success"), [("best", {3}), ("best+last", {3, 4}), ("all", {1, 2, 3, 4})])
def test_retention_keeps_the_best_and_while_running_the_last(runtime: Runtime, keep: str, after_success) -> None:
    ctx = _running(runtime, keep)
    retention = CheckpointRetention(ctx, runtime.blobs, keep, resumed_from=None, previous={})  # type: ignore[arg-type]
    sha = {}
    for epoch, best in ((1, 1), (2, 1), (3, 3), (4, 3)):
        sha[epoch] = runtime.blobs.put_bytes(f"train state after epoch {epoch}".encode())
        retention.epoch_stored(epoch, sha[epoch], best_epoch=best)
        expected = set(range(1, epoch + 1)) if keep == "all" else {best, epoch}
        assert _stored(runtime) == {sha[e] for e in expected}
        with runtime.sessions() as session:
            job = session.get(Job, ctx.job_id)
            assert job.checkpoint == sha[epoch] and job.checkpoint_epoch == epoch  # the resume point
            assert {c["epoch"] for c in job.progress["checkpoints"]} == expected  # where gc looks
    kept = retention.after_success(best_epoch=3)
    assert kept == after_success
    card = retention.card(kept)
    assert card["keep"] == keep and [c["epoch"] for c in card["kept"]] == sorted(after_success)
    retention.keep_only(kept)
    assert _stored(runtime) == {sha[e] for e in after_success}


def test_the_resume_point_commits_with_the_epochs_history_and_kept_list(runtime: Runtime) -> None:
    """A worker killed between two writes must not leave a resume point ahead of the history a resumed run
    carries on (CI once saw epochs [1, 3, 4, 5, 6]): the three go in one UPDATE, and only then are blobs deleted."""
    ctx = _running(runtime, "best")
    retention = CheckpointRetention(ctx, runtime.blobs, "best", resumed_from=None, previous={})
    first = runtime.blobs.put_bytes(b"epoch 1")
    retention.epoch_stored(1, first, best_epoch=1, progress={"epoch_history": [{"epoch": 1}]})
    job_writes: list[tuple[str, bool]] = []

    def watch(conn, cursor, statement, parameters, context, executemany) -> None:  # type: ignore[no-untyped-def]
        if statement.lstrip().upper().startswith("UPDATE JOBS"):
            job_writes.append((statement, first in _stored(runtime)))

    second = runtime.blobs.put_bytes(b"epoch 2")
    event.listen(runtime.engine, "before_cursor_execute", watch)
    try:
        retention.epoch_stored(2, second, best_epoch=2, progress={"epoch_history": [{"epoch": 1}, {"epoch": 2}]})
    finally:
        event.remove(runtime.engine, "before_cursor_execute", watch)
    [(statement, first_still_stored)] = job_writes  # one write, before epoch 1's checkpoint is deleted
    assert "checkpoint_epoch" in statement and "progress" in statement and first_still_stored
    assert first not in _stored(runtime)
    with runtime.sessions() as session:
        job = session.get(Job, ctx.job_id)
    assert job.checkpoint_epoch == 2 and [h["epoch"] for h in job.progress["epoch_history"]] == [1, 2]
    assert [c["epoch"] for c in job.progress["checkpoints"]] == [2]


def test_a_resumed_attempt_deletes_what_the_dead_one_dropped_but_had_not_deleted(runtime: Runtime) -> None:
    ctx = _running(runtime, "best")
    first = CheckpointRetention(ctx, runtime.blobs, "best", resumed_from=None, previous={})
    sha = {e: runtime.blobs.put_bytes(f"epoch {e}".encode()) for e in (1, 2)}
    first.epoch_stored(1, sha[1], best_epoch=1)
    first.epoch_stored(2, sha[2], best_epoch=2)
    with runtime.sessions() as session:  # as the job row stands when a kill lands after epoch 2's commit
        progress = dict(session.get(Job, ctx.job_id).progress)
    assert [c["epoch"] for c in progress["checkpoints_dropped"]] == [1] and [
        c["epoch"] for c in progress["checkpoints"]] == [2]
    orphan = runtime.blobs.put_bytes(b"epoch 1")  # the dead attempt never got to delete it
    assert orphan == sha[1]
    progress["checkpoints_dropped"][0]["mtime"] = runtime.blobs.stat(orphan).mtime
    CheckpointRetention(ctx, runtime.blobs, "best", resumed_from=2, previous=progress)
    assert _stored(runtime) == {sha[2]}


def test_a_checkpoint_another_row_names_is_not_deleted(runtime: Runtime) -> None:
    ctx = _running(runtime, "best")
    retention = CheckpointRetention(ctx, runtime.blobs, "best", resumed_from=None, previous={})
    shared = runtime.blobs.put_bytes(b"the same bytes as another job's checkpoint")
    with transaction(runtime.sessions) as session:  # a twin job, queued to resume from the same bytes
        twin, _ = create_job(session, kind="pretrain", params={})
        twin.checkpoint = shared
    retention.epoch_stored(1, shared, best_epoch=1)
    retention.epoch_stored(2, runtime.blobs.put_bytes(b"epoch 2"), best_epoch=2)
    assert shared in _stored(runtime)


def test_a_resumed_attempt_keeps_what_it_resumes_from_and_drops_what_it_redoes(runtime: Runtime) -> None:
    ctx = _running(runtime, "best")
    first = CheckpointRetention(ctx, runtime.blobs, "best", resumed_from=None, previous={})
    sha = {e: runtime.blobs.put_bytes(f"epoch {e}".encode()) for e in (1, 2, 3)}
    for epoch in (1, 2, 3):
        first.epoch_stored(epoch, sha[epoch], best_epoch=1)
    with runtime.sessions() as session:
        job = session.get(Job, ctx.job_id)
    # the next attempt found the epoch-3 state unreadable and resumes from epoch 1: 3 is redone
    again = CheckpointRetention(ctx, runtime.blobs, "best", resumed_from=1, previous=dict(job.progress))
    assert [c.epoch for c in again.checkpoints] == [1] and _stored(runtime) == {sha[1]}


def test_a_training_job_ends_with_only_its_best_checkpoint_named_on_the_card(runtime: Runtime) -> None:
    images = add_images(runtime, 12, seed=3)
    dataset = add_dataset(runtime, train=images[:8], val=images[8:])
    params = {"kind": "pretrain", "detector": "fcos_tiny", "dataset_id": dataset, "weights": None,
              "hyper": {"epochs": 3, "batch_size": 4, "seed": 0, "keep": "best"}}
    with transaction(runtime.sessions) as session:
        job, _ = create_job(session, kind="pretrain", params=params)
    status = run_job(runtime.sessions, job.id, lambda ctx: run_training(ctx, runtime), heartbeat_interval_s=60,
                     stale_after_s=60)
    assert status == "succeeded"
    with runtime.sessions() as session:
        model = session.scalar(select(DetectorModel).where(DetectorModel.job_id == job.id))
        image_shas = set(session.scalars(select(Image.sha256)))
        finished = session.get(Job, job.id)
    kept = model.card["checkpoints"]
    assert kept["keep"] == "best" and [c["epoch"] for c in kept["kept"]] == [model.card["best_val"]["epoch"]]
    assert model.card["hyper"]["keep"] == "best"
    # the store holds the images, the weights and the one kept checkpoint: the other two epochs are gone
    assert _stored(runtime) == image_shas | {model.weights_sha256, kept["kept"][0]["sha256"]}
    assert finished.checkpoint_epoch == 3
