"""The trainer through its real API and a real Celery worker, on both backends: pretrain, replay fine-tune,
resume after kill -9, cancel, determinism, bad input, and the `c4l jobs` / `c4l models` client.

Datasets and core sets are written straight into the database (the curator and evaluator make them in
production); images are tiny (128x80) so each CPU epoch takes a second or two.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select
from typer.testing import CliRunner

from c4l.cli.main import app as cli
from c4l.platform.db.engine import transaction
from c4l.platform.db.models import DetectorModel, Image, Job
from c4l.platform.jobs.lifecycle import run_job
from c4l.platform.runtime import Runtime
from c4l.platform.settings import Settings, get_settings
from c4l.stack import Stack
from tests.conftest import wait_for, wait_job
from tests.integration.trainer_data import add_core_set_version, add_dataset, add_images

pytestmark = pytest.mark.integration

HYPER = {"epochs": 2, "batch_size": 8, "seed": 0}


@dataclass
class World:
    """One backend's running stack plus the rows the tests train on."""

    stack: Stack
    runtime: Runtime
    client: httpx.Client
    routine: int  # 64 train / 16 val images
    routine_augmented: int  # the same images, 2 augmented copies each: longer epochs for kill/cancel
    fog: int  # 24 train / 12 val foggy images, augmented
    core_version: int  # 16 routine train images
    routine_images: list[int]

    @property
    def trainer(self) -> str:
        return self.stack.urls["trainer"]

    def submit(self, body: dict) -> dict:
        response = self.client.post(f"{self.trainer}/v1/jobs", json=body)
        assert response.status_code == 202, response.text
        return response.json()

    def job(self, job_id: int) -> dict:
        return self.client.get(f"{self.trainer}/v1/jobs/{job_id}").json()

    def finish(self, job_id: int, timeout_s: float = 150) -> dict:
        return wait_job(self.client, self.trainer, job_id, timeout_s=timeout_s)

    def models_of_job(self, job_id: int) -> int:
        with self.runtime.sessions() as session:
            return session.scalar(
                select(func.count()).select_from(DetectorModel).where(DetectorModel.job_id == job_id)
            )


@pytest.fixture(scope="module")
def world(stack: Stack) -> World:
    settings = Settings(
        data_dir=stack.data_dir,
        database_url=stack.env.get("C4L_DATABASE_URL"),
        broker_url=stack.env.get("C4L_BROKER_URL"),
    )
    runtime = Runtime(settings)
    routine = add_images(runtime, 80, seed=0)
    fog = add_images(runtime, 36, seed=1, domain="fog")
    routine_ds = add_dataset(runtime, train=routine[:64], val=routine[64:], name="routine")
    augmented_ds = add_dataset(
        runtime, train=routine[:64], val=routine[64:72], name="routine-aug", augmentation={"copies": 2}
    )
    fog_ds = add_dataset(
        runtime,
        train=fog[:24],
        val=fog[24:],
        name="fog",
        kind="extracted",
        augmentation={"copies": 1, "transforms": ["hflip", "color"]},
    )
    core = add_core_set_version(runtime, image_ids=routine[:16], dataset_id=routine_ds, name="routine-core")
    with httpx.Client(timeout=30) as client:
        yield World(stack, runtime, client, routine_ds, augmented_ds, fog_ds, core, routine)
    runtime.close()


@pytest.fixture(scope="module")
def pretrained(world: World) -> dict:
    """A finished pretrain of fcos_tiny on 64 images for 2 epochs: the job and its model."""
    job = world.submit(
        {"kind": "pretrain", "dataset_id": world.routine, "name": "routine-base", "hyper": HYPER}
    )
    final = world.finish(job["id"])
    assert final["status"] == "succeeded", (final["error"], final["traceback"])
    model = world.client.get(f"{world.trainer}/v1/models/{final['result']['model_id']}").json()
    return {"job": final, "model": model}


def run_cli(world: World, *args: str) -> tuple[int, str]:
    """Run `c4l ...` in-process against this stack's trainer; return (exit code, stdout + stderr)."""
    get_settings.cache_clear()
    try:
        result = CliRunner().invoke(cli, list(args), env={"C4L_TRAINER_URL": world.trainer, "COLUMNS": "200"})
    finally:
        get_settings.cache_clear()
    if result.exception and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.output


def test_pretrain_makes_one_model_whose_card_says_how(world: World, pretrained: dict) -> None:
    job, model = pretrained["job"], pretrained["model"]
    assert job["attempts"] == 1 and job["checkpoint_epoch"] == 2
    progress = job["progress"]
    assert progress["epoch"] == 2 and progress["step"] == progress["total_steps"] == 16
    assert {"loss", "eta_s", "images_per_s"} <= set(progress)
    card = model["card"]
    assert model["architecture"] == card["architecture"] == "fcos_tiny"
    assert model["classes"] == card["classes"] == ["vehicle", "pedestrian", "cyclist"]
    assert model["parent_id"] is None and model["job_id"] == job["id"] and model["name"] == "routine-base"
    assert card["dataset"]["id"] == world.routine
    assert card["dataset"]["split_counts"] == {"train": 64, "val": 16}
    assert card["hyper"]["epochs"] == 2 and card["seed"] == 0 and card["code_version"]["c4l"]
    assert [e["epoch"] for e in card["epochs"]] == [1, 2]
    assert card["epochs"][-1]["loss"] < card["epochs"][0]["loss"]  # it learns
    assert card["best_val"]["metric"] == "ap" and card["best_val"]["value"] is not None
    assert card["training_time_s"] > 0
    assert world.models_of_job(job["id"]) == 1


def test_replay_finetune_card_names_parent_and_data_versions(world: World, pretrained: dict) -> None:
    base = pretrained["model"]
    job = world.submit(
        {
            "kind": "replay_finetune",
            "base_model_id": base["id"],
            "dataset_id": world.fog,
            "core_set_version_id": world.core_version,
            "hyper": {**HYPER, "core_fraction": 0.25},
            "val_dataset_ids": [world.routine],
        }
    )
    final = world.finish(job["id"])
    assert final["status"] == "succeeded", (final["error"], final["traceback"])
    model = world.client.get(f"{world.trainer}/v1/models/{final['result']['model_id']}").json()
    card = model["card"]
    assert model["parent_id"] == base["id"] == card["parent_model_id"]
    assert card["dataset_id"] == world.fog and card["dataset"]["split_counts"] == {"train": 24, "val": 12}
    assert card["core_set_version_id"] == world.core_version
    assert card["core_set_version"]["n_members"] == 16
    # 24 corner images + 1 augmented copy each, 2 of every 8 samples from the core set; an epoch draws one
    # corner sample per image (originals and copies alike), so the copy does not double the steps
    assert card["replay"] == {
        "n_core": 16,
        "n_corner": 48,
        "corner_images": 24,
        "epoch_unit": "images",
        "core_per_batch": 2,
        "corner_per_batch": 6,
        "core_fraction": 0.25,
        "steps_per_epoch": 4,
    }
    assert card["augmentation"]["copies"] == 1
    # model selection averaged the fog val split and the routine val split (the task not to forget)
    assert card["best_val"]["sets"] == {"own": 12, f"dataset:{world.routine}": 16}
    assert model["weights_sha256"] != base["weights_sha256"]
    listed = world.client.get(f"{world.trainer}/v1/models", params={"parent_id": base["id"]}).json()
    assert [m["id"] for m in listed] == [model["id"]]


def test_same_seed_gives_the_same_weights(world: World, pretrained: dict) -> None:
    # the twin goes through `c4l jobs submit`, which follows it with a progress bar until it ends
    code, output = run_cli(
        world,
        "jobs",
        "submit",
        "pretrain",
        "--dataset",
        str(world.routine),
        "--epochs",
        "2",
        "--batch-size",
        "8",
        "--seed",
        "0",
        "--json",
    )
    assert code == 0, output
    twin = json.loads(output[output.index("{") :])
    assert twin["status"] == "succeeded" and twin["id"] != pretrained["job"]["id"]
    assert twin["result"]["weights_sha256"] == pretrained["model"]["weights_sha256"]


@pytest.mark.slow  # a 5-epoch job killed and resumed, ~25 s per backend; `make test-slow`
def test_kill_9_mid_training_resumes_from_the_last_epoch_checkpoint(world: World) -> None:
    epochs = 5
    job = world.submit(
        {
            "kind": "pretrain",
            "dataset_id": world.routine_augmented,
            # progress reaches the database only at each 1 s heartbeat, and on a quiet machine an epoch can
            # take about that long: five epochs leave room to see one mid-run whatever the machine's speed
            "hyper": {"epochs": epochs, "batch_size": 2, "seed": 1},
        }
    )

    def past_a_checkpoint_with_epochs_to_go() -> bool:
        seen = world.job(job["id"])
        return bool(seen["checkpoint_epoch"]) and 2 <= (seen["progress"].get("epoch") or 0) <= epochs - 2

    worker = next(c for c in world.stack.children if c.name == "train-worker" and c.process.poll() is None)
    try:
        wait_for(past_a_checkpoint_with_epochs_to_go, 300, interval_s=0.1, message="a checkpoint mid-run")
        world.stack.kill(worker)
        killed = world.job(job["id"])
    finally:  # the module's later tests need a train worker whatever happened here
        if worker.process.poll() is not None:
            world.stack.start_worker("train")
    # the checkpoint epoch is written synchronously at each epoch's end, so after the kill it is exact
    resumed = killed["checkpoint_epoch"]
    assert killed["status"] == "running" and 1 <= resumed < epochs, killed
    assert killed["progress"]["step"] < killed["progress"]["total_steps"]

    final = world.finish(job["id"], timeout_s=180)
    assert final["status"] == "succeeded", (final["error"], final["traceback"])
    assert final["attempts"] == 2 and final["checkpoint_epoch"] == epochs
    assert final["progress"]["resumed_from_epoch"] == resumed
    assert [r["attempt"] for r in final["progress"]["resumes"]] == [2]
    assert [h["epoch"] for h in final["progress"]["epoch_history"]] == list(range(1, epochs + 1))
    assert world.models_of_job(job["id"]) == 1
    model = world.client.get(f"{world.trainer}/v1/models/{final['result']['model_id']}").json()
    assert model["card"]["resumed_from_epoch"] == resumed and model["card"]["attempts"] == 2
    assert [e["epoch"] for e in model["card"]["epochs"]] == list(range(1, epochs + 1))
    log = (world.stack.data_dir / "logs" / "train-worker.log").read_text(errors="replace")
    assert f"job {job['id']} attempt 2: resuming from the epoch-{resumed} checkpoint" in log


def test_cancel_mid_job_leaves_no_model_and_frees_the_worker(world: World) -> None:
    job = world.submit(
        {"kind": "pretrain", "dataset_id": world.routine_augmented, "hyper": {"epochs": 50, "batch_size": 8}}
    )
    wait_for(lambda: (world.job(job["id"])["progress"].get("step") or 0) >= 2, 120, message="training steps")
    code, output = run_cli(world, "jobs", "cancel", str(job["id"]))
    assert code == 0 and "cancel requested" in output, output
    final = world.finish(job["id"], timeout_s=30)
    assert final["status"] == "cancelled"
    assert final["progress"]["step"] < final["progress"]["total_steps"]
    assert world.models_of_job(job["id"]) == 0
    follower = world.submit({"kind": "smoke", "seconds": 0.2})
    assert world.finish(follower["id"], timeout_s=60)["status"] == "succeeded"


def test_a_job_that_raises_is_failed_with_message_and_traceback(world: World) -> None:
    images = add_images(world.runtime, 4, seed=7)
    dataset = add_dataset(world.runtime, train=images, name="lost-bytes")
    with world.runtime.sessions() as session:
        lost = session.get(Image, images[2])
    Path(world.runtime.blobs.path(lost.sha256)).unlink()
    job = world.submit({"kind": "pretrain", "dataset_id": dataset, "hyper": {"epochs": 1}})
    final = world.finish(job["id"], timeout_s=60)
    assert final["status"] == "failed"
    assert final["error"] == (
        f"MissingImageError: image {lost.id}: blob {lost.sha256} is missing from the blob store"
    )
    assert "Traceback" in final["traceback"] and "load_training_data" in final["traceback"]
    assert world.models_of_job(job["id"]) == 0


def test_a_finished_job_delivered_again_returns_at_once(world: World, pretrained: dict) -> None:
    job_id = pretrained["job"]["id"]

    def must_not_run(ctx: object) -> None:
        raise AssertionError("a succeeded job ran again")

    assert (
        run_job(world.runtime.sessions, job_id, must_not_run, heartbeat_interval_s=1, stale_after_s=6) is None
    )
    again = world.job(job_id)
    assert again["status"] == "succeeded" and again["attempts"] == 1
    assert world.models_of_job(job_id) == 1


def test_a_retention_recipe_fine_tunes_and_records_its_val_choices(world: World, pretrained: dict) -> None:
    base = pretrained["model"]
    job = world.submit({
        "kind": "replay_finetune", "base_model_id": base["id"], "dataset_id": world.fog,
        "core_set_version_id": world.core_version, "hyper": HYPER, "val_dataset_ids": [world.routine],
        "retention": "distill_interpolate",
    })
    final = world.finish(job["id"])
    assert final["status"] == "succeeded", (final["error"], final["traceback"])
    card = world.client.get(f"{world.trainer}/v1/models/{final['result']['model_id']}").json()["card"]
    record = card["retention"]
    assert record["retention"] == "distill_interpolate"
    tried = record["interpolation"]["tried"]
    assert set(tried) == {"0.3", "0.5", "0.7", "0.85", "1.0"}
    assert record["interpolation"]["alpha"] in (0.3, 0.5, 0.7, 0.85, 1.0)
    # the kept α is the best on the job's val sets (mean val AP of the routine and fog tasks)
    assert record["interpolation"]["val_metric"] == max(v for v in tried.values())
    assert all("distill" in e["losses"] for e in card["epochs"])


def test_bad_input_is_404_or_422_naming_it(world: World, pretrained: dict) -> None:
    with transaction(world.runtime.sessions) as session:
        hollow = DetectorModel(architecture="fcos_tiny", classes=["vehicle"], card={}, weights_sha256=None)
        session.add(hollow)
        session.flush()
        hollow_id = hollow.id
    val_only = add_dataset(world.runtime, val=world.routine_images[:4], train=[], name="no-train")
    no_val = add_dataset(world.runtime, train=world.routine_images[:4], val=[], name="no-val")
    base = pretrained["model"]["id"]
    cases = [
        ({"kind": "pretrain", "dataset_id": 99999}, 404, "dataset 99999 not found"),
        (
            {"kind": "replay_finetune", "dataset_id": world.fog, "base_model_id": 99999},
            404,
            "model 99999 not found",
        ),
        (
            {
                "kind": "replay_finetune",
                "dataset_id": world.fog,
                "base_model_id": base,
                "core_set_version_id": 99999,
            },
            404,
            "core-set version 99999 not found",
        ),
        (
            {"kind": "pretrain", "dataset_id": world.routine, "detector": "yolo9000"},
            422,
            "detector: unknown detector 'yolo9000'; choose one of: ",
        ),
        (
            {"kind": "pretrain", "dataset_id": val_only},
            422,
            f"dataset_id: dataset {val_only} has no training images",
        ),
        (
            {"kind": "replay_finetune", "dataset_id": world.fog, "base_model_id": hollow_id},
            422,
            f"base_model_id: model {hollow_id} has no weights",
        ),
        ({"kind": "pretrain"}, 422, "dataset_id: required for a pretrain job"),
        (
            {"kind": "pretrain", "dataset_id": world.routine, "retention": "distill"},
            422,
            "retention: distill keeps what a base model knew; a pretrain job has none",
        ),
        (
            {"kind": "replay_finetune", "dataset_id": world.fog, "base_model_id": base, "retention": "ewc"},
            422,
            "retention: ewc estimates its Fisher on the previous tasks' data",
        ),
        (
            {"kind": "replay_finetune", "dataset_id": world.fog, "base_model_id": base, "retention": "magic"},
            422,
            "retention:",
        ),
        ({"kind": "replay_finetune", "dataset_id": world.fog}, 422, "base_model_id: required"),
        (
            {"kind": "pretrain", "dataset_id": world.routine, "hyper": {"core_fraction": 0.5}},
            422,
            "hyper.core_fraction: needs a core_set_version_id",
        ),
        (
            {"kind": "pretrain", "dataset_id": world.routine, "val_dataset_ids": [99999]},
            404,
            "dataset 99999 not found",
        ),
        (
            {"kind": "pretrain", "dataset_id": world.routine, "val_dataset_ids": [world.routine]},
            422,
            f"val_dataset_ids[0]: dataset {world.routine} is already in model selection",
        ),
        (
            {"kind": "pretrain", "dataset_id": world.routine, "val_dataset_ids": [no_val]},
            422,
            f"val_dataset_ids[0]: dataset {no_val} has no val images",
        ),
        ({"kind": "pretrain", "dataset_id": world.routine, "hyper": {"epochs": 0}}, 422, "hyper.epochs:"),
        ({"kind": "pretrain", "dataset_id": world.routine, "hyper": {"lr": 0}}, 422, "hyper.lr:"),
        (
            {"kind": "pretrain", "dataset_id": world.routine, "hyper": {"batch_size": 0}},
            422,
            "hyper.batch_size:",
        ),
    ]
    with world.runtime.sessions() as session:
        jobs_before = session.scalar(select(func.count()).select_from(Job))
    for body, status, detail in cases:
        response = world.client.post(f"{world.trainer}/v1/jobs", json=body)
        assert response.status_code == status, (body, response.text)
        assert response.json()["detail"].startswith(detail), (body, response.json())
    assert "fcos_tiny" in world.client.post(f"{world.trainer}/v1/jobs", json=cases[3][0]).json()["detail"]
    with world.runtime.sessions() as session:
        assert session.scalar(select(func.count()).select_from(Job)) == jobs_before  # nothing was queued


def test_cli_shows_lists_and_reads_models(world: World, pretrained: dict) -> None:
    job_id, model_id = pretrained["job"]["id"], pretrained["model"]["id"]
    code, output = run_cli(world, "jobs", "show", str(job_id))
    assert code == 0 and f"job {job_id} (pretrain): succeeded, attempt 1" in output, output
    assert f"model {model_id}" in output
    code, output = run_cli(world, "jobs", "list", "--kind", "pretrain", "--json")
    assert code == 0 and job_id in [j["id"] for j in json.loads(output)]
    code, output = run_cli(world, "models", "list")
    assert code == 0 and "routine-base" in output, output
    code, output = run_cli(world, "models", "show", str(model_id))
    assert code == 0 and json.loads(output)["card"]["dataset_id"] == world.routine
    code, output = run_cli(world, "jobs", "show", "99999")
    assert code == 1 and "job 99999 not found" in output
    code, output = run_cli(world, "jobs", "submit", "pretrain", "--dataset", "99999", "--no-wait")
    assert code == 1 and "dataset 99999 not found" in output


def test_weights_download_is_safetensors_with_the_stored_hash(world: World, pretrained: dict) -> None:
    import hashlib

    from safetensors import safe_open

    model = pretrained["model"]
    response = world.client.get(f"{world.trainer}/v1/models/{model['id']}/weights")
    assert response.status_code == 200
    assert hashlib.sha256(response.content).hexdigest() == model["weights_sha256"]
    path = world.stack.data_dir / "downloaded.safetensors"
    path.write_bytes(response.content)
    with safe_open(str(path), framework="pt") as handle:
        assert "head.regression_head.bbox_reg.bias" in set(handle.keys())
    assert world.client.get(f"{world.trainer}/v1/models/99999/weights").status_code == 404
