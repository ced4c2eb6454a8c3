"""Stored scenario confidences: the integer key that names a VLM in each score row, and bulk writes of a pool."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from c4l.platform.db.base import utcnow
from c4l.platform.db.bulk import copy_columns, insert_missing, upsert_values
from c4l.platform.db.models import ImageScore, Vlm

COLUMNS = ("scenario_id", "vlm_key", "image_id", "confidence")


def vlm_key(session: Session, vlm_id: str) -> int | None:
    """The key of `vlm_id` in score rows, or None when it never scored anything."""
    return session.scalar(select(Vlm.id).where(Vlm.name == vlm_id))


def ensure_vlm_key(session: Session, vlm_id: str) -> int:
    """The key of `vlm_id`, registered on first use (safe when workers register it at once)."""
    insert_missing(session, Vlm, [{"name": vlm_id, "created_at": utcnow()}], key="name")
    key = vlm_key(session, vlm_id)
    assert key is not None
    return key


def _rows(scenario_id: int, key: int, image_ids: Sequence[int] | np.ndarray,
          confidences: np.ndarray) -> list[tuple[int, int, int, float]]:
    ids = np.asarray(image_ids).tolist()
    return [(scenario_id, key, i, c) for i, c in zip(ids, np.asarray(confidences).tolist(), strict=True)]


def replace_scores(session: Session, *, scenario_id: int, vlm_key: int, image_ids: Sequence[int] | np.ndarray,
                   confidences: np.ndarray) -> None:
    """Make these the only scores of (scenario, VLM): one key range deleted, the pool's rows bulk-inserted."""
    session.execute(delete(ImageScore).where(ImageScore.scenario_id == scenario_id, ImageScore.vlm_key == vlm_key))
    ids = np.asarray(image_ids)
    copy_columns(session, ImageScore, COLUMNS, [np.full(len(ids), scenario_id), np.full(len(ids), vlm_key), ids,
                                                np.asarray(confidences, dtype=np.float64)])


def upsert_scores(session: Session, *, scenario_id: int, vlm_key: int, image_ids: Sequence[int] | np.ndarray,
                  confidences: np.ndarray) -> None:
    """Write the scores of some images (a scored batch), overwriting theirs; other images' scores stay."""
    upsert_values(session, ImageScore, COLUMNS, _rows(scenario_id, vlm_key, image_ids, confidences),
                  keys=("scenario_id", "vlm_key", "image_id"), update=("confidence",))
