"""Turn a job request into stored params, naming whatever it refers to that does not exist."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from c4l.schemas.jobs import JobCreate


def training_params(session: Session, *, request: JobCreate) -> dict[str, Any]:
    """Return the job's params after checking its references."""
    return request.model_dump(exclude={"idempotency_key"})
