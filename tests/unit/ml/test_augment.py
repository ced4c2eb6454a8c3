"""Box-aware augmentation: boxes follow the pixels and never leave the canvas."""

from __future__ import annotations

import json

import pytest
import torch
from torchvision import tv_tensors

from c4l.ml.augment import (
    TRANSFORM_NAMES,
    AugmentationPolicy,
    augmented_copies,
    build_augmentation,
    make_target,
)

H, W = 96, 160


def _sample(seed: int = 0) -> tuple[tv_tensors.Image, dict]:
    gen = torch.Generator().manual_seed(seed)
    image = tv_tensors.Image(torch.randint(0, 256, (3, H, W), dtype=torch.uint8, generator=gen))
    # boxes in the middle, touching every edge, and in a corner, so rotation/scale push some outside
    boxes = torch.tensor(
        [[40.0, 30.0, 70.0, 60.0], [0.0, 0.0, 20.0, 15.0], [140.0, 80.0, 160.0, 96.0], [0, 40.0, 160.0, 56.0]]
    )
    return image, make_target(boxes, torch.tensor([1, 2, 3, 1]), (H, W))


def test_hflip_twice_is_the_identity_on_boxes_and_pixels() -> None:
    flip = build_augmentation(AugmentationPolicy(transforms=("hflip",), hflip_p=1.0))
    image, target = _sample()
    once_image, once = flip(image, target)
    twice_image, twice = flip(once_image, once)
    assert not torch.equal(once["boxes"], target["boxes"])
    assert torch.equal(once["boxes"][0], torch.tensor([W - 70.0, 30.0, W - 40.0, 60.0]))
    assert torch.equal(twice["boxes"], target["boxes"])
    assert torch.equal(twice["labels"], target["labels"])
    assert torch.equal(twice_image, image)


@pytest.mark.parametrize("name", TRANSFORM_NAMES)
def test_boxes_stay_inside_the_image_after_every_transform(name: str) -> None:
    # strong settings and p=1 so each transform really moves boxes towards or past the border
    policy = AugmentationPolicy(
        transforms=(name,), apply_p=1.0, hflip_p=1.0, rotate_degrees=30.0, scale_range=(0.5, 1.6)
    )
    transform = build_augmentation(policy)
    for seed in range(10):
        torch.manual_seed(seed)
        image, target = _sample(seed)
        out_image, out = transform(image, target)
        boxes = out["boxes"]
        assert out_image.shape == image.shape and out_image.dtype == torch.uint8
        assert isinstance(boxes, tv_tensors.BoundingBoxes) and tuple(boxes.canvas_size) == (H, W)
        assert len(boxes) == len(out["labels"]) > 0
        assert (boxes[:, 0] >= 0).all() and (boxes[:, 1] >= 0).all()
        assert (boxes[:, 2] <= W).all() and (boxes[:, 3] <= H).all()
        assert (boxes[:, 2] > boxes[:, 0]).all() and (boxes[:, 3] > boxes[:, 1]).all()


def test_full_policy_keeps_boxes_inside_and_drops_labels_with_boxes() -> None:
    policy = AugmentationPolicy(apply_p=1.0, rotate_degrees=45.0, scale_range=(1.8, 2.0))
    image, target = _sample()
    for _, out in augmented_copies(image, target, policy, seed=3):
        boxes = out["boxes"]
        assert len(boxes) == len(out["labels"])
        assert (boxes >= 0).all() and (boxes[:, 2] <= W).all() and (boxes[:, 3] <= H).all()


def test_augmented_copies_are_reproducible_and_count_k() -> None:
    image, target = _sample()
    policy = AugmentationPolicy(copies=3, apply_p=1.0)
    first = augmented_copies(image, target, policy, seed=7)
    second = augmented_copies(image, target, policy, seed=7)
    assert len(first) == 3
    for (img_a, tgt_a), (img_b, tgt_b) in zip(first, second, strict=True):
        assert torch.equal(img_a, img_b) and torch.equal(tgt_a["boxes"], tgt_b["boxes"])


def test_unknown_transform_name_is_a_value_error_naming_it() -> None:
    with pytest.raises(ValueError, match="'sharpen'"):
        AugmentationPolicy(transforms=("blur", "sharpen"))
    with pytest.raises(ValueError, match="'mosaic'"):
        AugmentationPolicy.from_dict({"transforms": ["mosaic"]})


def test_policy_round_trips_through_json() -> None:
    policy = AugmentationPolicy(transforms=("hflip", "blur"), copies=4, blur_sigma=(0.5, 1.0))
    restored = AugmentationPolicy.from_dict(json.loads(json.dumps(policy.to_dict())))
    assert restored == policy
    assert restored.transforms == ("hflip", "blur")


def test_policy_rejects_unknown_fields_and_bad_values() -> None:
    with pytest.raises(ValueError, match="colour"):
        AugmentationPolicy.from_dict({"colour": 1})
    with pytest.raises(ValueError, match="copies"):
        AugmentationPolicy(copies=-1)
    with pytest.raises(ValueError, match="blur_kernel"):
        AugmentationPolicy(blur_kernel=4)
