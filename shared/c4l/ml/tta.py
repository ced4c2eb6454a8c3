"""Deterministic test-time copies x̃_i of an image for the uncertainty σ_x, each able to map its boxes back."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np
import torch
from torch import Tensor
from torch.nn import functional as F

Size = tuple[int, int]  # (height, width), as torchvision's image_size


def _on_cpu_planes(image: Tensor) -> bool:
    """Whether OpenCV can stand in for torch on `image`: a CPU float32 tensor that needs no gradient."""
    return image.device.type == "cpu" and image.dtype == torch.float32 and not image.requires_grad


def _per_plane(image: Tensor, op: Callable[[np.ndarray], np.ndarray]) -> Tensor:
    """`op` on every (H, W) plane of a CPU float32 image (OpenCV filters one plane in a fraction of torch's time)."""
    planes = image.reshape(-1, *image.shape[-2:]).contiguous().numpy()
    out = np.stack([op(plane) for plane in planes])
    return torch.from_numpy(out).reshape(*image.shape[:-2], *out.shape[-2:])


@runtime_checkable
class AugmentedCopy(Protocol):
    """One augmented version x̃_i: transforms a [3, H, W] float image, maps boxes back to the original frame.

    apply never modifies its input in place (the identity returns it as is); invert_boxes takes xyxy boxes in
    the copy's frame and the original (height, width) and returns xyxy boxes in the original frame.
    """

    @property
    def name(self) -> str: ...

    def output_size(self, size: Size) -> Size: ...

    def apply(self, image: Tensor) -> Tensor: ...

    def invert_boxes(self, boxes: Tensor, orig_size: Size) -> Tensor: ...


class _Photometric:
    """Base for copies that change pixel values only: the frame is unchanged, so boxes need no inversion."""

    def output_size(self, size: Size) -> Size:
        return size

    def invert_boxes(self, boxes: Tensor, orig_size: Size) -> Tensor:
        return boxes


@dataclass(frozen=True)
class Identity(_Photometric):
    """x̃ = x."""

    @property
    def name(self) -> str:
        return "identity"

    def apply(self, image: Tensor) -> Tensor:
        return image


@dataclass(frozen=True)
class Brightness(_Photometric):
    """x̃ = clamp(factor · x, 0, 1) on images in [0, 1]."""

    factor: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.factor) and self.factor > 0):
            raise ValueError(f"brightness factor must be positive, got {self.factor}")

    @property
    def name(self) -> str:
        return f"brightness({self.factor:g})"

    def apply(self, image: Tensor) -> Tensor:
        return (image * self.factor).clamp_(0.0, 1.0)


@dataclass(frozen=True)
class GaussianBlur(_Photometric):
    """x̃ = x ∗ Gaussian(kernel_size, sigma)."""

    kernel_size: int = 5
    sigma: float = 1.0

    def __post_init__(self) -> None:
        if self.kernel_size < 1 or self.kernel_size % 2 == 0:
            raise ValueError(f"blur kernel_size must be a positive odd integer, got {self.kernel_size}")
        if not self.sigma > 0:
            raise ValueError(f"blur sigma must be positive, got {self.sigma}")

    @property
    def name(self) -> str:
        return f"blur({self.kernel_size},{self.sigma:g})"

    def apply(self, image: Tensor) -> Tensor:
        """torchvision's gaussian_blur (same kernel, reflect padding) as two 1-d convolutions.

        Equal to it within float rounding (4e-7) at about half its cost: on a 320x192 frame on one CPU thread
        1.4-3.6 ms instead of 5.6, beside σ's 8 forward passes of ~23 ms each (fcos_tiny). On a CPU float32
        image OpenCV's separable filter does the same two passes in 0.2 ms (equal to torchvision's within 4e-7).
        """
        half = (self.kernel_size - 1) * 0.5
        x = torch.linspace(-half, half, steps=self.kernel_size, dtype=image.dtype, device=image.device)
        pdf = torch.exp(-0.5 * (x / self.sigma).pow(2))
        kernel = pdf / pdf.sum()
        if _on_cpu_planes(image):
            # the same kernel; OpenCV's reflect-101 border is torch's "reflect": 0.2 ms instead of 1.4-3.6
            taps = kernel.numpy()
            return _per_plane(image, lambda plane: cv2.sepFilter2D(
                plane, -1, taps, taps, borderType=cv2.BORDER_REFLECT_101))
        pad = self.kernel_size // 2
        planes = F.pad(image.reshape(-1, 1, *image.shape[-2:]), [pad] * 4, mode="reflect")
        planes = F.conv2d(F.conv2d(planes, kernel.view(1, 1, 1, -1)), kernel.view(1, 1, -1, 1))
        return planes.reshape(image.shape)


@dataclass(frozen=True)
class HorizontalFlip:
    """x̃(u, v) = x(W − u, v); a box [x1, y1, x2, y2] maps back to [W − x2, y1, W − x1, y2]."""

    @property
    def name(self) -> str:
        return "hflip"

    def output_size(self, size: Size) -> Size:
        return size

    def apply(self, image: Tensor) -> Tensor:
        return image.flip(-1)

    def invert_boxes(self, boxes: Tensor, orig_size: Size) -> Tensor:
        width = orig_size[1]
        return torch.stack([width - boxes[:, 2], boxes[:, 1], width - boxes[:, 0], boxes[:, 3]], dim=1)


@dataclass(frozen=True)
class Scale:
    """Resize the content by factor inside a canvas of the frame's own size, centred.

    Every torchvision detector resizes its input to a fixed min/max size, so a copy that merely changed the
    frame's size would reach the network at the frame's size again (only resampling blur would differ). Here the
    frame keeps its size and the objects change theirs: factor < 1 shrinks the scene onto a canvas filled with
    the image's mean colour, factor > 1 enlarges it and keeps the centre. A box maps back by
    x = (x' − left) · W / W', with the rounded scaled size W' and the (possibly negative) offset left.
    """

    factor: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.factor) and self.factor > 0):
            raise ValueError(f"scale factor must be positive, got {self.factor}")

    @property
    def name(self) -> str:
        return f"scale({self.factor:g})"

    def output_size(self, size: Size) -> Size:
        return size

    def scaled_size(self, size: Size) -> Size:
        """The content's size inside the canvas: round half up, never to zero."""
        return tuple(max(1, math.floor(s * self.factor + 0.5)) for s in size)  # type: ignore[return-value]

    def _offset(self, size: Size) -> tuple[int, int]:
        """(top, left) of the scaled content in the canvas; negative when it is larger and cropped."""
        (h, w), (sh, sw) = size, self.scaled_size(size)
        return (h - sh) // 2, (w - sw) // 2

    def apply(self, image: Tensor) -> Tensor:
        h, w = int(image.shape[-2]), int(image.shape[-1])
        sh, sw = self.scaled_size((h, w))
        if sh >= h and sw >= w and _on_cpu_planes(image):
            # enlarging: antialiasing does nothing, and OpenCV's bilinear (the same half-pixel centres) gives
            # torch's values within 2e-5 at a tenth of its time
            scaled = _per_plane(image, lambda plane: cv2.resize(plane, (sw, sh), interpolation=cv2.INTER_LINEAR))
        else:
            scaled = F.interpolate(image[None], size=(sh, sw), mode="bilinear", align_corners=False,
                                   antialias=True)[0]
        scaled = scaled.clamp_(0.0, 1.0)  # bilinear+antialias can overshoot [0, 1] slightly
        top, left = self._offset((h, w))
        canvas = image.mean(dim=(-2, -1), keepdim=True).expand(-1, h, w).clone()
        src_y, dst_y = max(0, -top), max(0, top)
        src_x, dst_x = max(0, -left), max(0, left)
        n_y, n_x = min(sh - src_y, h - dst_y), min(sw - src_x, w - dst_x)
        canvas[:, dst_y : dst_y + n_y, dst_x : dst_x + n_x] = scaled[:, src_y : src_y + n_y, src_x : src_x + n_x]
        return canvas

    def invert_boxes(self, boxes: Tensor, orig_size: Size) -> Tensor:
        (h, w), (sh, sw) = orig_size, self.scaled_size(orig_size)
        top, left = self._offset(orig_size)
        shift = torch.tensor([left, top, left, top], dtype=boxes.dtype, device=boxes.device)
        ratio = torch.tensor([w / sw, h / sh, w / sw, h / sh], dtype=boxes.dtype, device=boxes.device)
        out = (boxes - shift) * ratio
        out[:, 0::2] = out[:, 0::2].clamp(0, w)
        out[:, 1::2] = out[:, 1::2].clamp(0, h)
        return out


@dataclass(frozen=True)
class Compose:
    """Apply steps left to right; boxes are inverted right to left, each step against the size it saw."""

    steps: tuple[AugmentedCopy, ...]

    @property
    def name(self) -> str:
        return "+".join(step.name for step in self.steps)

    def output_size(self, size: Size) -> Size:
        for step in self.steps:
            size = step.output_size(size)
        return size

    def apply(self, image: Tensor) -> Tensor:
        for step in self.steps:
            image = step.apply(image)
        return image

    def invert_boxes(self, boxes: Tensor, orig_size: Size) -> Tensor:
        sizes = [orig_size]
        for step in self.steps[:-1]:
            sizes.append(step.output_size(sizes[-1]))
        for step, size in zip(reversed(self.steps), reversed(sizes), strict=True):
            boxes = step.invert_boxes(boxes, size)
        return boxes


def _canonical_copies() -> tuple[AugmentedCopy, ...]:
    """All copies in the fixed order default_copies draws from (the first 8 are the default N=8)."""
    singles: tuple[AugmentedCopy, ...] = (
        Scale(0.8),
        Scale(1.25),
        Brightness(0.7),
        Brightness(1.3),
        GaussianBlur(5, 1.0),
    )
    flipped = tuple(Compose((HorizontalFlip(), step)) for step in singles)
    return (Identity(), HorizontalFlip(), *singles, *flipped)


MAX_COPIES = len(_canonical_copies())


def default_copies(n: int = 8) -> tuple[AugmentedCopy, ...]:
    """The first n of: identity, hflip, scale 0.8/1.25, brightness 0.7/1.3, blur, then hflip∘ each of them."""
    if not 1 <= n <= MAX_COPIES:
        raise ValueError(f"number of copies must be between 1 and {MAX_COPIES}, got {n}")
    return _canonical_copies()[:n]
