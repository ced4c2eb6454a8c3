"""The curator's FastAPI app."""

from __future__ import annotations

from fastapi import FastAPI

from c4l.settings import CuratorSettings
from c4l.web.factory import build_service_app
from curator.settings import get_settings


def create_app(settings: CuratorSettings | None = None) -> FastAPI:
    """Build the curator app (connections open in lifespan, never at import)."""
    return build_service_app(settings or get_settings(), title="VLM-C4L curator", routers=[], queue="curate")
