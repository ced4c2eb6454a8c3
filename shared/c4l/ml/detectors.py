"""Detector registry: a plain dict of builders, like torchvision's `get_model`.

`num_classes` always counts background, as torchvision expects: a dataset with K classes uses labels 1..K and
`num_classes = K + 1`. For FCOS and RetinaNet (sigmoid heads) slot 0 is simply never a target.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from typing import Any

from torch import nn
from torchvision.models import ResNet50_Weights, WeightsEnum, detection, get_model_weights
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor
from torchvision.models.detection.fcos import FCOSClassificationHead, FCOSHead, FCOSRegressionHead
from torchvision.models.detection.retinanet import RetinaNetClassificationHead
from torchvision.ops.feature_pyramid_network import LastLevelP6P7

from c4l.ml.detr import cascade_detr_r50, cascade_detr_tiny, deformable_detr_r50, deformable_detr_tiny
from c4l.ml.sparse_rcnn import sparse_rcnn_r50_fpn, sparse_rcnn_r50_fpn_300, sparse_rcnn_tiny
from c4l.ml.tiny_backbone import TinyBackbone

# fcos_tiny's native input, DriveSynth's default frame; GeneralizedRCNNTransform would upscale it to 800
FCOS_TINY_SIZE = (320, 192)  # (width, height)

# COCO AP/AR count every detection up to 100 per image (DESIGN.md section 2, Evaluation): the lowest score a
# built detector keeps. torchvision's FCOS keeps only scores >= 0.2 by default (a display threshold), which
# cut AR100 by 1.7-2.7 points here. σ's vote applies its own threshold (0.3) on top of this.
EVAL_SCORE_THRESHOLD = 0.05


class UnknownDetectorError(KeyError, ValueError):
    """A detector name that is not in `DETECTORS`."""

    def __init__(self, name: str) -> None:
        self.name = name
        super().__init__(f"unknown detector {name!r}; choose one of: {', '.join(sorted(DETECTORS))}")

    def __str__(self) -> str:
        # KeyError would repr() the message; show it as written
        return str(self.args[0])


def fcos_tiny(
    *,
    num_classes: int,
    weights: str | None = None,
    fpn_channels: int = 64,
    head_convs: int = 2,
    **kwargs: Any,
) -> detection.FCOS:
    """torchvision FCOS on a ~1 M-parameter from-scratch backbone with a 64-channel FPN (P3-P7)."""
    if weights is not None:
        raise ValueError("fcos_tiny has no pretrained weights; load a checkpoint with c4l.ml.checkpoint")
    w = TinyBackbone.widths
    # BackboneWithFPN gives the same model.backbone.body / .fpn layout as torchvision's ResNet detectors
    backbone = BackboneWithFPN(
        TinyBackbone(),
        return_layers={"c3": "0", "c4": "1", "c5": "2"},
        in_channels_list=[w[2], w[3], w[4]],
        out_channels=fpn_channels,
        extra_blocks=LastLevelP6P7(fpn_channels, fpn_channels),
    )
    # GroupNorm(16) since torchvision's default 32 groups leave 2 channels each at this width
    head = FCOSHead(fpn_channels, 1, num_classes, num_convs=head_convs)
    norm = partial(nn.GroupNorm, 16)
    head.classification_head = FCOSClassificationHead(
        fpn_channels, 1, num_classes, head_convs, norm_layer=norm
    )
    head.regression_head = FCOSRegressionHead(fpn_channels, 1, head_convs, norm_layer=norm)
    # DESIGN.md section 6: with zero bias the ReLU'd regression starts at 0, boxes are points, GIoU loss sits
    # at 1.0 with no gradient; bias 1.0 starts every box at its anchor's size
    nn.init.constant_(head.regression_head.bbox_reg.bias, 1.0)
    kwargs.setdefault("min_size", FCOS_TINY_SIZE[1])
    kwargs.setdefault("max_size", FCOS_TINY_SIZE[0])
    return detection.FCOS(backbone, num_classes, head=head, **kwargs)


def _torchvision(builder: Callable[..., nn.Module], family: str) -> Callable[..., nn.Module]:
    """Wrap a torchvision builder: random init unless weights are named, then a head sized to num_classes."""

    def build(*, num_classes: int, weights: str | None = None, **kwargs: Any) -> nn.Module:
        if weights is None:
            # torchvision defaults to downloading ImageNet backbone weights (DESIGN.md section 6)
            return builder(weights=None, weights_backbone=None, num_classes=num_classes, **kwargs)
        # build_detector has verified the name (verify_weights); named weights keep their own class count
        # (e.g. COCO's 91), then the classifier is replaced
        model = builder(weights=weights, **kwargs)
        _replace_classifier(model, family, num_classes)
        return model

    build.__name__ = builder.__name__
    build.__doc__ = f"torchvision's {builder.__name__}, random init unless weights are named."
    return build


def _replace_classifier(model: nn.Module, family: str, num_classes: int) -> None:
    """Swap the class predictor of a pretrained detector for a freshly initialised one with num_classes."""
    if family == "fasterrcnn":
        in_features = model.roi_heads.box_predictor.cls_score.in_features
        if model.roi_heads.box_predictor.cls_score.out_features != num_classes:
            model.roi_heads.box_predictor = FastRCNNPredictor(in_features, num_classes)
    elif family == "fcos":
        old = model.head.classification_head
        if old.num_classes != num_classes:
            in_channels = old.cls_logits.in_channels
            model.head.classification_head = FCOSClassificationHead(in_channels, old.num_anchors, num_classes)
    elif family == "retinanet":
        old = model.head.classification_head
        if old.num_classes != num_classes:
            in_channels = old.cls_logits.in_channels
            # GroupNorm(32) in the convs, as torchvision's retinanet_resnet50_fpn_v2 builds its head
            model.head.classification_head = RetinaNetClassificationHead(
                in_channels, old.num_anchors, num_classes, norm_layer=partial(nn.GroupNorm, 32)
            )
    else:  # pragma: no cover - registry entries are fixed below
        raise AssertionError(family)


DETECTORS: dict[str, Callable[..., nn.Module]] = {
    "fcos_tiny": fcos_tiny,
    "fcos_resnet50_fpn": _torchvision(detection.fcos_resnet50_fpn, "fcos"),
    "retinanet_resnet50_fpn_v2": _torchvision(detection.retinanet_resnet50_fpn_v2, "retinanet"),
    "fasterrcnn_resnet50_fpn_v2": _torchvision(detection.fasterrcnn_resnet50_fpn_v2, "fasterrcnn"),
    "fasterrcnn_mobilenet_v3_large_fpn": _torchvision(
        detection.fasterrcnn_mobilenet_v3_large_fpn, "fasterrcnn"
    ),
    "sparse_rcnn_tiny": sparse_rcnn_tiny,
    "sparse_rcnn_r50_fpn": sparse_rcnn_r50_fpn,
    "sparse_rcnn_r50_fpn_300": sparse_rcnn_r50_fpn_300,
    "cascade_detr_tiny": cascade_detr_tiny,
    "cascade_detr_r50": cascade_detr_r50,
    "deformable_detr_tiny": deformable_detr_tiny,
    "deformable_detr_r50": deformable_detr_r50,
}

DEFAULT_DETECTOR = "fcos_tiny"


@dataclass(frozen=True)
class TrainingDefaults:
    """The hyper-parameters a detector trains with when the user sets none; None: the caller's own default.

    The callers' defaults (the trainer's job schema, the benchmark and demo profiles) were tuned on fcos_tiny,
    so its entry is empty; a detector that needs another optimiser setting names it here.
    """

    lr: float | None = None  # AdamW, pre-training from random init
    finetune_lr: float | None = None  # AdamW, a replay fine-tune from a trained model
    weight_decay: float | None = None
    grad_clip_norm: float | None = None
    warmup_fraction: float | None = None
    batch_size: int | None = None

    def hyper(self, *, finetune: bool) -> dict[str, Any]:
        """The values it sets, by hyper-parameter name (TrainConfig's and the trainer job's)."""
        values = {**asdict(self), "lr": self.finetune_lr if finetune else self.lr}
        del values["finetune_lr"]
        return {k: v for k, v in values.items() if v is not None}


# Sparse R-CNN: AdamW, weight decay 1e-4 and grad-norm clip 1.0, as the reference; large lrs give NaN boxes. The
# tiny model trains from scratch, hence its larger lr: on the small profile 3e-3 diverged, 5e-4 and 1e-3 reached
# the same val AP with 5e-4's loss lower at every epoch (docs/benchmark.md); fine-tuning takes a quarter of it,
# as fcos_tiny's 5e-4 of 2e-3.

# The tiny DETRs train from scratch: chosen on the full profile's routine val split (bench/detr_schedule.py,
# docs/benchmark.md "Cascade-DETR"): cascade_detr_tiny's best val AP after 16 epochs was 1.2, 7.9, 16.9 and 19.0
# at 2e-4, 6e-4, 1.2e-3 and 2.4e-3; deformable_detr_tiny stayed below 1 at every one of them.
TINY_DETR_LR = 2.4e-3

TRAINING_DEFAULTS: dict[str, TrainingDefaults] = {
    "fcos_tiny": TrainingDefaults(),
    "fcos_resnet50_fpn": TrainingDefaults(),
    "retinanet_resnet50_fpn_v2": TrainingDefaults(),
    "fasterrcnn_resnet50_fpn_v2": TrainingDefaults(),
    "fasterrcnn_mobilenet_v3_large_fpn": TrainingDefaults(),
    "sparse_rcnn_tiny": TrainingDefaults(
        lr=5e-4, finetune_lr=1.25e-4, weight_decay=1e-4, grad_clip_norm=1.0, warmup_fraction=0.1
    ),
    # the reference: 2.5e-5 at batch 16 (scale the lr with the batch), warm-up 1000 of 270k iterations
    "sparse_rcnn_r50_fpn": TrainingDefaults(
        lr=2.5e-5, finetune_lr=2.5e-5, weight_decay=1e-4, grad_clip_norm=1.0, warmup_fraction=0.01, batch_size=16
    ),
    "sparse_rcnn_r50_fpn_300": TrainingDefaults(
        lr=2.5e-5, finetune_lr=2.5e-5, weight_decay=1e-4, grad_clip_norm=1.0, warmup_fraction=0.01, batch_size=16
    ),
    # Cascade-DETR / Deformable-DETR: AdamW, weight decay 1e-4, grad-norm clip 0.1, as the reference. The
    # reference's lr is 1e-4 at batch 16 with a pretrained backbone (1e-5 on it); the tiny ones train from
    # scratch at TINY_DETR_LR (docs/detectors.md, "Cascade-DETR"), fine-tuning at a quarter of it
    **{name: TrainingDefaults(lr=TINY_DETR_LR, finetune_lr=TINY_DETR_LR / 4, weight_decay=1e-4, grad_clip_norm=0.1,
                              warmup_fraction=0.1)
       for name in ("cascade_detr_tiny", "deformable_detr_tiny")},
    **{name: TrainingDefaults(lr=1e-4, finetune_lr=1e-4, weight_decay=1e-4, grad_clip_norm=0.1,
                              warmup_fraction=0.01, batch_size=16)
       for name in ("cascade_detr_r50", "deformable_detr_r50")},
}


# what `weights` may name per detector: torchvision's own weights, the ImageNet backbone's for Sparse R-CNN R50
# (torchvision has no Sparse R-CNN weights), or none for the from-scratch tiny detectors
WEIGHTS: dict[str, type[WeightsEnum] | None] = {
    "fcos_tiny": None,
    "fcos_resnet50_fpn": get_model_weights(detection.fcos_resnet50_fpn),
    "retinanet_resnet50_fpn_v2": get_model_weights(detection.retinanet_resnet50_fpn_v2),
    "fasterrcnn_resnet50_fpn_v2": get_model_weights(detection.fasterrcnn_resnet50_fpn_v2),
    "fasterrcnn_mobilenet_v3_large_fpn": get_model_weights(detection.fasterrcnn_mobilenet_v3_large_fpn),
    "sparse_rcnn_tiny": None,
    "sparse_rcnn_r50_fpn": ResNet50_Weights,
    "sparse_rcnn_r50_fpn_300": ResNet50_Weights,
    "cascade_detr_tiny": None,
    "cascade_detr_r50": ResNet50_Weights,
    "deformable_detr_tiny": None,
    "deformable_detr_r50": ResNet50_Weights,
}


def verify_weights(name: str, weights: str | None) -> None:
    """Refuse a weights name the detector cannot load (a ValueError naming the choices); downloads nothing."""
    if name not in DETECTORS:
        raise UnknownDetectorError(name)
    if weights is None:
        return
    enum = WEIGHTS.get(name)
    if enum is None:
        raise ValueError(f"{name} has no pretrained weights")
    try:
        enum.verify(weights)
    except (KeyError, ValueError):
        choices = ", ".join(["DEFAULT", *(w.name for w in enum)])
        raise ValueError(f"unknown weights {weights!r} for {name}; choose one of: {choices}") from None


def training_defaults(name: str) -> TrainingDefaults:
    """A registered detector's training defaults."""
    if name not in DETECTORS:
        raise UnknownDetectorError(name)
    return TRAINING_DEFAULTS.get(name, TrainingDefaults())


def set_score_threshold(model: nn.Module, threshold: float) -> None:
    """Set the lowest score the detector returns (FCOS, RetinaNet: `score_thresh`; Faster R-CNN: its RoI heads')."""
    if not 0.0 <= threshold < 1.0:
        raise ValueError(f"score threshold must be in [0, 1), got {threshold}")
    roi_heads = getattr(model, "roi_heads", None)
    if roi_heads is not None and hasattr(roi_heads, "score_thresh"):
        roi_heads.score_thresh = threshold
    elif hasattr(model, "score_thresh"):
        model.score_thresh = threshold
    else:
        raise ValueError(f"{type(model).__name__} has no score threshold to set")


def score_threshold(model: nn.Module) -> float:
    """The lowest score the detector returns."""
    roi_heads = getattr(model, "roi_heads", None)
    if roi_heads is not None and hasattr(roi_heads, "score_thresh"):
        return float(roi_heads.score_thresh)
    return float(model.score_thresh)


def build_detector(
    name: str,
    num_classes: int,
    *,
    weights: str | None = None,
    min_size: int | None = None,
    max_size: int | None = None,
    score_thresh: float = EVAL_SCORE_THRESHOLD,
) -> nn.Module:
    """Build a registered detector; num_classes includes background (labels 1..K, num_classes = K + 1).

    It returns every detection scoring at least `score_thresh` (up to 100 per image), the COCO evaluation's
    input; apply a display threshold to its output, never to the model.
    """
    try:
        builder = DETECTORS[name]
    except KeyError:
        raise UnknownDetectorError(name) from None
    if num_classes < 2:
        raise ValueError(f"num_classes counts background, so it must be >= 2, got {num_classes}")
    verify_weights(name, weights)
    kwargs: dict[str, Any] = {}
    if min_size is not None:
        kwargs["min_size"] = min_size
    if max_size is not None:
        kwargs["max_size"] = max_size
    model = builder(num_classes=num_classes, weights=weights, **kwargs)
    set_score_threshold(model, score_thresh)
    return model


def count_parameters(model: nn.Module, *, trainable_only: bool = False) -> int:
    """Number of parameters (optionally only those that require grad)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def backbone_trunk(model: nn.Module) -> nn.Module:
    """The feature extractor without its FPN: what "freeze the backbone" freezes."""
    backbone = getattr(model, "backbone", None)
    if backbone is None:
        raise ValueError(f"{type(model).__name__} has no .backbone")
    return getattr(backbone, "body", backbone)


__all__ = [
    "DEFAULT_DETECTOR",
    "DETECTORS",
    "EVAL_SCORE_THRESHOLD",
    "FCOS_TINY_SIZE",
    "TRAINING_DEFAULTS",
    "TrainingDefaults",
    "WEIGHTS",
    "UnknownDetectorError",
    "backbone_trunk",
    "build_detector",
    "count_parameters",
    "fcos_tiny",
    "score_threshold",
    "set_score_threshold",
    "training_defaults",
    "verify_weights",
]
