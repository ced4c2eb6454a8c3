"""The `curate` queue's worker: `celery -A curator.tasks worker -Q curate`."""

from __future__ import annotations

from c4l.queue.worker import make_worker_app
from curator.settings import get_settings

HANDLERS: dict = {}
celery_app = make_worker_app("curate", get_settings, HANDLERS)
