"""Job lifecycle shared by every service: create, enqueue after commit, claim, heartbeat, finish, cancel."""

from __future__ import annotations

import logging
import socket
import threading
import time
import traceback as tb
import uuid
from collections.abc import Callable
from contextlib import nullcontext
from datetime import timedelta
from typing import Any

from celery import Celery
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from c4l.platform.db.base import as_utc, utcnow
from c4l.platform.db.engine import transaction
from c4l.platform.db.lookups import get_or_404, job_for_key
from c4l.platform.db.models import Job, JobStatus
from c4l.platform.db.models.job import TERMINAL_STATUSES
from c4l.platform.errors import ConflictError, InvalidInputError
from c4l.platform.jobs.contracts import QUEUE_FOR_KIND, TASK_FOR_QUEUE, JobMessage, task_id_for
from c4l.platform.jobs.watchdog import MIB, MemoryWatchdog

log = logging.getLogger(__name__)

# a cancel is seen within one training step: each step costs far more than this poll (settings.cancel_poll_s)
DEFAULT_CANCEL_POLL_S = 0.5


class JobCancelled(Exception):
    """Raised inside a job when a user asked to cancel it."""


class JobDeferred(Exception):
    """Raised by a step-wise job (a round) that waits on other jobs: run me again in `delay_s` seconds.

    The worker is free meanwhile, so a round on the `evaluate` queue never blocks the evaluations it waits for.
    """

    def __init__(self, delay_s: float = 2.0) -> None:
        super().__init__(f"deferred {delay_s} s")
        self.delay_s = delay_s


def create_job(
    session: Session, *, kind: str, params: dict[str, Any], idempotency_key: str | None = None
) -> tuple[Job, bool]:
    """Insert a queued job, or return the existing one for a repeated idempotency key (created=False)."""
    if kind not in QUEUE_FOR_KIND:
        raise InvalidInputError(f"kind: unknown job kind {kind!r}")
    existing = job_for_key(session, idempotency_key)
    if existing is not None:
        return existing, False
    job = Job(kind=kind, queue=QUEUE_FOR_KIND[kind], params=params, idempotency_key=idempotency_key,
              progress={})
    session.add(job)
    session.flush()
    return job, True


def enqueue(celery: Celery, job: Job, countdown_s: float | None = None) -> None:
    """Tell the broker the job is ready; call only after the job's row is committed."""
    celery.send_task(
        TASK_FOR_QUEUE[job.queue],
        kwargs=JobMessage(job_id=job.id).model_dump(),
        queue=job.queue,
        task_id=task_id_for(job.id, uuid.uuid4().hex[:12]),
        countdown=countdown_s,
    )


def mark_enqueued(factory: sessionmaker[Session], job_id: int) -> None:
    with transaction(factory) as session:
        session.execute(update(Job).where(Job.id == job_id).values(enqueued_at=utcnow()))


def submit(factory: sessionmaker[Session], celery: Celery, job: Job) -> None:
    """Enqueue a committed job and record when."""
    enqueue(celery, job)
    mark_enqueued(factory, job.id)


def get_job(session: Session, job_id: int) -> Job:
    return get_or_404(session, Job, job_id, "job")


def request_cancel(session: Session, *, job_id: int) -> Job:
    """Cancel a queued job at once; ask a running one to stop at its next step."""
    job = get_job(session, job_id)
    if job.status == JobStatus.queued:
        job.status = JobStatus.cancelled
        job.finished_at = utcnow()
    elif job.status == JobStatus.running:
        job.cancel_requested = True
    return job


def retry_job(session: Session, *, job_id: int, checkpoint_exists: Callable[[str], bool]) -> Job:
    """Queue a failed or cancelled job again with its attempts reset (resuming from its checkpoint if still stored)."""
    job = get_job(session, job_id)
    if job.status not in (JobStatus.failed, JobStatus.cancelled):
        raise ConflictError(f"job {job_id} is {job.status}: only a failed or cancelled job can be retried")
    if job.checkpoint is not None and not checkpoint_exists(job.checkpoint):
        job.checkpoint = job.checkpoint_epoch = None  # collected since it failed: start over
    job.status, job.attempts, job.cancel_requested = JobStatus.queued, 0, False
    job.worker = job.heartbeat_at = job.started_at = job.finished_at = job.enqueued_at = None
    job.error = job.traceback = job.result = None
    return job


# progress fields that say where a job is, as (count, total, label)
_WHERE_FIELDS = (("step", "total_steps", "step"), ("epoch", "epochs", "epoch"), ("images_done", "images", "image"),
                 ("target_index", "targets", "target"))


def last_seen(progress: dict[str, Any] | None) -> str:
    """Where a job's recorded progress says it was, e.g. "at step 57/240 (epoch 2/3, stage train)"."""
    progress = progress or {}
    parts = [f"{label} {progress[key]}" + (f"/{progress[total]}" if progress.get(total) is not None else "")
             for key, total, label in _WHERE_FIELDS if key in progress]
    if "stage" in progress:
        parts.append(f"stage {progress['stage']}")
    if not parts:
        return "before its first progress report"
    return f"at {parts[0]} ({', '.join(parts[1:])})" if len(parts) > 1 else f"at {parts[0]}"


def worker_died_reason(job: Job) -> str:
    """The error of a job whose every attempt's worker died: how often, and where it was last seen."""
    beat = f", last heartbeat {as_utc(job.heartbeat_at):%Y-%m-%d %H:%M:%S} UTC" if job.heartbeat_at else ""
    return (f"worker died {job.attempts} times: last seen {last_seen(job.progress)}{beat}; "
            f"retry it with POST /v1/jobs/{job.id}/retry")


def fail_job(job: Job, error: str) -> None:
    """Record a failure the job itself could not record (its worker died, or was ended for its memory)."""
    job.status, job.finished_at, job.worker = JobStatus.failed, utcnow(), None
    job.error, job.traceback = error, None


def claim(factory: sessionmaker[Session], job_id: int, worker: str, stale_after_s: float,
          max_attempts: int | None = None) -> Job | None:
    """Mark the job running for this worker, or return None when it is finished or live elsewhere.

    A job already claimed `max_attempts` times with no outcome recorded lost its worker each time: it fails.
    """
    with transaction(factory) as session:
        job = session.get(Job, job_id, with_for_update=True)
        if job is None or job.status in TERMINAL_STATUSES:
            return None
        if job.status == JobStatus.running and job.heartbeat_at is not None:
            age = (utcnow() - as_utc(job.heartbeat_at)).total_seconds()
            if age < stale_after_s and job.worker != worker:
                return None  # a duplicate delivery while the first copy still beats
        if job.cancel_requested:
            job.status, job.finished_at = JobStatus.cancelled, utcnow()
            return None
        if max_attempts is not None and job.attempts >= max_attempts:
            log.error("job %s: %s", job.id, worker_died_reason(job))
            fail_job(job, worker_died_reason(job))
            return None
        job.status = JobStatus.running
        job.attempts += 1
        job.worker = worker
        job.heartbeat_at = utcnow()
        job.started_at = job.started_at or utcnow()
        job.error = job.traceback = None
        return job


class JobContext:
    """What a running job sees: its params, progress reporting, cancellation, and a heartbeat thread."""

    def __init__(
        self, factory: sessionmaker[Session], job: Job, heartbeat_interval_s: float,
        cancel_poll_s: float = DEFAULT_CANCEL_POLL_S,
    ) -> None:
        self.factory = factory
        self.job_id = job.id
        self.kind = job.kind
        self.params: dict[str, Any] = dict(job.params)
        self.attempts = job.attempts
        self.checkpoint = job.checkpoint
        self.checkpoint_epoch = job.checkpoint_epoch
        self._progress: dict[str, Any] = dict(job.progress or {})
        self._cancel = False
        self._cancel_checked = time.monotonic()
        self._lock = threading.Lock()
        self._flush_lock = threading.Lock()
        self._dirty = True
        self._stop = threading.Event()
        self._interval = heartbeat_interval_s
        self._cancel_poll_s = cancel_poll_s
        self._thread = threading.Thread(target=self._beat_forever, name=f"heartbeat-{job.id}", daemon=True)

    def __enter__(self) -> JobContext:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.flush()

    def progress(self, **fields: Any) -> None:
        """Record progress (written at the next heartbeat, so every step stays cheap)."""
        with self._lock:
            self._progress.update(fields)
            self._dirty = True

    def current_progress(self) -> dict[str, Any]:
        """The progress reported so far, including what the next heartbeat has yet to write."""
        with self._lock:
            return dict(self._progress)

    def cancelled(self) -> bool:
        """Whether a user asked to stop; polled from the database at most every cancel_poll_s (a step's cost)."""
        now = time.monotonic()
        if not self._cancel and now - self._cancel_checked > self._cancel_poll_s:
            self._cancel_checked = now
            with self.factory() as session:
                self._cancel = bool(session.scalar(select(Job.cancel_requested).where(Job.id == self.job_id)))
        return self._cancel

    def check_cancelled(self) -> None:
        if self.cancelled():
            raise JobCancelled(f"job {self.job_id} cancelled")

    def save_checkpoint(self, blob_sha: str, epoch: int, **progress: Any) -> None:
        """Record the blob of the last finished epoch's training state as the resume point, and `progress` with it.

        One transaction: what goes with the epoch (its history, the kept checkpoints) and the resume point reach
        the database together, so a worker killed at any moment leaves the job at one epoch's end, never with a
        resume point ahead of the history a resumed run carries on.
        """
        self._write(progress, checkpoint=blob_sha, checkpoint_epoch=epoch)
        self.checkpoint, self.checkpoint_epoch = blob_sha, epoch

    def flush(self) -> None:
        self._write({})

    def _write(self, progress: dict[str, Any], **columns: Any) -> None:
        """Apply `progress` and write the progress (if changed), the heartbeat and `columns` in one UPDATE.

        One write at a time, snapshot and write together: the heartbeat thread's write of an older snapshot
        could otherwise commit after the job's own and leave stale progress in the database.
        """
        with self._flush_lock:
            with self._lock:
                self._progress.update(progress)
                values: dict[str, Any] = {"heartbeat_at": utcnow(), **columns}
                if self._dirty or progress:
                    values["progress"] = dict(self._progress)
                    self._dirty = False
            with transaction(self.factory) as session:
                session.execute(update(Job).where(Job.id == self.job_id).values(**values))
                self._cancel = bool(session.scalar(select(Job.cancel_requested).where(Job.id == self.job_id)))

    def _beat_forever(self) -> None:
        while not self._stop.wait(self._interval):
            try:
                self.flush()
            except Exception:  # noqa: BLE001 - a missed beat must not kill the job
                log.exception("heartbeat for job %s failed", self.job_id)


def run_job(
    factory: sessionmaker[Session],
    job_id: int,
    handler: Callable[[JobContext], dict[str, Any] | None],
    *,
    heartbeat_interval_s: float,
    stale_after_s: float,
    cancel_poll_s: float = DEFAULT_CANCEL_POLL_S,
    worker: str | None = None,
    on_deferred: Callable[[Job, float], None] | None = None,
    max_attempts: int | None = None,
    memory_limit_bytes: int | None = None,
) -> str | None:
    """Claim the job, run `handler`, and record the outcome; a finished job returns at once (idempotent).

    A handler that raises `JobDeferred` puts the job back to `queued`, and `on_deferred` re-sends it later.
    With `memory_limit_bytes`, a process whose resident memory passes it fails the job and ends itself.
    """
    worker = worker or f"{socket.gethostname()}:{threading.get_native_id()}"
    job = claim(factory, job_id, worker, stale_after_s, max_attempts)
    if job is None:
        return None
    started = time.monotonic()
    status, result, error, trace = JobStatus.succeeded, None, None, None
    try:
        with JobContext(factory, job, heartbeat_interval_s, cancel_poll_s) as ctx, \
                _memory_cap(factory, ctx, memory_limit_bytes):
            result = handler(ctx)
    except JobCancelled:
        status = JobStatus.cancelled
    except JobDeferred as deferred:
        with transaction(factory) as session:
            row = session.get(Job, job_id)
            row.status, row.worker = JobStatus.queued, None
            row.attempts -= 1  # waiting is not a failed attempt
            row.enqueued_at = utcnow()
        if on_deferred is not None:
            on_deferred(row, deferred.delay_s)
        return JobStatus.queued
    except Exception as exc:  # noqa: BLE001 - every failure is recorded on the job
        status, error = JobStatus.failed, f"{type(exc).__name__}: {exc}"
        trace = "".join(tb.format_exception(exc))[-4000:]
        log.exception("job %s failed", job_id)
    with transaction(factory) as session:
        row = session.get(Job, job_id)
        row.status = status
        row.finished_at = utcnow()
        row.result = result
        row.error, row.traceback = error, trace
        progress = dict(row.progress or {})
        progress["elapsed_s"] = round(time.monotonic() - started, 3)
        row.progress = progress
    return status


def _memory_cap(factory: sessionmaker[Session], ctx: JobContext, limit_bytes: int | None) -> Any:
    """A watchdog that fails the job, saying where it was, when this process passes `limit_bytes` resident."""
    if limit_bytes is None:
        return nullcontext()

    def fail(resident: int) -> None:
        progress = ctx.current_progress()
        error = (f"memory limit exceeded: the worker held {resident / MIB:,.0f} MB resident, above its "
                 f"{limit_bytes / MIB:,.0f} MB cap (C4L_WORKER_MEMORY_LIMIT_MB), {last_seen(progress)}; "
                 "the worker process was ended")
        log.error("job %s: %s", ctx.job_id, error)
        with transaction(factory) as session:
            row = session.get(Job, ctx.job_id)
            if row is not None and row.status not in TERMINAL_STATUSES:
                row.progress = progress
                fail_job(row, error)

    return MemoryWatchdog(limit_bytes, fail)


def stale_running_jobs(session: Session, *, queue: str, stale_after_s: float) -> list[Job]:
    """Running jobs whose heartbeat stopped: their worker died."""
    cutoff = utcnow() - timedelta(seconds=stale_after_s)
    return list(session.scalars(
        select(Job).where(Job.queue == queue, Job.status == JobStatus.running, Job.heartbeat_at < cutoff)
    ))
