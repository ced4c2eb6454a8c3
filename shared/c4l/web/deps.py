"""FastAPI dependencies shared by the services, as `Annotated` aliases."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from celery import Celery
from fastapi import Depends, Request
from sqlalchemy.orm import Session

from c4l.blobs import BlobStore
from c4l.runtime import Runtime
from c4l.settings import ServiceSettings


def _runtime(request: Request) -> Runtime:
    return request.app.state.runtime


def _session(request: Request) -> Iterator[Session]:
    with request.app.state.runtime.sessions() as session:
        yield session


def _settings(request: Request) -> ServiceSettings:
    return request.app.state.settings


RuntimeDep = Annotated[Runtime, Depends(_runtime)]
SessionDep = Annotated[Session, Depends(_session)]
SettingsDep = Annotated[ServiceSettings, Depends(_settings)]


def _blobs(runtime: RuntimeDep) -> BlobStore:
    return runtime.blobs


def _celery(runtime: RuntimeDep) -> Celery:
    return runtime.celery


StoreDep = Annotated[BlobStore, Depends(_blobs)]
CeleryDep = Annotated[Celery, Depends(_celery)]
