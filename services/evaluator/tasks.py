"""The `evaluate` queue's worker: `celery -A evaluator.tasks worker -Q evaluate`."""

from __future__ import annotations

from c4l.queue.worker import make_worker_app
from evaluator.settings import get_settings

HANDLERS: dict = {}
celery_app = make_worker_app("evaluate", get_settings, HANDLERS)
