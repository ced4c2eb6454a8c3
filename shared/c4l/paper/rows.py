"""The rows of the paper's tables as small specs, and how one row runs its rounds on one seed."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from c4l.ml.coreset import Member, accept_proposal, select_initial
from c4l.ml.data import DetectionRecord, to_tensor_image
from c4l.ml.retention import retention_recipe
from c4l.ml.synth.captions import SEVERITY_MEASURE
from c4l.ml.tta import default_copies
from c4l.ml.uncertainty import score_uncertainty
from c4l.paper.data import SeedData
from c4l.paper.extraction import Extraction
from c4l.paper.profiles import BenchProfile, digest
from c4l.paper.training import StateDict, evaluate, model_from, optimiser_defaults, train

Log = Callable[[str], None]


@dataclass(frozen=True)
class RowSpec:
    """What one row does: which partition, augmentation or not, replay or not, core update or not.

    `finetune=False` is the pre-trained model as is; `joint=True` trains once on the whole routine train split
    and every scenario's training split together (the upper bound). `tau` / `core_share` override the profile
    (the ablations).
    """

    name: str
    label: str
    partition: str = "mean"
    augment: bool = False
    replay: bool = False
    core_update: bool = False
    finetune: bool = True
    joint: bool = False
    tau: float | None = None
    core_share: float | None = None
    core_fraction: float | None = None  # share of every replay batch from the core set (a lever row)
    retention: str | None = None  # a retention recipe on top of the row (c4l.ml.retention; a lever row)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return asdict(self)


MAIN_ROWS: tuple[RowSpec, ...] = (
    RowSpec("no_finetune", "no fine-tune", finetune=False),
    RowSpec("finetune_no_replay", "fine-tune, no replay", partition="mean", augment=True),
    RowSpec("random", "Random", partition="random", replay=True),
    RowSpec("vlm_db", "VLM-DB", partition="mean", replay=True),
    RowSpec("random_aug", "Random+Aug", partition="random", augment=True, replay=True),
    RowSpec("vlm_c4l", "VLM-C4L", partition="mean", augment=True, replay=True, core_update=True),
    RowSpec("joint", "joint training (upper bound)", partition="mean", augment=True, joint=True),
)
# the rows of the paper's Table 3 that VLM-C4L must match or beat (issue 7, target 4)
TABLE3_ROWS: tuple[str, ...] = ("random", "vlm_db", "random_aug")


def ablation_rows(profile: BenchProfile) -> tuple[RowSpec, ...]:
    """VLM-C4L with each τ and each initial core size of the profile (the paper's Tables 4 and 5)."""
    base = next(r for r in MAIN_ROWS if r.name == "vlm_c4l")
    rows = [replace(base, name=f"vlm_c4l_tau{tau:g}", label=f"VLM-C4L τ={tau:g}", tau=tau)
            for tau in profile.ablation_taus]
    rows += [replace(base, name=f"vlm_c4l_core{share * 100:g}pct", label=f"VLM-C4L core {share * 100:g}%",
                     core_share=share)
             for share in profile.ablation_core_shares]
    return tuple(rows)


def lever_rows(profile: BenchProfile) -> tuple[RowSpec, ...]:
    """VLM-C4L with another replay share per batch, and with each retention recipe on top (not paper ablations)."""
    base = next(r for r in MAIN_ROWS if r.name == "vlm_c4l")
    rows = [replace(base, name=f"lever_replay{f:g}", label=f"VLM-C4L replay share {f:g}", core_fraction=f)
            for f in profile.lever_core_fractions]
    rows += [replace(base, name=f"lever_{name}", label=f"VLM-C4L + {name}", retention=name)
             for name in profile.lever_retentions]
    return tuple(rows)


@dataclass
class SeedContext:
    """Everything the rows of one seed share: data, extractions, the base model and its evaluation."""

    profile: BenchProfile
    seed: int
    data: SeedData
    extractions: dict[str, Extraction]
    base_state: StateDict
    base_key: str
    vlm_id: str
    cache_dir: Path
    log: Log

    def __post_init__(self) -> None:
        self._by_id: dict[int, DetectionRecord] = {}
        for part in (self.data.routine_train, self.data.pool):
            self._by_id.update({r.image_id: r for r in part.records()})
        # fog beta / glare lift of every corner image, for AP per severity tercile (c4l.ml.strata)
        self.severity: dict[int, float] = self.data.pool.severity_by_id()
        for external in self.data.external.values():
            self.severity.update(external.severity_by_id())
        self._base_eval: dict[str, dict[str, dict[str, float]]] = {}

    def pool_split(self, scenario: str, partition: str, split: str) -> list[DetectionRecord]:
        """Records of one split of one scenario's partition."""
        positions = self.extractions[scenario].split(partition, split)
        return self.data.pool.subset(positions, f"{scenario}/{split}").records()

    def test_sets(self, partition: str) -> dict[str, list[DetectionRecord]]:
        """Routine test, each scenario's test split (of this partition) and each fixed external test set."""
        sets = {"routine": self.data.routine_test.records("routine")}
        for s in self.profile.rounds:
            sets[f"{s}/split"] = self.pool_split(s, partition, "test")
        for s in self.profile.rounds:
            sets[f"{s}/external"] = self.data.external[s].records()
        return sets

    def val_sets(self, partition: str, scenarios: tuple[str, ...]) -> dict[str, list[DetectionRecord]]:
        """Model selection data: routine val and the val split of every scenario seen so far."""
        sets = {"routine": self.data.routine_val.records("routine")}
        for s in scenarios:
            sets[s] = self.pool_split(s, partition, "val")
        return sets

    def base_eval(self, partition: str) -> dict[str, dict[str, float]]:
        """θ(1) on the test sets of a partition (computed once per partition)."""
        if partition not in self._base_eval:
            self._base_eval[partition] = evaluate(
                model_from(self.profile, self.base_state), self.test_sets(partition), severity=self.severity
            )
        return self._base_eval[partition]

    def records(self, ids: list[int]) -> list[DetectionRecord]:
        """Records of core-set members (routine train or pool images)."""
        return [self._by_id[i] for i in ids]

    def initial_core(self, share: float) -> list[Member]:
        """D_core(1): a seeded random `share` of the routine train split."""
        ids = [int(i) for i in self.data.routine_train.ids]
        size = max(1, round(share * len(ids)))
        chosen = select_initial("random", ids, size, seed=self.seed)
        return [Member(i, None, None, {"initial": "random", "share": share}) for i in chosen]


def row_key(ctx: SeedContext, row: RowSpec) -> str:
    """Cache key of one row on one seed: what it does (not its name), the profile, the base model and the VLM.

    An ablation row equal to the main VLM-C4L row (τ = 0.4, core 10%) has the same key, so it runs once.
    """
    profile = {k: v for k, v in ctx.profile.to_dict().items()
               if k not in ("name", "ablation_taus", "ablation_core_shares", "lever_core_fractions",
                            "lever_retentions", "vlm_train", "tau", "core_share", "detector")}
    does = {k: v for k, v in row.to_dict().items()
            if k not in ("name", "label", "tau", "core_share", "core_fraction")}
    does["tau"] = (ctx.profile.tau if row.tau is None else row.tau) if row.core_update else None
    does["core_share"] = (ctx.profile.core_share if row.core_share is None else row.core_share) if row.replay else None
    if row.core_fraction is not None and row.core_fraction != ctx.profile.core_fraction:
        does["core_fraction"] = row.core_fraction  # only a real override changes the key
    # the base key names the detector; its own fine-tune optimiser settings join only when it has any
    optimiser = optimiser_defaults(ctx.profile, finetune=True)
    # a row's evaluations hold AP per severity tercile: severity measured another way is another result
    return digest("row", does, profile, ctx.seed, ctx.base_key, ctx.vlm_id, SEVERITY_MEASURE,
                  *([optimiser] if optimiser else []))


def _core_update(ctx: SeedContext, state: StateDict, train_records: list[DetectionRecord], scenario: str,
                 tau: float, round_index: int) -> tuple[list[Member], list[float]]:
    """U: σ_x on N copies with θ(t+1) for each training image; those with σ > τ are proposed for the core."""
    model = model_from(ctx.profile, state)
    images = [to_tensor_image(r.image()) for r in train_records]
    sigmas = score_uncertainty(
        model, images, copies=default_copies(ctx.profile.n_tta_copies), variant="image",
        score_threshold=ctx.profile.sigma_score_threshold,
    )
    additions = [
        Member(r.image_id, scenario, float(s), {"round": round_index, "tau": tau, "variant": "image"})
        for r, s in zip(train_records, sigmas, strict=True) if s > tau
    ]
    return additions, [float(s) for s in sigmas]


def train_round(ctx: SeedContext, row: RowSpec, state: StateDict, train_records: list[DetectionRecord],
                core: list[Member], val_sets: dict[str, list[DetectionRecord]], epochs: int,
                round_index: int, lr: float | None = None) -> tuple[StateDict, dict[str, Any]]:
    """One round of `row` from `state`; `lr` overrides the profile's fine-tuning rate (the causes probe)."""
    p = ctx.profile
    outcome = train(
        state, train_records, ctx.records([m.image_id for m in core]), val_sets, p,
        epochs=epochs, lr=p.finetune_lr if lr is None else lr, seed=ctx.seed * 1000 + round_index,
        aug_copies=p.aug_copies if row.augment else 0,
        # joint training mixes by set sizes (one plain pass over everything); replay rows use the profile's ratio
        core_fraction=None if row.joint else (p.core_fraction if row.core_fraction is None else row.core_fraction),
        freeze_backbone=p.freeze_backbone,
        retention=retention_recipe(row.retention) if row.retention else None,
    )
    return outcome.state, outcome.summary


def finetune_rounds(ctx: SeedContext, row: RowSpec) -> Iterator[tuple[dict[str, Any], StateDict, list[Member]]]:
    """A fine-tuning row's rounds, one at a time: (the round's record, its weights, the core set after it)."""
    p = ctx.profile
    tau = p.tau if row.tau is None else row.tau
    core = ctx.initial_core(p.core_share if row.core_share is None else row.core_share) if row.replay else []
    state = ctx.base_state
    for t, scenario in enumerate(p.rounds, start=1):
        train_records = ctx.pool_split(scenario, row.partition, "train")
        core_before = len(core)
        state, summary = train_round(ctx, row, state, train_records, core,
                                      ctx.val_sets(row.partition, p.rounds[:t]), p.finetune_epochs, t)
        entry: dict[str, Any] = {
            "round": t, "scenario": scenario, "train": summary,
            "eval": evaluate(model_from(p, state), ctx.test_sets(row.partition), severity=ctx.severity),
        }
        if row.core_update:
            additions, sigmas = _core_update(ctx, state, train_records, scenario, tau, t)
            core = accept_proposal(core, additions, budget=None)
            entry["core_update"] = {
                "tau": tau, "sigmas": sigmas, "added": len(additions), "size_before": core_before,
                "size_after": len(core),
            }
        entry["core_size"] = len(core)
        ctx.log(f"seed {ctx.seed}: {row.name} round {t} ({scenario}) trained in {summary['wall_s']:.0f} s, "
                f"best epoch {summary['best_epoch']}, val mean AP {summary['best_val_mean_ap']:.1f}")
        yield entry, state, core


def run_row(ctx: SeedContext, row: RowSpec) -> dict[str, Any]:
    """Run one row on one seed (or read it back from the cache): its rounds, evaluations and core sets."""
    key = row_key(ctx, row)
    path = ctx.cache_dir / "rows" / f"{key}.json"
    if path.is_file():
        cached = json.loads(path.read_text())
        return {**cached, "row": row.to_dict(), "cached": True}
    started = time.perf_counter()
    p = ctx.profile
    base = {"round": 0, "scenario": None, "eval": ctx.base_eval(row.partition)}
    rounds: list[dict[str, Any]] = [base]
    core: list[Member] = []
    if row.joint:
        train_records = [r for s in p.rounds for r in ctx.pool_split(s, row.partition, "train")]
        core = [Member(int(i), None, None, {"joint": True}) for i in ctx.data.routine_train.ids]
        state, summary = train_round(ctx, row, ctx.base_state, train_records, core,
                                      ctx.val_sets(row.partition, p.rounds), p.joint_epochs, 1)
        ctx.log(f"seed {ctx.seed}: {row.name} trained in {summary['wall_s']:.0f} s")
        rounds.append({"round": len(p.rounds), "scenario": "+".join(p.rounds), "train": summary,
                       "eval": evaluate(model_from(p, state), ctx.test_sets(row.partition), severity=ctx.severity)})
    elif row.finetune:
        for entry, _state, core_after in finetune_rounds(ctx, row):
            rounds.append(entry)
            core = core_after
    result = {
        "row": row.to_dict(), "seed": ctx.seed, "key": key, "rounds": rounds,
        "wall_s": round(time.perf_counter() - started, 1),
        "core_composition": _composition(core) if row.finetune else {},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, default=_json_default))
    return {**result, "cached": False}


def _composition(core: list[Member]) -> dict[str, int]:
    """How many core members came from the routine set and from each scenario."""
    out: dict[str, int] = {}
    for m in core:
        name = m.scenario or "routine"
        out[name] = out.get(name, 0) + 1
    return out


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON-able: {type(value).__name__}")
