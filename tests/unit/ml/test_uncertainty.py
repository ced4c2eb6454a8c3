"""σ_x: the vote formula, image- and box-level variants, test-time copies and their inversion, batching."""

from __future__ import annotations

import pytest
import torch
from torch import Tensor, nn
from torchvision.ops import box_iou

from c4l.ml.tta import (
    MAX_COPIES,
    Brightness,
    Compose,
    GaussianBlur,
    HorizontalFlip,
    Identity,
    Scale,
    default_copies,
)
from c4l.ml.uncertainty import (
    box_level_sigma,
    image_level_sigma,
    predict_copies,
    prediction_variance,
    score_uncertainty,
    top_class_vote,
)

pytestmark = pytest.mark.unit

H, W = 64, 96
SQUARE = (10.0, 20.0, 30.0, 44.0)  # x1, y1, x2, y2: off-centre, so a missed flip inversion shows


def scene() -> Tensor:
    image = torch.zeros(3, H, W)
    x1, y1, x2, y2 = map(int, SQUARE)
    image[:, y1:y2, x1:x2] = 1.0
    return image


class BrightSquareDetector(nn.Module):
    """Stand-in detector: a box around the pixels above half the peak; label 1, or by the half it is in."""

    def __init__(self, label_by_side: bool = False) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(1))  # gives the model a device
        self.label_by_side = label_by_side
        self.batches: list[int] = []

    def forward(self, images: list[Tensor]) -> list[dict[str, Tensor]]:
        self.batches.append(len(images))
        out = []
        for image in images:
            gray = image.mean(0)
            ys, xs = torch.nonzero(gray > 0.5 * gray.max(), as_tuple=True)
            box = torch.tensor([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], dtype=torch.float32)
            centre_x = float(box[0, 0] + box[0, 2]) / 2
            label = 1 if not self.label_by_side or centre_x < image.shape[-1] / 2 else 2
            out.append({"boxes": box, "scores": torch.tensor([0.9]), "labels": torch.tensor([label])})
        return out


class InputBlindDetector(nn.Module):
    """Ignores the pixels: the same label and a full-frame box (or nothing at all) for every input."""

    def __init__(self, empty: bool = False) -> None:
        super().__init__()
        self.empty = empty

    def forward(self, images: list[Tensor]) -> list[dict[str, Tensor]]:
        if self.empty:
            return [pred() for _ in images]
        return [
            {
                "boxes": torch.tensor([[0.0, 0.0, float(im.shape[-1]), float(im.shape[-2])]]),
                "scores": torch.tensor([0.8]),
                "labels": torch.tensor([3]),
            }
            for im in images
        ]


def pred(*dets: tuple[tuple[float, float, float, float], float, int]) -> dict[str, Tensor]:
    """A prediction from (box, score, label) triples."""
    return {
        "boxes": torch.tensor([d[0] for d in dets], dtype=torch.float32).reshape(-1, 4),
        "scores": torch.tensor([d[1] for d in dets], dtype=torch.float32),
        "labels": torch.tensor([d[2] for d in dets], dtype=torch.int64),
    }


# --- the formula --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("votes", "sigma"),
    [
        ([1] * 8, 0.0),
        ([1] * 4 + [2] * 4, 0.5),
        (list(range(1, 9)), 0.875),
        ([0] * 8, 0.0),
        ([0] * 4 + [1] * 4, 0.5),
    ],
    ids=["eight_equal", "four_four", "eight_different", "all_background", "half_background"],
)
def test_prediction_variance(votes: list[int], sigma: float) -> None:
    assert prediction_variance(votes) == pytest.approx(sigma)


def test_prediction_variance_counts_missing_votes_as_background() -> None:
    assert prediction_variance([1, 1], n=4) == pytest.approx(0.5)
    assert prediction_variance([], n=8) == 0.0
    with pytest.raises(ValueError):
        prediction_variance([1, 2, 3], n=2)
    with pytest.raises(ValueError):
        prediction_variance([])


# --- image level --------------------------------------------------------------------------------------------


def test_top_class_vote_uses_the_best_detection_above_threshold() -> None:
    box = (0, 0, 10, 10)
    assert top_class_vote(pred((box, 0.5, 2), (box, 0.9, 1), (box, 0.7, 3))) == 1
    assert top_class_vote(pred((box, 0.29, 2)), score_threshold=0.3) == 0
    assert top_class_vote(pred((box, 0.3, 2)), score_threshold=0.3) == 2  # ≥ threshold passes
    assert top_class_vote(pred()) == 0


def test_image_level_sigma_on_hand_made_predictions() -> None:
    box = (0, 0, 10, 10)
    agree = [pred((box, 0.9, 1), (box, 0.5, 2))] * 8
    assert image_level_sigma(agree) == 0.0
    split = [pred((box, 0.9, 1))] * 4 + [pred((box, 0.9, 2))] * 4
    assert image_level_sigma(split) == pytest.approx(0.5)
    # below threshold → background, which is a class of its own
    faint = [pred((box, 0.9, 1))] * 6 + [pred((box, 0.1, 1))] * 2
    assert image_level_sigma(faint) == pytest.approx(0.25)
    assert image_level_sigma([pred()] * 8) == 0.0


# --- box level ----------------------------------------------------------------------------------------------


def test_box_level_sigma_on_hand_made_predictions() -> None:
    a, b = (10, 10, 50, 50), (100, 100, 140, 160)
    assert box_level_sigma([pred((a, 0.9, 1))] * 8) == 0.0
    # one object seen by half the copies: 4 votes for it, 4 for background
    assert box_level_sigma([pred((a, 0.9, 1))] * 4 + [pred()] * 4) == pytest.approx(0.5)
    # same object, classes split 4/4
    assert box_level_sigma([pred((a, 0.9, 1))] * 4 + [pred((a, 0.8, 2))] * 4) == pytest.approx(0.5)
    # a stable object and a one-copy ghost: mean of 0 and 1 − 7/8
    ghost = [pred((a, 0.9, 1), (b, 0.6, 2))] + [pred((a, 0.9, 1))] * 7
    assert box_level_sigma(ghost) == pytest.approx((0.0 + 0.125) / 2)
    assert box_level_sigma([pred()] * 8) == 0.0


def test_box_level_matching_respects_the_iou_threshold() -> None:
    a = (0.0, 0.0, 10.0, 10.0)
    shifted = (5.0, 0.0, 15.0, 10.0)  # IoU with a = 50 / 150 = 1/3
    preds = [pred((a, 0.9, 1))] * 4 + [pred((shifted, 0.9, 1))] * 4
    assert box_level_sigma(preds, iou=0.5) == pytest.approx(0.5)  # two objects, each seen by half
    assert box_level_sigma(preds, iou=0.3) == 0.0  # one object seen by all


def test_box_level_takes_one_detection_per_copy_per_object() -> None:
    a = (0.0, 0.0, 10.0, 10.0)
    # copy 0 sees the object twice: the duplicate founds a second object, votes [1, 0, 0, 0] → σ = 1 − 3/4
    preds = [pred((a, 0.9, 1), (a, 0.8, 1))] + [pred((a, 0.9, 1))] * 3
    assert box_level_sigma(preds) == pytest.approx((0.0 + 0.25) / 2)


def test_box_level_ignores_detections_below_threshold() -> None:
    a = (0.0, 0.0, 10.0, 10.0)
    preds = [pred((a, 0.9, 1))] * 4 + [pred((a, 0.2, 1))] * 4
    assert box_level_sigma(preds, score_threshold=0.3) == pytest.approx(0.5)
    assert box_level_sigma(preds, score_threshold=0.1) == 0.0


def reference_box_sigma(preds: list[dict[str, Tensor]], score_threshold: float, iou: float) -> float:
    """box_level_sigma's docstring rule, written out plainly."""
    dets = [
        (float(s), i, j, p["boxes"][j], int(p["labels"][j]))
        for i, p in enumerate(preds)
        for j, s in enumerate(p["scores"])
        if s >= score_threshold
    ]
    dets.sort(key=lambda d: (-d[0], d[1], d[2]))
    objects: list[dict] = []
    for _, copy_id, _, box, label in dets:
        best, best_iou = None, -1.0
        for obj in objects:
            if copy_id in obj["votes"]:
                continue
            overlap = float(box_iou(box[None], obj["anchor"][None])[0, 0])
            if overlap >= iou and overlap > best_iou:
                best, best_iou = obj, overlap
        if best is None:
            objects.append({"anchor": box, "votes": {copy_id: label}})
        else:
            best["votes"][copy_id] = label
    if not objects:
        return 0.0
    n = len(preds)
    return sum(prediction_variance(list(o["votes"].values()), n=n) for o in objects) / len(objects)


@pytest.mark.parametrize("seed", range(10))
def test_box_level_sigma_follows_its_stated_rule(seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    preds = []
    for _ in range(8):
        k = int(torch.randint(0, 25, (1,), generator=g))
        # boxes near a few fixed objects, so matching, duplicates and misses all happen
        objects = torch.tensor([[30.0, 30.0], [80.0, 40.0], [50.0, 90.0]])
        centres = objects[torch.randint(0, 3, (k,), generator=g)] + torch.randn(k, 2, generator=g) * 6
        half = 10 + torch.rand(k, 2, generator=g) * 8
        boxes = torch.cat([centres - half, centres + half], dim=1)
        scores = torch.rand(k, generator=g)
        labels = torch.randint(1, 4, (k,), generator=g)
        preds.append({"boxes": boxes, "scores": scores, "labels": labels})
    assert box_level_sigma(preds) == pytest.approx(reference_box_sigma(preds, 0.3, 0.5), abs=1e-12)


# --- copies and their inversion -----------------------------------------------------------------------------


def test_default_copies() -> None:
    names = [c.name for c in default_copies()]
    assert names == [
        "identity", "hflip", "scale(0.8)", "scale(1.25)", "brightness(0.7)", "brightness(1.3)",
        "blur(5,1)", "hflip+scale(0.8)",
    ]  # fmt: skip
    assert len(set(c.name for c in default_copies(MAX_COPIES))) == MAX_COPIES
    with pytest.raises(ValueError):
        default_copies(MAX_COPIES + 1)


def test_flip_and_scale_invert_exactly() -> None:
    boxes = torch.tensor([[10.0, 20.0, 30.0, 44.0]])
    in_flipped_frame = torch.tensor([[W - 30.0, 20.0, W - 10.0, 44.0]])
    torch.testing.assert_close(HorizontalFlip().invert_boxes(in_flipped_frame, (H, W)), boxes)
    # 64x96 scaled by 0.8 is 51x77 (rounded) content, centred in the unchanged 64x96 frame at offset (6, 9);
    # the inverse uses those sizes, not 1/0.8
    assert Scale(0.8).output_size((H, W)) == (H, W) and Scale(0.8).scaled_size((H, W)) == (51, 77)
    offset = torch.tensor([9.0, 6.0, 9.0, 6.0])
    scaled = boxes * torch.tensor([77 / W, 51 / H, 77 / W, 51 / H]) + offset
    torch.testing.assert_close(Scale(0.8).invert_boxes(scaled, (H, W)), boxes)
    both = Compose((HorizontalFlip(), Scale(0.8)))
    in_both = in_flipped_frame * torch.tensor([77 / W, 51 / H, 77 / W, 51 / H]) + offset
    torch.testing.assert_close(both.invert_boxes(in_both, (H, W)), boxes)
    # 1.25x is 80x120 content, cropped to the frame at offset (-8, -12)
    up = boxes * torch.tensor([120 / W, 80 / H, 120 / W, 80 / H]) - torch.tensor([12.0, 8.0, 12.0, 8.0])
    torch.testing.assert_close(Scale(1.25).invert_boxes(up, (H, W)), boxes)


@pytest.mark.parametrize("copy", default_copies(MAX_COPIES), ids=lambda c: c.name)
def test_stand_in_detector_box_maps_back_onto_the_original_square(copy) -> None:
    image = scene()
    augmented = copy.apply(image)
    assert augmented.shape[-2:] == copy.output_size((H, W))
    found = BrightSquareDetector()([augmented])[0]["boxes"]
    # the detector's box is in the copy's frame: without inversion flips and scales would miss
    torch.testing.assert_close(copy.invert_boxes(found, (H, W)), torch.tensor([SQUARE]), atol=1.5, rtol=0)


def test_copies_do_not_modify_their_input() -> None:
    image = scene()
    before = image.clone()
    for copy in default_copies(MAX_COPIES):
        copy.apply(image)
    torch.testing.assert_close(image, before)


def test_photometric_copies_keep_boxes() -> None:
    boxes = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    for copy in (Identity(), Brightness(0.5), GaussianBlur(3, 0.5)):
        assert copy.output_size((H, W)) == (H, W)
        torch.testing.assert_close(copy.invert_boxes(boxes, (H, W)), boxes)


@pytest.mark.parametrize(("kernel_size", "sigma"), [(5, 1.0), (3, 0.5), (7, 2.0), (1, 1.0)])
def test_the_blurred_copy_is_torchvisions_gaussian_blur(kernel_size: int, sigma: float) -> None:
    from torchvision.transforms.v2 import functional as TF

    image = torch.rand(3, 40, 56, generator=torch.Generator().manual_seed(kernel_size))
    expected = TF.gaussian_blur(image, kernel_size=[kernel_size] * 2, sigma=[sigma] * 2)
    torch.testing.assert_close(GaussianBlur(kernel_size, sigma).apply(image), expected, rtol=0, atol=1e-6)
    batch = torch.stack([image, image.flip(-1)])
    torch.testing.assert_close(GaussianBlur(kernel_size, sigma).apply(batch)[1], expected.flip(-1), rtol=0, atol=1e-6)


@pytest.mark.parametrize("factor", [1.25, 1.5])
def test_an_enlarged_copy_is_torchs_bilinear_resize_cropped(factor: float) -> None:
    # the CPU path resizes with OpenCV; it must stay torch's antialiased bilinear within float rounding
    image = torch.rand(3, 40, 56, generator=torch.Generator().manual_seed(3))
    copy = Scale(factor)
    sh, sw = copy.scaled_size((40, 56))
    top, left = (sh - 40) // 2, (sw - 56) // 2
    full = torch.nn.functional.interpolate(image[None], size=(sh, sw), mode="bilinear", align_corners=False,
                                           antialias=True)[0].clamp(0, 1)
    torch.testing.assert_close(copy.apply(image), full[:, top : top + 40, left : left + 56], rtol=0, atol=5e-5)


def test_copies_of_an_image_that_needs_gradients_stay_in_torch() -> None:
    image = torch.rand(3, 40, 56, generator=torch.Generator().manual_seed(4)).requires_grad_()
    for copy in (GaussianBlur(5, 1.0), Scale(1.25)):
        out = copy.apply(image)
        assert out.grad_fn is not None and out.shape == image.shape


# --- through a model ----------------------------------------------------------------------------------------


def test_all_copies_go_through_the_model_as_one_batch() -> None:
    model = BrightSquareDetector()
    predictions = predict_copies(model, scene(), default_copies(8))
    assert model.batches == [8]
    for p in predictions:
        torch.testing.assert_close(p["boxes"], torch.tensor([SQUARE]), atol=1.5, rtol=0)


@pytest.mark.parametrize("variant", ["image", "box"])
def test_consistent_detector_gives_zero_sigma(variant: str) -> None:
    model = BrightSquareDetector()
    sigmas = score_uncertainty(model, [scene(), scene().flip(-1)], variant=variant)
    assert sigmas == [0.0, 0.0]
    assert model.batches == [8, 8]


@pytest.mark.parametrize("variant", ["image", "box"])
@pytest.mark.parametrize("empty", [False, True], ids=["constant", "nothing"])
def test_model_that_ignores_its_input_gives_zero_sigma(variant: str, empty: bool) -> None:
    images = [scene(), torch.rand(3, 40, 50), torch.zeros(3, 33, 21)]
    assert score_uncertainty(InputBlindDetector(empty), images, variant=variant) == [0.0, 0.0, 0.0]


def test_flip_sensitive_detector_disagrees_on_flipped_copies() -> None:
    # label 1 when the square is in the left half; the two flipped copies of default_copies(8) see it right
    sigma = score_uncertainty(BrightSquareDetector(label_by_side=True), [scene()])
    assert sigma == [pytest.approx(2 / 8)]
    box_sigma = score_uncertainty(BrightSquareDetector(label_by_side=True), [scene()], variant="box")
    assert box_sigma == [pytest.approx(2 / 8)]


def test_eval_mode_during_scoring_and_training_mode_restored() -> None:
    class ModeRecorder(InputBlindDetector):
        def forward(self, images: list[Tensor]) -> list[dict[str, Tensor]]:
            assert not self.training and not torch.is_grad_enabled()
            return super().forward(images)

    model = ModeRecorder().train()
    score_uncertainty(model, [scene()])
    assert model.training


def test_bad_arguments_are_refused() -> None:
    model = InputBlindDetector()
    with pytest.raises(ValueError, match="variant 'pixel'"):
        score_uncertainty(model, [scene()], variant="pixel")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="at least 2 copies"):
        score_uncertainty(model, [scene()], copies=[Identity()])
    with pytest.raises(ValueError, match=r"\[3, H, W\]"):
        score_uncertainty(model, [torch.zeros(1, 3, 8, 8)])
    with pytest.raises(ValueError, match="float"):
        score_uncertainty(model, [torch.zeros(3, 8, 8, dtype=torch.uint8)])
