"""Box-aware augmentation of the training split (the paper's A): blur, colour, rotation, scale, flip."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
from torchvision import tv_tensors
from torchvision.transforms import v2

Target = dict[str, Any]

TRANSFORM_NAMES: tuple[str, ...] = ("blur", "color", "rotate", "scale", "hflip")


@dataclass(frozen=True)
class AugmentationPolicy:
    """Which box-aware transforms run, with what strength, and how many augmented copies each image gets."""

    transforms: tuple[str, ...] = TRANSFORM_NAMES
    copies: int = 2
    apply_p: float = 0.5  # probability that each of blur / color / rotate / scale fires on a copy
    blur_kernel: int = 5
    blur_sigma: tuple[float, float] = (0.1, 2.0)
    brightness: float = 0.3
    contrast: float = 0.3
    rotate_degrees: float = 5.0
    scale_range: tuple[float, float] = (0.85, 1.15)
    hflip_p: float = 0.5
    min_box_size: float = 1.0  # boxes smaller than this (px) after a transform are dropped

    def __post_init__(self) -> None:
        # frozen dataclass: normalise lists (from JSON) to tuples through object.__setattr__
        for name in ("transforms", "blur_sigma", "scale_range"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        unknown = [t for t in self.transforms if t not in TRANSFORM_NAMES]
        if unknown:
            known = ", ".join(TRANSFORM_NAMES)
            raise ValueError(f"unknown augmentation transform {unknown[0]!r}; known: {known}")
        if len(set(self.transforms)) != len(self.transforms):
            raise ValueError(f"augmentation transforms repeat a name: {self.transforms}")
        if self.copies < 0:
            raise ValueError(f"copies must be >= 0, got {self.copies}")
        for name in ("apply_p", "hflip_p"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.blur_kernel < 1 or self.blur_kernel % 2 == 0:
            raise ValueError(f"blur_kernel must be a positive odd integer, got {self.blur_kernel}")
        if len(self.blur_sigma) != 2 or not 0 < self.blur_sigma[0] <= self.blur_sigma[1]:
            raise ValueError(f"blur_sigma must be (low, high) with 0 < low <= high, got {self.blur_sigma}")
        if len(self.scale_range) != 2 or not 0 < self.scale_range[0] <= self.scale_range[1]:
            raise ValueError(f"scale_range must be (low, high) with 0 < low <= high, got {self.scale_range}")
        if self.brightness < 0 or self.contrast < 0 or self.rotate_degrees < 0:
            raise ValueError("brightness, contrast and rotate_degrees must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form stored with a dataset version."""
        data = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AugmentationPolicy:
        """Inverse of `to_dict`; missing keys take defaults, unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        extra = sorted(set(data) - known)
        if extra:
            raise ValueError(f"unknown augmentation policy field(s): {', '.join(extra)}")
        return cls(**data)


def _transform(name: str, policy: AugmentationPolicy) -> v2.Transform:
    """One named box-aware transform with the policy's strength."""
    if name == "blur":
        blur = v2.GaussianBlur(kernel_size=policy.blur_kernel, sigma=policy.blur_sigma)
        return v2.RandomApply([blur], p=policy.apply_p)
    if name == "color":
        jitter = v2.ColorJitter(brightness=policy.brightness, contrast=policy.contrast)
        return v2.RandomApply([jitter], p=policy.apply_p)
    if name == "rotate":
        # expand=False keeps the canvas; rotated boxes become their axis-aligned hull, clamped at the end
        rotate = v2.RandomRotation(degrees=policy.rotate_degrees, expand=False)
        return v2.RandomApply([rotate], p=policy.apply_p)
    if name == "scale":
        # zoom about the centre on a fixed canvas, so batches keep one image size
        scale = v2.RandomAffine(degrees=0.0, scale=policy.scale_range)
        return v2.RandomApply([scale], p=policy.apply_p)
    if name == "hflip":
        return v2.RandomHorizontalFlip(p=policy.hflip_p)
    raise ValueError(f"unknown augmentation transform {name!r}; known: {', '.join(TRANSFORM_NAMES)}")


def build_augmentation(policy: AugmentationPolicy) -> v2.Compose:
    """Compose the policy's transforms for (tv_tensors.Image, {"boxes": BoundingBoxes XYXY, "labels": ...}).

    Ends with ClampBoundingBoxes + SanitizeBoundingBoxes, so every box stays inside the canvas and degenerate
    boxes are dropped together with their labels.
    """
    steps = [_transform(name, policy) for name in policy.transforms]
    steps += [v2.ClampBoundingBoxes(), v2.SanitizeBoundingBoxes(min_size=policy.min_box_size)]
    return v2.Compose(steps)


def make_target(boxes_xyxy: torch.Tensor, labels: torch.Tensor, canvas_size: tuple[int, int]) -> Target:
    """Detection target in the form the transforms expect; canvas_size is (height, width)."""
    boxes = tv_tensors.BoundingBoxes(
        boxes_xyxy.to(torch.float32).reshape(-1, 4), format=tv_tensors.BoundingBoxFormat.XYXY,
        canvas_size=canvas_size,
    )
    return {"boxes": boxes, "labels": labels.to(torch.int64).reshape(-1)}


def augmented_copies(
    image: tv_tensors.Image, target: Target, policy: AugmentationPolicy, *, seed: int
) -> list[tuple[tv_tensors.Image, Target]]:
    """`policy.copies` augmented copies of one image, reproducible from the seed, global RNG untouched."""
    transform = build_augmentation(policy)
    # torchvision's v2 transforms draw from torch's global RNG; fork it so callers' streams are unaffected
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return [transform(image, target) for _ in range(policy.copies)]
