"""Storage lifecycle on a running stack, both backends: checkpoint retention across a kill -9 and a resume,
then `c4l storage` and `c4l gc` deleting what no row names (a cancelled job's states, a failed upload) and
nothing a row needs.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import httpx
import pytest
from sqlalchemy import select

from c4l.platform.db.models import DetectorModel, Image
from c4l.platform.runtime import Runtime
from c4l.platform.settings import Settings
from c4l.stack import Stack
from tests.conftest import wait_for, wait_job
from tests.integration.test_trainer import run_cli  # `c4l ...` in-process against a world's trainer
from tests.integration.trainer_data import add_dataset, add_images

# slow: two 6-epoch jobs killed and resumed per backend (~2 min); `make test-slow`, which CI runs after `make test`
pytestmark = [pytest.mark.integration, pytest.mark.slow]


@dataclass
class World:
    stack: Stack
    runtime: Runtime
    client: httpx.Client
    dataset: int  # 48 train images, 2 augmented copies each, 16 val: epochs of a few seconds

    @property
    def trainer(self) -> str:
        return self.stack.urls["trainer"]

    def submit(self, hyper: dict) -> int:
        response = self.client.post(f"{self.trainer}/v1/jobs",
                                    json={"kind": "pretrain", "dataset_id": self.dataset, "hyper": hyper})
        assert response.status_code == 202, response.text
        return response.json()["id"]

    def job(self, job_id: int) -> dict:
        return self.client.get(f"{self.trainer}/v1/jobs/{job_id}").json()

    def stored(self) -> set[str]:
        return {b.sha256 for b in self.runtime.blobs.iter_blobs()}

    def checkpoints_stored(self) -> set[str]:
        """Every stored blob that is neither an image nor a model's weights."""
        with self.runtime.sessions() as session:
            named = set(session.scalars(select(Image.sha256))) | set(
                session.scalars(select(DetectorModel.weights_sha256)))
        return self.stored() - named


@pytest.fixture(scope="module")
def world(stack: Stack) -> World:
    settings = Settings(data_dir=stack.data_dir, database_url=stack.env.get("C4L_DATABASE_URL"),
                        broker_url=stack.env.get("C4L_BROKER_URL"))
    runtime = Runtime(settings)
    images = add_images(runtime, 64, seed=5)
    dataset = add_dataset(runtime, train=images[:48], val=images[48:], augmentation={"copies": 2})
    with httpx.Client(timeout=30) as client:
        yield World(stack, runtime, client, dataset)
    runtime.close()


def _best_epoch(history: list[dict]) -> int:
    """The engine's selection: the first epoch with the highest val AP."""
    return max(history, key=lambda h: (h["val_ap"], -h["epoch"]))["epoch"]


RESUMED_EPOCHS = 6


@pytest.fixture(scope="module")
def resumed(world: World) -> dict:
    """A 6-epoch job (keep=best) killed after its second checkpoint or later, with epochs to go, then resumed by a
    new worker: its job at the kill and at the end."""
    # batch 2: 24 steps an epoch; the kill lands wherever the job is, so no epoch has to outlast a poll
    job_id = world.submit({"epochs": RESUMED_EPOCHS, "batch_size": 2, "seed": 2, "keep": "best"})

    def two_checkpoints_and_epochs_to_go() -> bool:
        seen = world.job(job_id)
        return (seen["checkpoint_epoch"] or 0) >= 2 and (seen["progress"].get("epoch") or 0) <= RESUMED_EPOCHS - 2

    wait_for(two_checkpoints_and_epochs_to_go, 300, interval_s=0.1, message="a second checkpoint with epochs to go")
    worker = next(c for c in world.stack.children if c.name == "train-worker" and c.process.poll() is None)
    try:
        world.stack.kill(worker)
        killed = world.job(job_id)
        stored_at_kill = world.checkpoints_stored()
    finally:  # the module's later tests need a train worker whatever happened here
        world.stack.start_worker("train")
    assert killed["status"] == "running" and 2 <= killed["checkpoint_epoch"] < RESUMED_EPOCHS, killed
    final = wait_job(world.client, world.trainer, job_id, timeout_s=300)
    assert final["status"] == "succeeded", (final["error"], final["traceback"])
    return {"killed": killed, "stored_at_kill": stored_at_kill, "final": final}


def test_while_running_exactly_the_best_and_the_last_checkpoint_are_stored(resumed: dict) -> None:
    killed = resumed["killed"]
    last = killed["checkpoint_epoch"]
    # each epoch's history, kept checkpoints and resume point reach the database together at its end
    history = killed["progress"]["epoch_history"]
    assert [h["epoch"] for h in history][:last] == list(range(1, last + 1))
    kept = {c["epoch"]: c["sha256"] for c in killed["progress"]["checkpoints"]}
    assert set(kept) == {_best_epoch([h for h in history if h["epoch"] <= last]), last}
    # the poll kills right after an epoch's commit: a dropped checkpoint's blob may not be deleted yet, and then
    # the job names it as dropped (the resumed attempt deletes it; the next test checks nothing is left)
    dropped = {c["sha256"] for c in killed["progress"].get("checkpoints_dropped") or []}
    assert set(kept.values()) <= resumed["stored_at_kill"] <= set(kept.values()) | dropped


def test_a_job_killed_after_retention_resumes_and_keeps_only_its_best(world: World, resumed: dict) -> None:
    final, last = resumed["final"], resumed["killed"]["checkpoint_epoch"]
    assert final["attempts"] == 2 and final["progress"]["resumed_from_epoch"] == last
    assert [h["epoch"] for h in final["progress"]["epoch_history"]] == list(range(1, RESUMED_EPOCHS + 1))
    model = world.client.get(f"{world.trainer}/v1/models/{final['result']['model_id']}").json()
    card = model["card"]
    assert card["resumed_from_epoch"] == last and card["checkpoints"]["keep"] == "best"
    assert [c["epoch"] for c in card["checkpoints"]["kept"]] == [card["best_val"]["epoch"]]
    assert world.checkpoints_stored() == {card["checkpoints"]["kept"][0]["sha256"]}


def test_gc_deletes_a_cancelled_jobs_states_and_a_failed_upload_and_nothing_named(
    world: World, resumed: dict
) -> None:
    job_id = world.submit({"epochs": 50, "batch_size": 8, "keep": "all"})
    wait_for(lambda: (world.job(job_id)["checkpoint_epoch"] or 0) >= 1, 120, message="a first checkpoint")
    code, output = run_cli(world, "jobs", "cancel", str(job_id))
    assert code == 0, output
    cancelled = wait_job(world.client, world.trainer, job_id, timeout_s=60)
    assert cancelled["status"] == "cancelled"
    states = {c["sha256"] for c in cancelled["progress"]["checkpoints"]}
    failed_upload = world.runtime.blobs.put_bytes(b"bytes of an upload whose rows never committed")
    old = time.time() - 3 * 3600
    os.utime(world.runtime.blobs.path(failed_upload), (old, old))
    named_before = world.stored() - states - {failed_upload}

    code, output = run_cli(world, "storage")
    assert code == 0 and "images" in output and "checkpoints" in output and "unreferenced" in output, output
    code, output = run_cli(world, "gc", "--dry-run")  # the cancelled job's states are younger than an hour
    assert code == 0 and output.startswith("would delete 1 blobs") and failed_upload in output, output
    assert failed_upload in world.stored()

    code, output = run_cli(world, "gc", "--min-age-minutes", "0")
    assert code == 0 and output.startswith(f"deleted {len(states) + 1} blobs"), output
    assert world.stored() == named_before
    kept = resumed["final"]["result"]["model_id"]
    weights = world.client.get(f"{world.trainer}/v1/models/{kept}/weights")
    assert weights.status_code == 200
    health = world.client.get(f"{world.trainer}/healthz").json()
    assert health["status"] == "ok" and "warning" not in health
