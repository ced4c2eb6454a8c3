"""VlmScorer: open_clip's eval transform, normalised float16 embeddings, prompt ensembles, safe loading."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open_clip
import pytest
import torch
from PIL import Image
from safetensors.torch import save_file

from c4l.ml.vlm.confidence import confidence
from c4l.ml.vlm.demo import register_demo_config
from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS
from c4l.ml.vlm.scorer import DEFAULT_MODEL, DEFAULT_PRETRAINED, VlmScorer, file_sha256


@pytest.fixture(scope="module")
def model_name() -> str:
    return register_demo_config()


@pytest.fixture(scope="module")
def scorer(model_name: str) -> VlmScorer:
    return VlmScorer.random_init(model_name, seed=0, threads=1)


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (192, 320, 3), dtype=np.uint8) for _ in range(7)]


def test_image_embeddings_are_float16_and_unit_length(scorer: VlmScorer, images: list[np.ndarray]) -> None:
    emb = scorer.encode_images(images, batch_size=3)
    assert emb.dtype == np.float16 and emb.shape == (7, scorer.embed_dim)
    np.testing.assert_allclose(np.linalg.norm(emb.astype(np.float32), axis=1), 1.0, atol=2e-3)
    assert scorer.encode_images([], batch_size=3).shape == (0, scorer.embed_dim)


def test_batch_size_and_input_type_do_not_change_embeddings(scorer: VlmScorer, images: list[np.ndarray]) -> None:
    one_by_one = scorer.encode_images(images, batch_size=1)
    batched = scorer.encode_images(images, batch_size=32)
    from_pil = scorer.encode_images([Image.fromarray(a) for a in images], batch_size=4)
    np.testing.assert_allclose(one_by_one.astype(np.float32), batched.astype(np.float32), atol=2e-3)
    np.testing.assert_array_equal(from_pil, scorer.encode_images(images, batch_size=4))


def test_preprocessing_is_open_clips_eval_transform(
    model_name: str, scorer: VlmScorer, images: list[np.ndarray]
) -> None:
    torch.manual_seed(0)
    model, _, preprocess = open_clip.create_model_and_transforms(model_name, pretrained=None)
    pixels = torch.stack([preprocess(Image.fromarray(a)) for a in images])
    with torch.inference_mode():
        expected = model.eval().encode_image(pixels, normalize=True).numpy().astype(np.float16)
    # equal up to one float16 step: the scorer's batches and threads may round one of 896 values the other way
    # (seen on one machine); a different resize or normalisation moves values by 1e-2, far outside this
    np.testing.assert_allclose(scorer.encode_images(images).astype(np.float32), expected.astype(np.float32),
                               rtol=1e-3, atol=1e-5)


def test_prompt_ensemble_is_the_renormalised_mean(scorer: VlmScorer) -> None:
    prompts = list(BUILTIN_SCENARIOS["fog"].positive)
    each = scorer.encode_texts(prompts)
    np.testing.assert_allclose(np.linalg.norm(each, axis=1), 1.0, atol=1e-5)
    mean = each.mean(axis=0)
    np.testing.assert_allclose(scorer.encode_prompts(prompts), mean / np.linalg.norm(mean), atol=1e-6)


def test_rescoring_stored_embeddings_equals_scoring_from_pixels(
    scorer: VlmScorer, images: list[np.ndarray], tmp_path: Path
) -> None:
    scenario = BUILTIN_SCENARIOS["light_pollution"]
    from_pixels = scorer.score(images, scenario, batch_size=4)
    np.save(tmp_path / "pool.npy", scorer.encode_images(images, batch_size=4))
    stored = np.load(tmp_path / "pool.npy")
    text = scorer.scenario_embeddings(scenario)
    np.testing.assert_array_equal(confidence(stored, text.positive, text.neutrals, scorer.logit_scale), from_pixels)
    assert ((from_pixels >= 0) & (from_pixels <= 1)).all()


def test_threads_are_capped_while_encoding_and_restored_after(
    model_name: str, images: list[np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    scorer = VlmScorer.random_init(model_name, threads=1)
    seen: list[int] = []
    original = scorer.model.encode_image

    def spy(pixels: torch.Tensor, normalize: bool = False) -> torch.Tensor:
        seen.append(torch.get_num_threads())
        return original(pixels, normalize=normalize)

    monkeypatch.setattr(scorer.model, "encode_image", spy)
    before = torch.get_num_threads()
    scorer.encode_images(images[:2])
    assert seen == [1] and torch.get_num_threads() == before


def test_checkpoint_round_trip_names_the_weights_sha256(
    model_name: str, scorer: VlmScorer, images: list[np.ndarray], tmp_path: Path
) -> None:
    path = tmp_path / "weights.safetensors"
    save_file({k: v.contiguous() for k, v in scorer.model.state_dict().items()}, str(path))
    loaded = VlmScorer.from_checkpoint(path, model_name, threads=1)
    assert loaded.vlm_id == f"open_clip/{model_name}/sha256:{file_sha256(path)}"
    np.testing.assert_array_equal(loaded.encode_images(images), scorer.encode_images(images))
    assert loaded.logit_scale == pytest.approx(scorer.logit_scale)
    # a pretrained value that is a file goes through the same safe loader
    assert VlmScorer.from_pretrained(model_name, str(path), threads=1).vlm_id == loaded.vlm_id


def test_pickle_checkpoints_are_refused_without_unpickling(
    model_name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "weights.pt"
    path.write_bytes(b"not even a pickle")

    def no_unpickling(*args: object, **kwargs: object) -> None:
        raise AssertionError("torch.load must never run on a user checkpoint")

    monkeypatch.setattr(torch, "load", no_unpickling)
    with pytest.raises(ValueError, match="only .safetensors"):
        VlmScorer.from_checkpoint(path, model_name)
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(b"\x00" * 64)
    with pytest.raises(ValueError, match="not a valid safetensors"):
        VlmScorer.from_checkpoint(corrupt, model_name)


def test_random_init_is_seeded_and_says_so(model_name: str, images: list[np.ndarray]) -> None:
    a = VlmScorer.from_pretrained(model_name, None, threads=1)
    b = VlmScorer.random_init(model_name, seed=0, threads=1)
    assert a.vlm_id == b.vlm_id == f"open_clip/{model_name}/random-init:seed=0"
    np.testing.assert_array_equal(a.encode_images(images[:2]), b.encode_images(images[:2]))
    assert VlmScorer.random_init(model_name, seed=1, threads=1).vlm_id.endswith("seed=1")


def test_default_vlm_is_a_real_open_clip_name_and_tag() -> None:
    # the users' path: checked against open_clip's registry, nothing is downloaded
    assert DEFAULT_PRETRAINED in open_clip.list_pretrained_tags_by_model(DEFAULT_MODEL)


def test_bad_array_inputs_are_value_errors(scorer: VlmScorer) -> None:
    with pytest.raises(ValueError, match="uint8"):
        scorer.encode_images([np.zeros((10, 10, 3), dtype=np.float32)])
    with pytest.raises(ValueError, match="uint8"):
        scorer.encode_images([np.zeros((10, 10, 4), dtype=np.uint8)])
