"""Fixtures shared by every suite: backends (SQLite + SQLite broker, Postgres + Redis) and a running stack."""

from __future__ import annotations

import os
import socket
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from c4l.stack import Stack, free_port

PG_URL = os.environ.get("C4L_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
REDIS_URL = os.environ.get("C4L_TEST_REDIS_URL", "redis://127.0.0.1:6379/11")


def _answers(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=1):
            return True
    except OSError:
        return False


@dataclass
class Backend:
    name: str
    env: dict[str, str]


def _reset_postgres() -> None:
    import sqlalchemy as sa

    engine = sa.create_engine(PG_URL)
    with engine.begin() as conn:
        conn.execute(sa.text("DROP SCHEMA IF EXISTS public CASCADE"))
        conn.execute(sa.text("CREATE SCHEMA public"))
    engine.dispose()


def _reset_redis() -> None:
    import redis

    client = redis.Redis.from_url(REDIS_URL)
    client.flushdb()
    client.close()


def make_backend(name: str, data_dir: Path) -> Backend:
    """Environment for one backend; Postgres + Redis is skipped, saying why, when they do not answer."""
    if name == "sqlite":
        return Backend(name, {"C4L_DATA_DIR": str(data_dir)})
    if not (_answers("127.0.0.1", 5432) and _answers("127.0.0.1", 6379)):
        pytest.skip("Postgres (127.0.0.1:5432) or Redis (127.0.0.1:6379) does not answer")
    _reset_postgres()
    _reset_redis()
    return Backend(name, {"C4L_DATA_DIR": str(data_dir), "C4L_DATABASE_URL": PG_URL,
                          "C4L_BROKER_URL": REDIS_URL})


BACKENDS = ["sqlite", "postgres_redis"]


def start_stack(data_dir: Path, backend: Backend, **env: str) -> Stack:
    ports = {"curator": free_port(), "trainer": free_port(), "evaluator": free_port()}
    # quick reconciling and heartbeats so tests see worker death within seconds
    test_env = {"C4L_HEARTBEAT_INTERVAL_S": "1", "C4L_HEARTBEAT_STALE_S": "6", "C4L_RECONCILE_INTERVAL_S": "1",
                **backend.env, **env}
    stack = Stack(data_dir=data_dir, ports=ports, env=test_env)
    stack.start(timeout_s=90)
    return stack


@pytest.fixture(scope="module", params=BACKENDS)
def stack(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    """The whole suite running as real processes on one backend (module-scoped: starting costs seconds)."""
    data_dir = tmp_path_factory.mktemp(f"stack-{request.param}-{uuid.uuid4().hex[:6]}")
    backend = make_backend(request.param, data_dir)
    running = start_stack(data_dir, backend)
    yield running
    running.stop()


def wait_for(predicate, timeout_s: float = 60.0, interval_s: float = 0.2, message: str = "condition"):  # type: ignore[no-untyped-def]
    """Poll `predicate` until it returns a truthy value, or fail naming what was awaited."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {message}")
        time.sleep(interval_s)


def wait_job(client: httpx.Client, base: str, job_id: int, statuses=("succeeded", "failed", "cancelled"),
             timeout_s: float = 300.0) -> dict:
    """Poll a job until its status is one of `statuses`; return its JSON."""
    seen: dict = {}

    def done() -> bool:
        seen.update(client.get(f"{base}/v1/jobs/{job_id}").json())
        return seen.get("status") in statuses

    wait_for(done, timeout_s, message=f"job {job_id} to reach {statuses} (last: {seen.get('status')})")
    return seen
