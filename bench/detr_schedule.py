"""Choose a from-scratch detector's pre-training schedule on the benchmark's routine val split.

Trains each (detector, lr) base model the way `c4l bench paper` does (c4l.paper.training.train on the profile's
routine train split, best epoch by routine val AP) for `--epochs` epochs, one task per worker process of one
torch thread, and records the val AP of every epoch, the last epoch's training loss and the training CPU
seconds, so the epoch count can be read off the curve against a CPU budget. Every model is then evaluated on
the routine test split and the profile's fixed external corner-case sets: the base model's routine AP against
fcos_tiny's (trained on its own schedule in the same run) and the detector's no-fine-tune row (the paper's
Table 1 point).

    .venv/bin/python bench/detr_schedule.py \
        --tasks cascade_detr_tiny@2e-4,cascade_detr_tiny@6e-4,deformable_detr_tiny@2e-4,fcos_tiny \
        --epochs 16 --jobs 2 --out docs/results/detr-schedule.json

A task without `@lr` trains at the detector's own defaults; fcos_tiny always trains its profile's epochs.
The data is `--profile`'s (full by default) seed `--seed`, rendered once and cached under `--cache`. `--out`
appends the run to the file's `runs` (one file holds every run of a search); `--table FILE` prints
docs/benchmark.md's tables from such a file.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from c4l.paper.data import seed_data
from c4l.paper.profiles import PROFILES
from c4l.paper.training import evaluate, model_from, train

REFERENCE = "fcos_tiny"


def parse_task(text: str) -> tuple[str, float | None]:
    name, _, lr = text.partition("@")
    return name.strip(), float(lr) if lr else None


def run_task(task: str, profile_name: str, seed: int, epochs: int, cache: str) -> dict[str, Any]:
    """One base model: the val curve, its cost, and its test APs."""
    name, lr = parse_task(task)
    profile = PROFILES[profile_name].for_detector(name)
    if name != REFERENCE:
        profile = replace(profile, pretrain_epochs=epochs, pretrain_lr=lr if lr is not None else profile.pretrain_lr)
    data = seed_data(profile, seed, Path(cache))
    outcome = train(
        None, data.routine_train.records("routine"), [], {"routine_val": data.routine_val.records("routine")},
        profile, epochs=profile.pretrain_epochs, lr=profile.pretrain_lr, seed=seed, aug_copies=0,
        core_fraction=None, freeze_backbone=False,
    )
    started = time.process_time()
    sets = {"routine": data.routine_test.records("routine"),
            **{f"{s}/external": data.external[s].records() for s in profile.rounds}}
    scores = evaluate(model_from(profile, outcome.state), sets, profile.batch_size)
    summary = outcome.summary
    return {
        "task": task, "detector": name, "lr": profile.pretrain_lr, "epochs": profile.pretrain_epochs,
        "batch_size": profile.batch_size, "best_epoch": summary["best_epoch"],
        "best_val_ap": summary["best_val_mean_ap"], "val_history": summary["val_history"],
        "loss_last_epoch": summary["loss_last_epoch"], "optimizer_steps": summary["optimizer_steps"],
        "train_cpu_s": summary["cpu_s"], "train_wall_s": summary["wall_s"],
        "eval_cpu_s": round(time.process_time() - started, 1),
        "test": {k: {m: v[m] for m in ("ap", "ap50", "ar100")} for k, v in scores.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default="cascade_detr_tiny@2e-4,cascade_detr_tiny@6e-4,fcos_tiny")
    parser.add_argument("--profile", default="full")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--epochs", type=int, default=20, help="pre-training epochs of every task but fcos_tiny")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes, one torch thread each")
    parser.add_argument("--cache", default="/tmp/c4l-detr-schedule", help="where the rendered data is cached")
    parser.add_argument("--out", type=Path, default=None, help="append the run to this JSON file")
    parser.add_argument("--table", type=Path, default=None, help="print the tables of this file and exit")
    args = parser.parse_args()
    if args.table:
        print(tables(json.loads(args.table.read_text())))
        return
    tasks = [t for t in args.tasks.split(",") if t]
    if args.profile not in PROFILES:
        parser.error(f"unknown --profile {args.profile!r}: use one of {', '.join(PROFILES)}")
    for task in tasks:  # a bad task fails here, before any training
        try:
            name, _ = parse_task(task)
            PROFILES[args.profile].for_detector(name)
        except ValueError as exc:  # a non-number after @, or an unknown detector
            parser.error(f"--tasks {task!r}: {exc}")
    seed_data(PROFILES[args.profile], args.seed, Path(args.cache))  # render once, before the workers read it
    started, load_before = time.perf_counter(), os.getloadavg()[0]
    with ProcessPoolExecutor(args.jobs, initializer=torch.set_num_threads, initargs=(1,)) as pool:
        futures = [pool.submit(run_task, t, args.profile, args.seed, args.epochs, args.cache) for t in tasks]
        results = [f.result() for f in futures]
    reference = next((r for r in results if r["detector"] == REFERENCE), None)
    print(f"{'task':<28} {'best val':>8} {'@ep':>4} {'routine':>8} {'fog ext':>8} {'lp ext':>7} {'CPU s':>7} "
          f"{'x ref':>6}")
    for r in results:
        ratio = r["train_cpu_s"] / reference["train_cpu_s"] if reference else float("nan")
        test = r["test"]
        print(f"{r['task']:<28} {r['best_val_ap']:8.1f} {r['best_epoch']:4d} {test['routine']['ap']:8.1f} "
              f"{test.get('fog/external', {}).get('ap', float('nan')):8.1f} "
              f"{test.get('light_pollution/external', {}).get('ap', float('nan')):7.1f} "
              f"{r['train_cpu_s']:7.0f} {ratio:6.2f}")
        curve = " ".join(f"{h['routine_val']:.1f}" for h in r["val_history"])
        print(f"  val AP by epoch: {curve}")
    if args.out:
        append_run(args.out, {
            "command": shlex.join([".venv/bin/python", *sys.argv]), "date": time.strftime("%Y-%m-%d"),
            "load_before": round(load_before, 2), "load_after": round(os.getloadavg()[0], 2),
            "profile": args.profile, "seed": args.seed, "epochs": args.epochs, "jobs": args.jobs,
            "wall_s": round(time.perf_counter() - started, 1), "tasks": results,
        })


def append_run(path: Path, run: dict[str, Any]) -> None:
    """Add one run to the search's file (created if missing)."""
    doc = json.loads(path.read_text()) if path.is_file() else {"bench": "detr-schedule", "runs": []}
    doc["runs"].append(run)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    print(f"wrote {path}")


def tables(doc: dict[str, Any], every: int = 4) -> str:
    """The schedule table (val AP every `every` epochs, best, routine test, cost) and the no-fine-tune table."""
    tasks = [t for run in doc["runs"] for t in run["tasks"]]
    reference = next(t for t in tasks if t["detector"] == REFERENCE)
    epochs = "/".join(str(e) for e in range(every, max(t["epochs"] for t in tasks) + 1, every))
    lines = [f"| detector | lr | epochs | val AP at epoch {epochs} | best val AP (epoch) | routine test AP | "
             "last-epoch loss | pre-training CPU s (x fcos_tiny) |", "|---|---:|---:|---|---:|---:|---:|---:|"]
    for t in sorted(tasks, key=lambda t: (t["detector"] != REFERENCE, t["detector"], t["lr"])):
        curve = " / ".join(f"{h['routine_val']:.1f}" for h in t["val_history"][every - 1 :: every])
        lines.append(
            f"| {t['detector']} | {t['lr']:g} | {t['epochs']} | {curve} | {t['best_val_ap']:.1f} ({t['best_epoch']}) | "
            f"{t['test']['routine']['ap']:.1f} | {t['loss_last_epoch']:.2f} | "
            f"{t['train_cpu_s']:.0f} ({t['train_cpu_s'] / reference['train_cpu_s']:.2f}x) |")
    lines += ["", "| base model (no fine-tune) | lr | routine test AP | fog external AP | light pollution external AP "
              "| fog / routine |", "|---|---:|---:|---:|---:|---:|"]
    for t in sorted(tasks, key=lambda t: (t["detector"] != REFERENCE, t["detector"], t["lr"])):
        test = t["test"]
        routine, fog, glare = (test[k]["ap"] for k in ("routine", "fog/external", "light_pollution/external"))
        lines.append(f"| {t['detector']} | {t['lr']:g} | {routine:.1f} | {fog:.1f} | {glare:.1f} | "
                     f"{fog / routine if routine > 0 else float('nan'):.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
