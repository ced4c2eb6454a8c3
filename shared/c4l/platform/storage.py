"""Which blobs the rows name, as what kind, and how many bytes each kind takes (`GET /v1/storage`).

A blob is needed while a row names it: a `*sha256` column (images, model weights), a live job's resume
checkpoint, or any sha256 inside a JSON document (model cards list their kept checkpoints, evaluation targets
their ground truths, job params and results whatever they name). JSON columns are found on the metadata, so
a new one is scanned unless it is listed in `JSON_WITHOUT_BLOBS`: forgetting a column keeps blobs, never
loses them.
"""

from __future__ import annotations

import shutil
from collections.abc import Collection, Iterator
from datetime import datetime
from functools import cache
from pathlib import Path
from typing import Any

from sqlalchemy import JSON, Column, String, func, select
from sqlalchemy.orm import Session

from c4l.platform.blobs import SHA256_RE, BlobStore
from c4l.platform.db.base import Base, as_utc
from c4l.platform.db.bulk import chunks
from c4l.platform.db.models import ImageEmbedding, Job, JobStatus
from c4l.platform.schemas.storage import DiskSpace, StorageRead, Usage

# a blob named twice counts under the first of these (an image row beats a mention in a job's params)
BLOB_KINDS = ("images", "weights", "checkpoints", "ground_truths", "other")
_RANK = {kind: rank for rank, kind in enumerate(BLOB_KINDS)}
_SHA_COLUMN_KINDS = {"images.sha256": "images", "models.weights_sha256": "weights"}
# JSON columns that never name a blob; scanning `images.annotations` would read every COCO box there is
JSON_WITHOUT_BLOBS = frozenset({
    "images.annotations", "batches.categories", "datasets.ratios", "datasets.batch_ids", "datasets.categories",
    "datasets.augmentation", "scenarios.positive_prompts", "scenarios.neutral_prompts", "models.classes",
})
# a job's resume point is needed only while the job can still run: a finished job never resumes
LIVE_JOB_STATUSES = (JobStatus.queued, JobStatus.running)
_LIVE_ONLY = frozenset({"jobs.progress"})


@cache
def _reference_columns() -> tuple[tuple[Column[Any], ...], tuple[Column[Any], ...]]:
    """The `*sha256` string columns and the JSON columns that may name blobs, from the metadata."""
    sha_columns, json_columns = [], []
    for table in Base.metadata.sorted_tables:
        for column in table.columns:
            name = f"{table.name}.{column.name}"
            if isinstance(column.type, JSON):
                if name not in JSON_WITHOUT_BLOBS and name not in _LIVE_ONLY:
                    json_columns.append(column)
            elif isinstance(column.type, String) and column.name.endswith("sha256"):
                sha_columns.append(column)
    return tuple(sha_columns), tuple(json_columns)


def shas_in(document: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[str, str]]:
    """Every sha256 string inside a JSON document, with the kind its place says it names."""
    if isinstance(document, dict):
        for key, value in document.items():
            yield from shas_in(value, (*path, str(key)))
    elif isinstance(document, list):
        for value in document:
            yield from shas_in(value, path)
    elif isinstance(document, str) and SHA256_RE.fullmatch(document):
        yield _kind_at(path), document


def _kind_at(path: tuple[str, ...]) -> str:
    if any(key.startswith("checkpoint") for key in path):  # checkpoint, checkpoints, checkpoints_dropped
        return "checkpoints"
    last = path[-1] if path else ""
    if last == "gt_sha256":
        return "ground_truths"
    if last == "weights_sha256":
        return "weights"
    return "other"


class _Found(dict[str, str]):
    """sha256 -> kind, keeping the first kind in BLOB_KINDS order; ignores shas outside `only`."""

    def __init__(self, only: Collection[str] | None) -> None:
        super().__init__()
        self.only = only

    def note(self, kind: str, sha: str | None) -> None:
        if sha is None or (self.only is not None and sha not in self.only):
            return
        if sha not in self or _RANK[kind] < _RANK[self[sha]]:
            self[sha] = kind


def blob_references(
    session: Session, *, only: Collection[str] | None = None, except_job: int | None = None
) -> dict[str, str]:
    """Every sha256 a row needs, with the kind it names; `only` narrows the answer (a re-check of a few).

    `except_job` leaves out that job's own resume point: a job pruning its checkpoints asks who else needs them.
    """
    found = _Found(only)
    sha_columns, json_columns = _reference_columns()
    for column in sha_columns:
        kind = _SHA_COLUMN_KINDS.get(f"{column.table.name}.{column.name}", "other")
        query = select(column).where(column.is_not(None))
        if only is None:
            values: Any = session.scalars(query)
        else:
            values = [v for part in chunks(list(only)) for v in session.scalars(query.where(column.in_(part)))]
        for sha in values:
            found.note(kind, sha)
    for column in json_columns:
        for document in session.scalars(select(column).where(column.is_not(None))):
            for kind, sha in shas_in(document):
                found.note(kind, sha)
    live = select(Job.id, Job.checkpoint, Job.progress).where(Job.status.in_(LIVE_JOB_STATUSES))
    for job_id, checkpoint, progress in session.execute(live):
        if job_id == except_job:
            continue
        found.note("checkpoints", checkpoint)
        for kind, sha in shas_in(progress or {}):
            found.note(kind, sha)
    return dict(found)


def running_jobs_since(session: Session) -> datetime | None:
    """When the oldest running job started: what it wrote since then may not be named by a row yet."""
    started = session.scalar(select(func.min(Job.started_at)).where(Job.status == JobStatus.running))
    return as_utc(started) if started is not None else None


def disk_space(path: Path) -> DiskSpace | None:
    """Free and total bytes of the file system holding `path`, or None when it does not exist yet."""
    try:
        usage = shutil.disk_usage(path)
    except FileNotFoundError:
        return None
    return DiskSpace(path=str(path), free_bytes=usage.free, total_bytes=usage.total)


def storage_usage(session: Session, *, blobs: BlobStore, data_dir: Path) -> StorageRead:
    """Count every stored blob under the kind of row that names it, plus the database's embeddings."""
    references = blob_references(session)
    kinds = {kind: Usage() for kind in (*BLOB_KINDS, "unreferenced")}
    total = Usage()
    for blob in blobs.iter_blobs():
        kinds[references.get(blob.sha256, "unreferenced")].add(blob.size)
        total.add(blob.size)
    count, size = session.execute(
        select(func.count(), func.coalesce(func.sum(func.length(ImageEmbedding.vector)), 0))
    ).one()
    return StorageRead(
        blob_store=blobs.url,
        total=total,
        kinds=kinds,
        embeddings=Usage(count=count, bytes=int(size)),
        disk=disk_space(data_dir),
    )
