"""E_VLM and M on the corner pool: the VLM's confidences (the demo VLM unless --vlm), extraction, partitions."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from c4l.ml.families import one_family
from c4l.ml.partition import mean_partition, random_partition, split_statistics
from c4l.ml.vlm.confidence import extract
from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS, ScenarioPrompts
from c4l.paper.data import SynthSet
from c4l.paper.profiles import BenchProfile, digest

PARTITIONS: tuple[str, ...] = ("mean", "random")
Log = Callable[[str], None]


def resolve_vlm(data_dir: Path, profile: BenchProfile, threads: int, log: Log, *, spec: str = "demo",
                preprocess: str = "center_crop") -> tuple[Any, dict[str, Any]]:
    """The VLM `spec` names (a `C4L_VLM` form) and what results.json says about it.

    "demo" is the cached demo VLM under <data_dir>/models/demo-vlm/, trained once with train_demo_vlm if missing.
    """
    from c4l.ml.vlm.resolve import DEMO_SPEC, load_vlm, parse_vlm_spec

    parsed = parse_vlm_spec(spec)
    if parsed.kind != DEMO_SPEC:
        scorer = load_vlm(spec, data_dir=data_dir, threads=threads, preprocess=preprocess)
        return scorer, {"kind": parsed.kind, "spec": spec, "vlm_id": scorer.vlm_id, "preprocess": preprocess,
                        "model_name": parsed.model}
    from c4l.ml.vlm.demo import CARD_FILE, is_current_recipe, load_demo_vlm, read_card, train_demo_vlm
    from c4l.ml.vlm.resolve import demo_vlm_dir

    target = demo_vlm_dir(data_dir)
    if not (target / CARD_FILE).is_file():
        log(f"no demo VLM in {target}: training one ({profile.vlm_train}) ...")
        train_demo_vlm(target, threads=threads, **profile.vlm_train)
    elif not is_current_recipe(read_card(target)):
        log(f"the demo VLM in {target} is of an older recipe: retraining it ({profile.vlm_train}) ...")
        train_demo_vlm(target, threads=threads, **profile.vlm_train)
    card = read_card(target)
    scorer = load_demo_vlm(target, threads=threads, preprocess=preprocess)
    report = card.get("report", {})
    info = {
        "kind": "demo", "spec": spec, "vlm_id": scorer.vlm_id, "preprocess": preprocess, "path": str(target),
        "model_name": card.get("model_name"), "training": report.get("training"),
        "zero_shot": {k: {"precision": v.get("precision"), "recall": v.get("recall")}
                      for k, v in report.get("scores", {}).items()},
    }
    return scorer, info


def describe_scorer(scorer: Any) -> dict[str, Any]:
    """What to say about a VLM handed in by the caller (tests: a random-init tiny open_clip)."""
    return {"kind": "given", "vlm_id": scorer.vlm_id, "preprocess": getattr(scorer, "preprocess_mode", None)}


def pool_embeddings(scorer: Any, pool: SynthSet, cache_dir: Path, pool_key: str) -> np.ndarray:
    """Image embeddings of the pool (float16, L2-normalised), cached per VLM and pool."""
    path = cache_dir / f"embeddings-{digest(scorer.vlm_id, pool_key)}.npy"
    if path.is_file():
        return np.load(path, allow_pickle=False)
    embeddings = scorer.encode_images(list(pool.images), batch_size=64)
    np.save(path, embeddings)
    return embeddings


@dataclass
class Extraction:
    """One scenario's extracted subset of the pool and its two partitions (labels train/val/test per pick)."""

    scenario: ScenarioPrompts
    threshold: float
    confidences: np.ndarray  # C_s for every pool image
    picked: np.ndarray  # pool positions with C_s ≥ threshold, ascending
    labels: dict[str, list[str]]  # partition -> split label per picked image
    # images above the threshold left to another round's scenario, which scores them higher (one family each)
    excluded: int = 0

    def split(self, partition: str, split: str) -> np.ndarray:
        """Pool positions of one split of one partition."""
        mask = np.asarray(self.labels[partition]) == split
        return self.picked[mask]

    def report(self, pool: SynthSet) -> dict[str, Any]:
        """Extraction precision/recall against DriveSynth's true domains, split sizes and confidence balance."""
        truth = np.asarray(pool.domains) == self.scenario.name
        picked = np.zeros(len(pool), dtype=bool)
        picked[self.picked] = True
        tp, fp, fn = int(np.sum(picked & truth)), int(np.sum(picked & ~truth)), int(np.sum(~picked & truth))
        stats = {}
        for partition in PARTITIONS:
            with warnings.catch_warnings():
                # confidences saturate near 1, so ties make scipy fall back from the exact KS p-value; fine here
                warnings.simplefilter("ignore", RuntimeWarning)
                s = split_statistics(self.confidences[self.picked], self.labels[partition])
            stats[partition] = {
                "sizes": {k: v["count"] for k, v in s["splits"].items()},
                "mean_confidence": {k: v["mean"] for k, v in s["splits"].items()},
                "ks": s["ks"],
                **self._severity_balance(pool, partition),
            }
        return {
            "scenario": self.scenario.name, "threshold": self.threshold, "extracted": int(picked.sum()),
            "excluded_for_another_family": self.excluded,
            "true_positives": tp, "false_positives": fp, "false_negatives": fn,
            "precision": tp / (tp + fp) if tp + fp else 1.0, "recall": tp / (tp + fn) if tp + fn else 1.0,
            "partitions": stats,
        }


    def _severity_balance(self, pool: SynthSet, partition: str) -> dict[str, Any]:
        """Severity (fog beta / glare lift) per split of the picks that have one, and KS between splits."""
        if pool.severity is None:
            return {}
        values = pool.severity[self.picked]
        known = np.isfinite(values)
        labels = np.asarray(self.labels[partition])[known]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            s = split_statistics(values[known], labels.tolist())
        return {"mean_severity": {k: v["mean"] for k, v in s["splits"].items()}, "severity_ks": s["ks"]}


def _threshold(scenario: str, profile: BenchProfile) -> float:
    return BUILTIN_SCENARIOS[scenario].threshold if profile.threshold is None else profile.threshold


def extract_rounds(scorer: Any, embeddings: np.ndarray, profile: BenchProfile, seed: int) -> dict[str, Extraction]:
    """E_VLM and M for every round's scenario, each pool image in at most one scenario's family (c4l.ml.families):
    an image two rounds would extract goes to the one it scores highest on, so no test split holds another
    round's training image."""
    confidences = {s: scorer.score_embeddings(embeddings, BUILTIN_SCENARIOS[s]) for s in profile.rounds}
    owners: dict[str, np.ndarray | None] = dict.fromkeys(profile.rounds)
    if profile.one_family:
        owners.update(one_family(confidences, {s: _threshold(s, profile) for s in profile.rounds}, profile.rounds))
    return {s: extract_scenario(scorer, embeddings, s, profile, seed, confidences=confidences[s],
                                eligible=owners[s]) for s in profile.rounds}


def extract_scenario(
    scorer: Any, embeddings: np.ndarray, scenario: str, profile: BenchProfile, seed: int, *,
    confidences: np.ndarray | None = None, eligible: np.ndarray | None = None,
) -> Extraction:
    """Score the pool for a built-in scenario, keep C ≥ threshold (and `eligible`: the images of its family),
    partition the picks 4:3:3 both ways."""
    prompts = BUILTIN_SCENARIOS[scenario]
    threshold = _threshold(scenario, profile)
    if confidences is None:
        confidences = scorer.score_embeddings(embeddings, prompts)
    above = extract(confidences, threshold)
    kept = above if eligible is None else above & eligible
    picked = np.flatnonzero(kept)
    if len(picked) < 10:
        raise RuntimeError(
            f"the VLM extracted only {len(picked)} {scenario} images from a pool of {len(confidences)}; "
            "use a larger pool or a better VLM (c4l vlm train-demo)"
        )
    part_seed = seed * 100 + profile.rounds.index(scenario)
    labels = {
        "mean": mean_partition(confidences[picked], seed=part_seed),
        "random": random_partition(len(picked), seed=part_seed),
    }
    return Extraction(prompts, threshold, confidences, picked, labels, excluded=int(above.sum() - kept.sum()))
