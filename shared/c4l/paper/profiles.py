"""Sizes and hyper-parameters of a `c4l bench paper` run: `tiny` (tests), `small` (smoke check), `full`."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

from c4l.ml.detectors import DEFAULT_DETECTOR, training_defaults
from c4l.ml.synth import DEFAULT_MIX

# Seed offsets of the generated sets: per benchmark seed s, set X uses DriveSynth seed OFFSET_X + s. They keep
# clear of the demo VLM's own data (mixed seed 0 for training, mixed seed 10000 for its evaluation).
ROUTINE_SEED_OFFSET = 1000
POOL_SEED_OFFSET = 2000
EXTERNAL_SEED_OFFSET = 3000


@dataclass(frozen=True)
class BenchProfile:
    """Everything that decides the numbers of a benchmark run, except the seed."""

    name: str
    size: tuple[int, int]  # (W, H) of every generated image; the detector runs at this size, no rescale
    n_routine_train: int  # clear images: the routine ("WAYMO") set
    n_routine_val: int
    n_routine_test: int
    n_pool: int  # the mixed corner pool the VLM extracts from
    n_external: int  # per corner case: a fixed external test set (never partitioned, never used for a choice)
    pretrain_epochs: int
    pretrain_lr: float
    finetune_epochs: int  # per round
    finetune_lr: float
    joint_epochs: int
    batch_size: int = 8
    # the paper freezes its (ImageNet/Waymo-trained) backbone; ours is a from-scratch tiny net that has only seen
    # clear frames, and frozen it cannot learn the dark light-pollution scenes (docs/benchmark.md, chosen on val)
    freeze_backbone: bool = False
    core_fraction: float | None = 0.5  # share of each replay batch from the core set (None: by set sizes)
    core_share: float = 0.10  # initial core set: this share of the routine train split, drawn at random
    aug_copies: int = 2  # k augmented copies per training image in the Aug rows
    tau: float = 0.4  # σ > τ joins the core set (VLM-C4L)
    n_tta_copies: int = 8  # N copies for σ
    sigma_score_threshold: float = 0.3
    # "images": every row of a round takes the same optimizer steps (augmentation changes what is seen, not how
    # much); "samples": the old rule, an epoch over every augmented copy (1 + aug_copies times the steps)
    epoch_unit: Literal["images", "samples"] = "images"
    threshold: float | None = None  # VLM extraction threshold; None: each built-in scenario's own (0.5)
    # each pool image in at most one round's family (c4l.ml.families); only the tiny profile turns it off: its
    # random VLM prefers one scenario on every image, which would leave the other round nothing to train on
    one_family: bool = True
    rounds: tuple[str, ...] = ("light_pollution", "fog")
    pool_mix: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_MIX))
    ablation_taus: tuple[float, ...] = (0.2, 0.4, 0.6)
    ablation_core_shares: tuple[float, ...] = (0.03, 0.10, 0.20)
    lever_core_fractions: tuple[float, ...] = (0.75,)  # run with --ablations: VLM-C4L at other replay shares
    # run with --ablations: VLM-C4L with each retention recipe on top (c4l.ml.retention.RETENTION_RECIPES)
    lever_retentions: tuple[str, ...] = ("bn_frozen", "bn_reestimate", "distill", "ewc", "interpolate")
    # how the demo VLM is trained when <data_dir>/models/demo-vlm/ holds none (train_demo_vlm's arguments)
    vlm_train: dict[str, Any] = field(default_factory=lambda: {"n_images": 900, "epochs": 12, "eval_n": 600})
    # the detector every row trains (c4l.ml.detectors); the schedule above is fcos_tiny's, for_detector adapts it
    detector: str = DEFAULT_DETECTOR

    def __post_init__(self) -> None:
        for name in ("size", "rounds", "ablation_taus", "ablation_core_shares", "lever_core_fractions",
                     "lever_retentions"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if len(self.rounds) < 1 or len(set(self.rounds)) != len(self.rounds):
            raise ValueError(f"rounds must name distinct scenarios, got {self.rounds}")
        if not 0 < self.core_share <= 1:
            raise ValueError(f"core_share must be in (0, 1], got {self.core_share}")

    @property
    def n_routine(self) -> int:
        """All routine images (train + val + test)."""
        return self.n_routine_train + self.n_routine_val + self.n_routine_test

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form, stored in results.json."""
        return json.loads(json.dumps(asdict(self)))

    def for_detector(self, name: str) -> BenchProfile:
        """This profile training `name`: the detector's own lrs and batch size, and its schedule for this profile."""
        defaults = training_defaults(name)  # an unknown name fails here, naming the choices
        return replace(
            self, detector=name,
            pretrain_lr=defaults.lr if defaults.lr is not None else self.pretrain_lr,
            finetune_lr=defaults.finetune_lr if defaults.finetune_lr is not None else self.finetune_lr,
            batch_size=defaults.batch_size if defaults.batch_size is not None else self.batch_size,
            **DETECTOR_SCHEDULES.get((self.name, name), {}),
        )


def digest(*parts: Any) -> str:
    """Short stable hash of JSON-able parts: the cache key of data, base models and rows."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


PROFILES: dict[str, BenchProfile] = {
    # unit test: seconds; numbers mean nothing, only the structure is checked
    "tiny": BenchProfile(
        "tiny", size=(96, 64), n_routine_train=16, n_routine_val=6, n_routine_test=6, n_pool=30, n_external=4,
        pretrain_epochs=1, pretrain_lr=2e-3, finetune_epochs=1, finetune_lr=1e-3, joint_epochs=1,
        n_tta_copies=2, threshold=0.0, one_family=False, ablation_taus=(0.2, 0.4), ablation_core_shares=(0.1, 0.2),
        vlm_train={"n_images": 64, "epochs": 1, "eval_n": 12},
    ),
    # smoke check: a few minutes for one seed; the pipeline runs end to end, the numbers are noisy
    "small": BenchProfile(
        "small", size=(256, 160), n_routine_train=200, n_routine_val=40, n_routine_test=60, n_pool=400,
        n_external=40, pretrain_epochs=4, pretrain_lr=2e-3, finetune_epochs=2, finetune_lr=5e-4, joint_epochs=2,
    ),
    # the paper's tables: sized so that 3 seeds fit 90 minutes on 2 free cores (docs/benchmark.md)
    "full": BenchProfile(
        "full", size=(256, 160), n_routine_train=720, n_routine_val=120, n_routine_test=300, n_pool=1500,
        n_external=200, pretrain_epochs=10, pretrain_lr=2e-3, finetune_epochs=5, finetune_lr=5e-4,
        joint_epochs=5,
    ),
}

# (profile, detector) -> the epochs that differ from the profile's own (fcos_tiny's), chosen on the val splits
# (docs/benchmark.md, "Sparse R-CNN")
DETECTOR_SCHEDULES: dict[tuple[str, str], dict[str, int]] = {
    # a sparse_rcnn_tiny step costs ~1.6x fcos_tiny's CPU time: 12 epochs are the budget of 2x
    # fcos_tiny's pre-training time; the fine-tune rounds keep the profile's epochs
    ("small", "sparse_rcnn_tiny"): {"pretrain_epochs": 5},
    ("full", "sparse_rcnn_tiny"): {"pretrain_epochs": 12},
    # the tiny DETRs: routine val AP still rose to epoch 15 of 16 at the chosen lr (bench/detr_schedule.py); a
    # step costs ~2x fcos_tiny's, so 16 epochs are 3.4x its pre-training CPU (docs/benchmark.md, "Cascade-DETR")
    ("full", "cascade_detr_tiny"): {"pretrain_epochs": 16},
    ("full", "deformable_detr_tiny"): {"pretrain_epochs": 16},
}
