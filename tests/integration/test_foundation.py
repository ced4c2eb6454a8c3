"""The foundation through real processes: health, errors, auth and a job round trip on both backends."""

from __future__ import annotations

import httpx
import pytest

from c4l.stack import Stack
from tests.conftest import wait_for, wait_job

pytestmark = pytest.mark.integration


def test_every_service_reports_database_and_broker(stack: Stack) -> None:
    for name, url in stack.urls.items():
        body = httpx.get(f"{url}/healthz").json()
        assert body == {"status": "ok", "service": name, "database": "ok", "broker": "ok"}


def test_smoke_job_goes_queued_running_succeeded(stack: Stack) -> None:
    trainer = stack.urls["trainer"]
    with httpx.Client(timeout=10) as client:
        created = client.post(f"{trainer}/v1/jobs", json={"kind": "smoke", "seconds": 3})
        assert created.status_code == 202
        job = created.json()
        assert job["status"] == "queued" and job["attempts"] == 0
        seen = set()

        def running() -> bool:
            seen.add(client.get(f"{trainer}/v1/jobs/{job['id']}").json()["status"])
            return "running" in seen

        wait_for(running, 60, message="the smoke job to run")
        final = wait_job(client, trainer, job["id"])
    assert final["status"] == "succeeded"
    assert final["attempts"] == 1
    assert final["result"] == {"slept_s": 3.0}
    assert final["progress"]["step"] == final["progress"]["total_steps"]


def test_idempotency_key_returns_the_same_job(stack: Stack) -> None:
    trainer = stack.urls["trainer"]
    body = {"kind": "smoke", "seconds": 0, "idempotency_key": "retry-me"}
    first = httpx.post(f"{trainer}/v1/jobs", json=body)
    second = httpx.post(f"{trainer}/v1/jobs", json=body)
    assert first.status_code == 202 and second.status_code == 200
    assert first.json()["id"] == second.json()["id"]


def test_cancel_a_running_job(stack: Stack) -> None:
    trainer = stack.urls["trainer"]
    with httpx.Client(timeout=10) as client:
        job = client.post(f"{trainer}/v1/jobs", json={"kind": "smoke", "seconds": 60}).json()
        wait_for(lambda: client.get(f"{trainer}/v1/jobs/{job['id']}").json()["status"] == "running", 60,
                 message="the job to start")
        assert client.post(f"{trainer}/v1/jobs/{job['id']}/cancel").json()["cancel_requested"] is True
        final = wait_job(client, trainer, job["id"], timeout_s=30)
    assert final["status"] == "cancelled"


def test_unknown_route_is_json_404(stack: Stack) -> None:
    response = httpx.get(f"{stack.urls['curator']}/v1/nothing-here")
    assert response.status_code == 404
    assert response.json() == {"detail": "Not Found", "code": "not_found"}


def test_malformed_json_is_422_with_field_paths(stack: Stack) -> None:
    trainer = stack.urls["trainer"]
    broken = httpx.post(f"{trainer}/v1/jobs", content=b"{not json", headers={"content-type": "application/json"})
    assert broken.status_code == 422 and broken.json()["code"] == "invalid"
    bad_field = httpx.post(f"{trainer}/v1/jobs", json={"kind": "pretrain", "hyper": {"epochs": 0}})
    assert bad_field.status_code == 422
    assert bad_field.json()["errors"][0]["field"] == "hyper.epochs"
    assert "hyper.epochs" in bad_field.json()["detail"]


def test_unknown_job_is_404_naming_it(stack: Stack) -> None:
    response = httpx.get(f"{stack.urls['trainer']}/v1/jobs/999999")
    assert response.status_code == 404
    assert response.json() == {"detail": "job 999999 not found", "code": "not_found"}
