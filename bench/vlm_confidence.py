"""Does the VLM's confidence track how strongly an image shows its corner case? Measured on fresh DriveSynth.

    .venv/bin/python bench/vlm_confidence.py [--vlm demo] [--train-seeds 0,1,2,3,4] [--data-dir var]
        [--train-dir DIR] [--seed 30000] [--n-mixed 600] [--n-fog 200] [--n-glare 120] [--threads 1]
        [--graded FLOOR,CEILING,WEIGHT[,RANK]] [--calibrate-on positives] [--preprocess center_crop]
        [--out docs/results/vlm-confidence.json]

With the default `--vlm demo` one demo VLM per training seed is trained into --train-dir/seed-N (default a
fresh temp dir, so the numbers are those of the current recipe: captions that name the degree, the graded
C_s loss, logit scale calibrated on held-out frames; `--graded` trains other graded settings,
`--calibrate-on all` calibrates as recipe 3 did) unless that
dir already holds one; the table gives the mean and the range over the seeds, because one training run's
Spearman moves by +-0.3 and its share above 0.95 by +-0.2 from seed to seed (five seeds: three gave a share
0.05 lower than five did, docs/vlm.md). Any other `--vlm SPEC` (a
`C4L_VLM` form, e.g. a real CLIP checkpoint) is loaded as is, once. Then, on frames of a seed no training,
calibration or benchmark set uses:

- extraction precision / recall of fog and light_pollution on a fresh mixed pool (threshold 0.5) and the
  expected calibration error (10 bins) of C_s against "the image is of scenario s";
- among the fog (light-pollution) frames each scenario extracts: Spearman of C_s with the frame's severity
  from DriveSynth's meta (`captions.severity`: fog extinction beta; glare lift, how much the lens's stray light
  brightens the displayed frame), the share above 0.95 and quantiles of C_s.

Targets (issue 19): Spearman >= 0.5, share above 0.95 <= 0.30, precision >= 0.95, recall >= 0.90.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import open_clip
import torch
from scipy.stats import spearmanr

from c4l import __version__
from c4l.ml.synth import DEFAULT_SIZE, generate
from c4l.ml.synth.captions import severity
from c4l.ml.vlm.confidence import expected_calibration_error, extract
from c4l.ml.vlm.demo import CARD_FILE, load_demo_vlm, read_card, train_demo_vlm
from c4l.ml.vlm.graded import CALIBRATION_ROWS, GRADED_CALIBRATION_ROWS
from c4l.ml.vlm.preprocess import PREPROCESS_MODES
from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS
from c4l.ml.vlm.recipe import TARGET_SCENARIOS
from c4l.ml.vlm.resolve import load_vlm

TARGETS = {"spearman": 0.5, "share_above_0.95": 0.30, "precision": 0.95, "recall": 0.90}
SEVERITY_NAME = {"fog": "fog extinction beta (1/m)", "light_pollution": "glare lift (display brightening)"}
METRICS = ("precision", "recall", "ece", "spearman", "share_above_0.95")


def _scorer(vlm: str, data_dir: Path, train_dir: Path, threads: int,
            seed: int, graded: dict[str, Any], preprocess: str) -> tuple[Any, dict[str, Any] | None]:
    """The VLM to measure and, for the demo VLM, its card's training and calibration record."""
    if vlm != "demo":
        return load_vlm(vlm, data_dir=data_dir, threads=threads, preprocess=preprocess), None
    if not (train_dir / CARD_FILE).is_file():
        train_demo_vlm(train_dir, threads=threads, seed=seed, **graded,
                       progress=lambda stage, done, total: print(f"  {stage} {done}/{total}", file=sys.stderr))
    report = read_card(train_dir)["report"]
    return load_demo_vlm(train_dir, threads=threads, preprocess=preprocess), {
        k: report.get(k) for k in ("training", "calibration", "timing")
    }


def _graded(scorer: Any, name: str, samples: list[Any]) -> dict[str, Any]:
    """C_s of the scenario's own frames: how it spreads and how it follows severity among the extracted."""
    scenario = BUILTIN_SCENARIOS[name]
    conf = scorer.score_embeddings(scorer.encode_images([s.image for s in samples]), scenario)
    sev = np.asarray([severity(name, s.meta) for s in samples], dtype=np.float64)
    picked = extract(conf, scenario.threshold)
    c, v = conf[picked].astype(np.float64), sev[picked]
    rho = float(spearmanr(c, v).statistic) if picked.sum() > 2 else float("nan")
    return {
        "n": len(samples), "extracted": int(picked.sum()), "severity": SEVERITY_NAME[name],
        "spearman": round(rho, 3),
        "share_above_0.95": round(float(np.mean(c > 0.95)), 3) if len(c) else float("nan"),
        "confidence_quantiles": {q: round(float(np.quantile(c, float(q))), 3) for q in ("0.1", "0.5", "0.9")}
        if len(c) else {},
    }


def _scenario_rows(scorer: Any, mixed: list[Any], own: dict[str, list[Any]]) -> dict[str, Any]:
    """Every number of the table for one VLM: extraction on the mixed pool, grading on each scenario's frames."""
    embeddings = scorer.encode_images([s.image for s in mixed])
    truth = np.asarray([s.domain for s in mixed])
    scenarios = {}
    for name in TARGET_SCENARIOS:
        scenario = BUILTIN_SCENARIOS[name]
        conf = scorer.score_embeddings(embeddings, scenario)
        picked, actual = extract(conf, scenario.threshold), truth == name
        tp, fp, fn = int(np.sum(picked & actual)), int(np.sum(picked & ~actual)), int(np.sum(~picked & actual))
        scenarios[name] = {
            "precision": round(tp / (tp + fp), 3) if tp + fp else 1.0,
            "recall": round(tp / (tp + fn), 3) if tp + fn else 1.0,
            "tp": tp, "fp": fp, "fn": fn,
            "ece": round(expected_calibration_error(conf, actual), 4),
            **_graded(scorer, name, own[name]),
        }
    return scenarios


def _meets(row: dict[str, float]) -> dict[str, bool]:
    return {
        "spearman": row["spearman"] >= TARGETS["spearman"],
        "share_above_0.95": row["share_above_0.95"] <= TARGETS["share_above_0.95"],
        "precision": row["precision"] >= TARGETS["precision"],
        "recall": row["recall"] >= TARGETS["recall"],
    }


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per scenario and metric: mean, min and max over the runs; the targets are judged on the mean."""
    out = {}
    for name in TARGET_SCENARIOS:
        row: dict[str, Any] = {"severity": SEVERITY_NAME[name]}
        for metric in METRICS:
            values = [run["scenarios"][name][metric] for run in runs]
            row[metric] = round(float(np.mean(values)), 3)
            row[f"{metric}_range"] = [min(values), max(values)]
        row["meets"] = _meets(row)
        out[name] = row
    return out


def _graded_recipe(args: argparse.Namespace) -> dict[str, Any]:
    """train_demo_vlm's graded-loss arguments from --graded FLOOR,CEILING,WEIGHT[,RANK] (empty: the recipe's own).

    Without RANK the ranking term keeps the recipe's weight; RANK 0 trains recipe 2's cross-entropy alone.
    """
    recipe: dict[str, Any] = {"calibration_rows": args.calibrate_on}
    if not args.graded:
        return recipe
    values = [float(v) for v in args.graded.split(",")]
    if len(values) not in (3, 4):
        raise ValueError("three or four numbers")
    recipe.update(graded_range=(values[0], values[1]), graded_weight=values[2])
    if len(values) == 4:
        recipe["rank_weight"] = values[3]
    return recipe


def measure(args: argparse.Namespace, train_dir: Path) -> dict[str, Any]:
    """Train or load the VLM(s), render the fresh frames and compute every number of the table."""
    started = time.perf_counter()
    mixed = generate("mixed", args.n_mixed, args.seed, size=DEFAULT_SIZE)
    own = {"fog": generate("fog", args.n_fog, args.seed + 1, size=DEFAULT_SIZE),
           "light_pollution": generate("light_pollution", args.n_glare, args.seed + 2, size=DEFAULT_SIZE)}
    seeds = [int(s) for s in args.train_seeds.split(",")] if args.vlm == "demo" else [None]
    runs = []
    for seed in seeds:
        target = train_dir / f"seed-{seed}" if seed is not None else train_dir
        scorer, card = _scorer(args.vlm, Path(args.data_dir), target, args.threads, seed or 0, _graded_recipe(args),
                               args.preprocess)
        scenarios = _scenario_rows(scorer, mixed, own)
        for row in scenarios.values():
            row["meets"] = _meets(row)
        runs.append({"train_seed": seed, "vlm_id": scorer.vlm_id, "logit_scale": round(scorer.logit_scale, 3),
                     "demo_card": card, "scenarios": scenarios})
    return {
        "benchmark": "bench/vlm_confidence.py",
        "vlm": args.vlm, "train_seeds": seeds if args.vlm == "demo" else None,
        "graded": args.graded or "recipe default", "calibrate_on": args.calibrate_on if args.vlm == "demo" else None,
        "preprocess": args.preprocess,
        "frames": {"seed": args.seed, "size": list(DEFAULT_SIZE), "mixed": args.n_mixed,
                   "fog": args.n_fog, "light_pollution": args.n_glare},
        "targets": TARGETS, "summary": _summary(runs), "runs": runs,
        "wall_s": round(time.perf_counter() - started, 1), "threads": args.threads,
        "versions": {"c4l": __version__, "torch": torch.__version__, "open_clip": open_clip.__version__,
                     "python": platform.python_version()},
    }


def markdown(results: dict[str, Any]) -> str:
    """The table docs/vlm.md shows: per scenario the mean over the training seeds, with the range."""
    def cell(row: dict[str, Any], metric: str, fmt: str) -> str:
        low, high = row[f"{metric}_range"]
        one_value = low == high or not (np.isfinite(low) and np.isfinite(high))  # one run, or nothing extracted
        return format(row[metric], fmt) if one_value else f"{row[metric]:{fmt}} ({low:{fmt}} – {high:{fmt}})"

    lines = ["| scenario | precision | recall | ECE | Spearman (severity) | > 0.95 |", "|---|---|---|---|---|---|"]
    for name, r in results["summary"].items():
        lines.append(
            f"| {name} | {cell(r, 'precision', '.3f')} | {cell(r, 'recall', '.3f')} | {cell(r, 'ece', '.3f')} "
            f"| {cell(r, 'spearman', '.2f')} ({r['severity']}) | {cell(r, 'share_above_0.95', '.2f')} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--vlm", default="demo", help="a C4L_VLM spec; 'demo' trains the current recipe")
    parser.add_argument("--data-dir", default="var")
    parser.add_argument("--train-seeds", default="0,1,2,3,4", help="demo VLM training seeds, comma-separated")
    parser.add_argument("--train-dir", default=None,
                        help="where the demo VLMs are trained, one seed-N dir each (default: a temp dir)")
    parser.add_argument("--seed", type=int, default=30000)
    parser.add_argument("--n-mixed", type=int, default=600)
    parser.add_argument("--n-fog", type=int, default=200)
    parser.add_argument("--n-glare", type=int, default=120)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--graded", default="", metavar="FLOOR,CEILING,WEIGHT[,RANK]",
                        help="train the demo VLMs with these graded C_s targets, loss weight and ranking weight "
                        "instead of the recipe's (c4l.ml.vlm.graded; how they were chosen: docs/vlm.md)")
    parser.add_argument("--calibrate-on", default=GRADED_CALIBRATION_ROWS, choices=CALIBRATION_ROWS,
                        help="held-out rows the demo VLMs' logit scale is fitted on: each scenario's own frames "
                        "(the recipe) or all of them, as recipe 3 did (docs/vlm.md)")
    parser.add_argument("--preprocess", default="center_crop", choices=PREPROCESS_MODES,
                        help="how frames reach the encoder (docs/vlm.md, Preprocessing); training is unchanged")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    try:
        _graded_recipe(args)
    except ValueError:
        parser.error(f"--graded takes FLOOR,CEILING,WEIGHT[,RANK] as three or four numbers, got {args.graded!r}")
    with tempfile.TemporaryDirectory(prefix="c4l-vlm-confidence-") as tmp:
        results = measure(args, Path(args.train_dir) if args.train_dir else Path(tmp))
    print(markdown(results))
    print(json.dumps([{k: run[k] for k in ("train_seed", "vlm_id", "logit_scale")} for run in results["runs"]]))
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
