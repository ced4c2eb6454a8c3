"""`/v1/models`: trained detectors and their cards."""

from __future__ import annotations

from fastapi import APIRouter, Query

from c4l.errors import not_found
from c4l.schemas.models import ModelRead
from c4l.web.deps import SessionDep
from c4l.db.models import DetectorModel
from sqlalchemy import select

router = APIRouter(prefix="/models", tags=["models"])


@router.get("", response_model=list[ModelRead])
def list_models(session: SessionDep, limit: int = Query(100, gt=0, le=1000)) -> list[ModelRead]:
    rows = session.scalars(select(DetectorModel).order_by(DetectorModel.id.desc()).limit(limit))
    return [ModelRead.model_validate(row) for row in rows]


@router.get("/{model_id}", response_model=ModelRead)
def read_model(model_id: int, session: SessionDep) -> ModelRead:
    row = session.get(DetectorModel, model_id)
    if row is None:
        raise not_found("model", model_id)
    return ModelRead.model_validate(row)
