"""Augmentation-consistency uncertainty σ_x (the paper's U): image-level top-class vote, box-level variant."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal

import torch
from torch import Tensor
from torchvision.ops import box_iou

from c4l.ml.tta import AugmentedCopy, default_copies

BACKGROUND = 0  # torchvision detection label 0 is background; a copy without a detection votes for it
VARIANTS: tuple[str, ...] = ("image", "box")
Prediction = Mapping[str, Any]  # torchvision detection output: boxes [K, 4] xyxy, scores [K], labels [K]


def prediction_variance(votes: Sequence[int], n: int | None = None) -> float:
    """σ = 1 − max_c count_c / N; background (label 0) is a class; votes short of n count as background."""
    total = len(votes) if n is None else n
    if total < 1:
        raise ValueError("prediction_variance needs at least one vote")
    if len(votes) > total:
        raise ValueError(f"got {len(votes)} votes for n={total} copies")
    counts = Counter(int(v) for v in votes)
    counts[BACKGROUND] += total - len(votes)
    return 1.0 - max(counts.values()) / total


def _as_arrays(prediction: Prediction) -> tuple[Tensor, Tensor, Tensor]:
    """boxes [K, 4], scores [K], labels [K] on the CPU, from tensors or plain lists."""
    boxes = torch.as_tensor(prediction["boxes"], dtype=torch.float32).reshape(-1, 4).cpu()
    scores = torch.as_tensor(prediction["scores"], dtype=torch.float32).reshape(-1).cpu()
    labels = torch.as_tensor(prediction["labels"], dtype=torch.int64).reshape(-1).cpu()
    if not len(boxes) == len(scores) == len(labels):
        raise ValueError(f"prediction has {len(boxes)} boxes, {len(scores)} scores and {len(labels)} labels")
    return boxes, scores, labels


def top_class_vote(prediction: Prediction, score_threshold: float = 0.3) -> int:
    """Label of the highest-scoring detection with score ≥ threshold (first on ties), else background (0)."""
    _, scores, labels = _as_arrays(prediction)
    if scores.numel() == 0:
        return BACKGROUND
    best = int(torch.argmax(scores))
    return int(labels[best]) if float(scores[best]) >= score_threshold else BACKGROUND


def image_level_sigma(predictions: Sequence[Prediction], score_threshold: float = 0.3) -> float:
    """σ_x = 1 − max_c Σ_i 𝕀(top-class(x̃_i) = c) / N with top-class as in top_class_vote."""
    return prediction_variance([top_class_vote(p, score_threshold) for p in predictions])


def _cluster_objects(
    predictions: Sequence[Prediction], score_threshold: float, iou: float
) -> list[list[tuple[int, int]]]:
    """Greedy cross-copy matching: objects as lists of (copy index, label); rule in box_level_sigma."""
    boxes, scores, labels, copy_ids = [], [], [], []
    for i, prediction in enumerate(predictions):
        b, s, lab = _as_arrays(prediction)
        keep = s >= score_threshold
        boxes.append(b[keep])
        scores.append(s[keep])
        labels.append(lab[keep])
        copy_ids.append(torch.full((int(keep.sum()),), i, dtype=torch.int64))
    all_boxes, all_scores = torch.cat(boxes), torch.cat(scores)
    all_labels, all_copies = torch.cat(labels).tolist(), torch.cat(copy_ids).tolist()
    if not all_labels:
        return []
    ious = box_iou(all_boxes, all_boxes).tolist()
    # descending score; a stable sort keeps copy order, then detection order, on ties
    order = torch.sort(-all_scores, stable=True).indices.tolist()

    # plain Python over lists: ~100 detections and a few dozen objects per image, where numpy's per-call cost
    # (an array op per detection) was 2x the whole loop's
    anchors: list[int] = []  # each object's first (highest-scoring) detection
    copy_masks: list[int] = []  # bit i set: the object has a member from copy i (one per copy per object)
    members: list[list[tuple[int, int]]] = []
    for d in order:
        copy_bit, row = 1 << all_copies[d], ious[d]
        best, best_overlap = -1, -1.0
        for k, anchor in enumerate(anchors):
            # the first maximum among objects without this copy: ties keep the older object
            if not copy_masks[k] & copy_bit and row[anchor] > best_overlap:
                best, best_overlap = k, row[anchor]
        if best >= 0 and best_overlap >= iou:
            copy_masks[best] |= copy_bit
            members[best].append((all_copies[d], all_labels[d]))
            continue
        anchors.append(d)
        copy_masks.append(copy_bit)
        members.append([(all_copies[d], all_labels[d])])
    return members


def box_level_sigma(
    predictions: Sequence[Prediction], score_threshold: float = 0.3, iou: float = 0.5
) -> float:
    """Mean over objects o of σ_o = 1 − max_c count_c(o) / N, detections matched across the N copies.

    Rule (predictions already in the original frame): keep detections with score ≥ score_threshold; visit them
    in descending score (ties: lower copy index, then earlier detection); each joins the object whose anchor
    (its first, highest-scoring member) has the highest IoU ≥ iou with it among objects that have no member
    from its copy yet (ties: the older object), else it founds a new object. Matching ignores labels, so class
    disagreement counts. Object o's votes: each member's label, background (0) for each copy without a member.
    No object in any copy means all copies agree on "nothing": σ = 0.
    """
    objects = _cluster_objects(predictions, score_threshold, iou)
    if not objects:
        return 0.0
    n = len(predictions)
    sigmas = [prediction_variance([label for _, label in members], n=n) for members in objects]
    return sum(sigmas) / len(sigmas)


def _model_device(model: torch.nn.Module) -> torch.device:
    param = next(model.parameters(), None)
    return param.device if param is not None else torch.device("cpu")


@torch.inference_mode()
def predict_copies(
    model: torch.nn.Module, image: Tensor, copies: Sequence[AugmentedCopy]
) -> list[dict[str, Tensor]]:
    """Run the N copies of one [3, H, W] image through the model as one batch; boxes in the original frame."""
    if image.ndim != 3 or image.shape[0] != 3 or not image.is_floating_point():
        got = f"{image.dtype} {tuple(image.shape)}"
        raise ValueError(f"image must be a [3, H, W] float tensor in [0, 1], got {got}")
    image = image.to(_model_device(model))
    orig_size = (int(image.shape[-2]), int(image.shape[-1]))
    outputs = model([c.apply(image) for c in copies])
    if len(outputs) != len(copies):
        raise ValueError(f"model returned {len(outputs)} predictions for a batch of {len(copies)} images")
    return [
        {
            "boxes": c.invert_boxes(out["boxes"], orig_size).cpu(),
            "scores": out["scores"].cpu(),
            "labels": out["labels"].cpu(),
        }
        for c, out in zip(copies, outputs, strict=True)
    ]


def score_uncertainty(
    model: torch.nn.Module,
    images: Iterable[Tensor],
    *,
    copies: Sequence[AugmentedCopy] | None = None,
    variant: Literal["image", "box"] = "image",
    score_threshold: float = 0.3,
    iou: float = 0.5,
) -> list[float]:
    """σ_x for every image: N copies per image (default_copies(8) if None) as one batch, in eval mode."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown uncertainty variant {variant!r}; known: {', '.join(VARIANTS)}")
    copies = default_copies(8) if copies is None else tuple(copies)
    if len(copies) < 2:
        raise ValueError(f"uncertainty needs at least 2 copies, got {len(copies)}")
    was_training = model.training
    model.eval()
    try:
        sigmas = []
        for image in images:
            predictions = predict_copies(model, image, copies)
            if variant == "image":
                sigmas.append(image_level_sigma(predictions, score_threshold))
            else:
                sigmas.append(box_level_sigma(predictions, score_threshold, iou))
        return sigmas
    finally:
        model.train(was_training)
