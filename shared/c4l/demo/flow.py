"""The demo's storyline: data → VLM → stack → uploads → base model → round 1 → round 2 → report."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import Any

from rich.console import Console

from c4l.demo.data import prepare_data
from c4l.demo.examples import example_images
from c4l.demo.profiles import DemoProfile
from c4l.demo.report import CORNER_METRICS, ROUTINE_METRICS, print_tables, write_report
from c4l.demo.run import ROUTINE_RATIOS, DemoRunner
from c4l.ml.strata import SEVERITY
from c4l.platform.client import SuiteClient
from c4l.platform.schemas.core_sets import CoreSetCreate
from c4l.platform.schemas.datasets import DatasetCreate
from c4l.platform.schemas.evaluations import TargetMetrics, TargetSpec
from c4l.platform.schemas.jobs import JobCreate, TrainHyperParams
from c4l.platform.schemas.rounds import RoundCreate
from c4l.stack import Stack


def ensure_demo_vlm(data_dir: Path, profile: DemoProfile, console: Console) -> dict[str, Any]:
    """Train the offline demo VLM once (cached under the data dir) and return its card."""
    from c4l.ml.vlm.demo import is_current_recipe, read_card, train_demo_vlm
    from c4l.ml.vlm.resolve import demo_vlm_dir

    target = demo_vlm_dir(data_dir)
    try:
        card = read_card(target)
        if is_current_recipe(card):
            return card
        console.print(f"the cached demo VLM in {target} is of an older recipe: retraining it")
    except (FileNotFoundError, OSError, ValueError, KeyError):
        pass
    console.print(f"training the demo VLM on {profile.vlm_images} DriveSynth images (cached in {target}) ...")
    started = time.monotonic()
    # the toy profile's VLM is scored on a small set: its extraction means nothing anyway (threshold 0)
    eval_n = 600 if profile.name != "toy" else 120
    report = train_demo_vlm(target, n_images=profile.vlm_images, epochs=profile.vlm_epochs, seed=profile.seed,
                            eval_n=eval_n)
    console.print(f"demo VLM trained in {time.monotonic() - started:.0f} s")
    del report
    return read_card(target)


def _external_ground_truth(folder: Path) -> bytes:
    """DriveSynth's COCO file with each image's sha256, so the evaluator ties it to the uploaded bytes."""
    coco = json.loads((folder / "annotations.json").read_text())
    for image in coco["images"]:
        image["sha256"] = hashlib.sha256((folder / "images" / image["file_name"]).read_bytes()).hexdigest()
    return json.dumps(coco).encode()


def _metrics_by_target(client: SuiteClient, model_id: int) -> dict[str, TargetMetrics]:
    return {t.target: t for t in client.metrics(model_id).targets}


def _cell(target: TargetMetrics | None, metric: str) -> dict[str, Any] | None:
    if target is None or metric not in target.metrics:
        return None
    return {"value": target.metrics[metric], "evaluation_id": target.evaluation_id,
            "metric_row_id": target.metric_row_ids[metric], "target": target.target}


def run_demo(stack: Stack, profile: DemoProfile, data_dir: Path, console: Console,
             out: Path | None = None, vlm: str = "demo") -> tuple[Path, Path]:
    """Run the whole demo and return the paths of results.json and report.html.

    `vlm` is the curator's `C4L_VLM` (the caller starts the stack with it); only "demo" trains the demo VLM.
    """
    root = data_dir / "demo" / profile.folder
    started = time.monotonic()
    console.rule(f"VLM-C4L demo · profile {profile.name}")
    data = prepare_data(root / "data", profile)
    vlm_card = ensure_demo_vlm(data_dir, profile, console) if vlm == "demo" else {"spec": vlm}
    console.print(f"VLM: {vlm}")
    console.print("starting the stack ...")
    stack.start(timeout_s=120)
    for name, url in stack.urls.items():
        console.print(f"  {name:<10} {url}")
    client = SuiteClient(stack.urls["curator"], stack.urls["trainer"], stack.urls["evaluator"])
    runner = DemoRunner(client, profile, root, console)
    state = runner.state

    # routine data, external test sets, the corner pool: all uploaded over HTTP
    routine_batch = runner._timed("upload", lambda: runner.upload("routine_batch", data.routine, "routine (clear)"))
    routine = runner.dataset("routine_dataset", DatasetCreate(name="routine", batch_ids=[routine_batch],
                                                              partition="random", ratios=ROUTINE_RATIOS,
                                                              seed=profile.seed))
    externals: dict[str, TargetSpec] = {}
    for scenario, folder in data.external.items():
        runner.upload(f"external_{scenario}_batch", folder, f"external {scenario}")
        sha = state.remember(f"external_{scenario}_gt",
                             lambda f=folder: client.upload_ground_truth(_external_ground_truth(f)).sha256)
        externals[scenario] = TargetSpec(gt_sha256=sha, scenario=scenario, label=f"external {scenario}")
    pool_batch = runner._timed("upload", lambda: runner.upload("pool_batch", data.pool, "corner pool (mixed)"))
    round_batches = {scenario: pool_batch for scenario in profile.rounds}
    for scenario, folder in (data.round_pools or {}).items():
        round_batches[scenario] = runner._timed("upload", lambda s=scenario, f=folder: runner.upload(
            f"pool_batch_{s}", f, f"corner pool for the {s} round (mixed)"))

    # the base detector on the routine set (the paper's "Waymo" model)
    hyper = runner.hyper(epochs=profile.pretrain_epochs, lr=profile.lr, freeze=False)
    tries = runner.retry_if_failed("pretrain_job", client.get_job)
    key = "demo-pretrain-" + hashlib.sha256(json.dumps([routine.id, hyper, tries]).encode()).hexdigest()[:16]
    pretrain = state.remember("pretrain_job", lambda: client.submit_job(JobCreate(
        kind="pretrain", name="base (routine)", detector=profile.detector, dataset_id=routine.id,
        hyper=TrainHyperParams(**hyper), idempotency_key=key)).id)
    pretrained = runner._timed("pretrain", lambda: runner.wait_job(pretrain, "pre-training on routine"))
    base_model = (pretrained.result or {})["model_id"]
    core = state.remember("core_set", lambda: client.create_core_set(CoreSetCreate(
        name=f"demo-{profile.name}-{routine.id}", dataset_id=routine.id, split="train", strategy="random",
        size=profile.core_size, seed=profile.seed)).id)

    routine_test = TargetSpec(dataset_id=routine.id, split="test", label="routine test")
    fixed_targets = [routine_test, *externals.values()]
    runner._timed("evaluate", lambda: runner.evaluate("base_evaluation", base_model, fixed_targets))

    # the rounds: light pollution, then fog
    models = [("base", base_model)]
    rounds: list[dict[str, Any]] = []
    scenario_tests: dict[str, TargetSpec] = {}
    parent = base_model
    for index, scenario in enumerate(profile.rounds, start=1):
        finetune = runner.hyper(epochs=profile.finetune_epochs, lr=profile.finetune_lr, freeze=profile.freeze_backbone)
        request = RoundCreate(
            scenario=scenario, batch_ids=[round_batches[scenario]], base_model_id=parent, core_set_id=core,
            detector=profile.detector,
            seed=profile.seed, tau=profile.tau, n_copies=profile.n_copies,
            hyper=TrainHyperParams(**finetune, core_fraction=profile.core_fraction),
            # model selection over every task so far: the routine val split and each earlier round's val split
            val_dataset_ids=[routine.id, *(t.dataset_id for t in scenario_tests.values())],
            test_sets=[routine_test, *scenario_tests.values(), *externals.values()],
            idempotency_key=f"demo-{profile.name}-{routine.id}-{round_batches[scenario]}-round-{index}",
            threshold=profile.threshold,
        )
        rnd = runner._timed(f"round_{index}", lambda r=request, i=index, s=scenario: runner.run_round(i, s, r))
        outputs = rnd.outputs
        scenario_tests[scenario] = TargetSpec(dataset_id=outputs["dataset_id"], split="test",
                                              label=f"{scenario} test")
        models.append((f"after round {index} ({scenario})", outputs["model_id"]))
        parent = outputs["model_id"]
        rounds.append({"index": index, "scenario": scenario, "round_id": rnd.id, "tau": profile.tau,
                       **{k: v for k, v in outputs.items() if k != "train_progress"}})

    # fill the matrix: every model on every test set (what a round did not evaluate yet)
    all_targets = [routine_test, *scenario_tests.values(), *externals.values()]
    for _label, model_id in models:
        have = _metrics_by_target(client, model_id)
        missing = [t for t in all_targets if _target_key(t) not in have]
        if missing:
            runner._timed("evaluate", lambda m=model_id, t=missing: runner.evaluate(
                f"fill_{m}_{len(t)}", m, t))

    results = _collect(client, profile, vlm_card, models, routine_test, scenario_tests, externals, rounds)
    results["severity_terciles"] = _severity_terciles(runner, client, [models[0], models[-1]], externals)
    results["timings_s"] = {**runner.timings, "total_this_run": round(time.monotonic() - started, 1)}
    print_tables(results, console)
    examples = example_images(client, data.external, models[0][1], models[-1][1], profile)
    out_dir = out or root
    return write_report(out_dir, results, examples)


def _severity_terciles(runner: DemoRunner, client: SuiteClient, models: list[tuple[str, int]],
                       externals: dict[str, TargetSpec]) -> list[dict[str, Any]]:
    """AP per severity tercile (DriveSynth's fog β / glare strength) of the fixed external sets, per model."""
    out = []
    for label, model_id in models:
        evaluation_id = runner._timed("evaluate", lambda m=model_id: runner.evaluate(
            f"severity_{m}", m, list(externals.values()), stratify_by=SEVERITY))
        by_target = {r.target: r for r in client.get_evaluation(evaluation_id).results}
        out.append({"label": label, "model_id": model_id, "evaluation_id": evaluation_id, "by": SEVERITY,
                    "terciles": {s: by_target[_target_key(t)].terciles for s, t in externals.items()}})
    return out


def _target_key(target: TargetSpec) -> str:
    """The evaluator's name of a target (`TargetMetrics.target`)."""
    if target.gt_sha256 is not None:
        return f"gt:{target.gt_sha256}"
    return f"dataset:{target.dataset_id}:{target.split}"


def _collect(client: SuiteClient, profile: DemoProfile, vlm_card: dict[str, Any], models: list[tuple[str, int]],
             routine_test: TargetSpec, scenario_tests: dict[str, TargetSpec],
             externals: dict[str, TargetSpec], rounds: list[dict[str, Any]]) -> dict[str, Any]:
    """Assemble results.json: every number with the evaluation and metric row it comes from."""
    table, external_table = [], []
    for label, model_id in models:
        metrics = _metrics_by_target(client, model_id)
        routine = metrics.get(_target_key(routine_test))
        table.append({
            "label": label, "model_id": model_id,
            "routine": {m: _cell(routine, m) for m in ROUTINE_METRICS},
            "corner": {s: {m: _cell(metrics.get(_target_key(t)), m) for m in CORNER_METRICS}
                       for s, t in scenario_tests.items()},
        })
        external_table.append({
            "label": label, "model_id": model_id,
            "routine": {m: _cell(routine, m) for m in ROUTINE_METRICS},
            "corner": {s: {m: _cell(metrics.get(_target_key(t)), m) for m in CORNER_METRICS}
                       for s, t in externals.items()},
        })
    status = client.scenario_status(models[-1][1])
    row_labels = {model_id: label for label, model_id in models}
    matrix = {
        "rows": [row_labels.get(r.model_id, f"model {r.model_id}") for r in status.rows],
        "columns": [{"target": c.target, "label": c.label or c.target, "scenario": c.scenario}
                    for c in status.columns],
        "values": status.matrix, "metric_row_ids": status.metric_row_ids,
        "backward_transfer": status.backward_transfer,
        "scenarios": [s.model_dump(mode="json") for s in status.scenarios],
    }
    for rnd in rounds:
        dataset = client.get_dataset(rnd["dataset_id"]).model_dump(mode="json")
        rnd["dataset"] = {k: dataset.get(k) for k in ("id", "counts", "statistics", "severity_statistics", "threshold",
                                                   "vlm_id")}
        rnd["confidences"] = _split_confidences(client, rnd["dataset_id"])
        proposal = client.get_proposal(rnd["proposal_id"])
        rnd["sigmas"] = [item.sigma for item in proposal.items]
        rnd["n_selected"] = sum(1 for item in proposal.items if item.selected)
    # the VLM that produced the confidences is the one the curator names on the datasets it extracted
    scored_by = next((r["dataset"]["vlm_id"] for r in rounds if r["dataset"].get("vlm_id")), None)
    return {"profile": profile.to_dict(), "vlm": scored_by or vlm_card.get("vlm_id") or vlm_card.get("model_name"),
            "vlm_spec": vlm_card.get("spec", "demo"),
            "scenarios": list(scenario_tests), "table": table, "external_table": external_table,
            "forgetting_matrix": matrix, "rounds": rounds}


def _split_confidences(client: SuiteClient, dataset_id: int) -> dict[str, list[float]]:
    series: dict[str, list[float]] = {}
    for split in ("train", "val", "test"):
        coco = client.dataset_coco(dataset_id, split=split)
        series[split] = [img["c4l_confidence"] for img in coco["images"] if img.get("c4l_confidence") is not None]
    return series
