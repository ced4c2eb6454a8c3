"""Images (content-addressed), their stored CLIP embeddings and per-scenario confidences."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import ForeignKey, Index, LargeBinary, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from c4l.platform.db.base import Base, utcnow


class Image(Base):
    __tablename__ = "images"

    id: Mapped[int] = mapped_column(primary_key=True)
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    width: Mapped[int]
    height: Mapped[int]
    format: Mapped[str] = mapped_column(String(8))
    size_bytes: Mapped[int]
    # file name it first arrived under
    source: Mapped[str] = mapped_column(String(512))
    # COCO annotations of this image (bbox xywh, category_id, iscrowd, plus any extra CODA fields); the
    # first upload that brings annotations sets them
    annotations: Mapped[list[Any] | None]
    # the extra keys of its COCO images[] record, JSON scalars (e.g. DriveSynth's "severity"); set like annotations
    attributes: Mapped[dict[str, Any] | None]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class ImageEmbedding(Base):
    """One L2-normalised float16 image embedding per (image, VLM): new prompts re-score without re-encoding."""

    __tablename__ = "image_embeddings"
    # ids only grow (AUTOINCREMENT on SQLite, a sequence on Postgres), so a VLM's row count and largest id
    # tell a curator worker whether the pool it holds in memory is still the stored one
    __table_args__ = (UniqueConstraint("image_id", "vlm_id"), Index(None, "vlm_id", "id"),
                      {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(primary_key=True)
    image_id: Mapped[int] = mapped_column(ForeignKey("images.id", ondelete="CASCADE"))
    vlm_id: Mapped[str] = mapped_column(String(200))
    dim: Mapped[int]
    vector: Mapped[bytes] = mapped_column(LargeBinary)


class ImageScore(Base):
    """C_s of one image under one VLM; a re-score replaces a (scenario, VLM)'s rows, one key range of the table.

    No foreign keys: the rows are derived (a re-score rebuilds them from the stored pool) and are written only
    for image ids read from `image_embeddings` (whose image_id is one), a scenario the job has just read and a
    `vlms` key it has just made; nothing deletes images, scenarios or VLMs, and every reader joins to them.
    Postgres checks a foreign key per inserted row: with three, writing a 100k re-score took 2.3-4.0 s here,
    without them 0.4-0.6 s (DESIGN-NOTES.md, "Scores keyed by integers").
    """

    __tablename__ = "image_scores"
    # no rowid on SQLite: the rows live in the primary key's b-tree, one index less to write per score
    __table_args__ = ({"sqlite_with_rowid": False},)

    scenario_id: Mapped[int] = mapped_column(primary_key=True)
    vlm_key: Mapped[int] = mapped_column(primary_key=True)
    image_id: Mapped[int] = mapped_column(primary_key=True, index=True)
    # a double as before: Postgres hands a real back as its shortest decimal, no longer the float32 computed
    confidence: Mapped[float]
