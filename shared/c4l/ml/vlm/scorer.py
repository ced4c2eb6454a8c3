"""open_clip wrapper: images and prompts to L2-normalised embeddings, and scenario confidences from them."""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from functools import cached_property
from pathlib import Path

import numpy as np
import open_clip
import torch
from PIL import Image
from safetensors import SafetensorError
from safetensors.torch import load_file

from c4l.ml.vlm.confidence import ScenarioEmbeddings, prompt_ensemble, score_scenario
from c4l.ml.vlm.prompts import ScenarioPrompts

DEFAULT_MODEL = "ViT-B-32"
DEFAULT_PRETRAINED = "laion2b_s34b_b79k"
ImageInput = Image.Image | np.ndarray


def default_threads() -> int:
    """Torch threads per scorer when none is given: the cores, capped at 4 (inference scales poorly past)."""
    return max(1, min(4, os.cpu_count() or 1))


@contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """Run a block with torch's intra-op thread count set to `threads`, restoring it after."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@contextmanager
def quiet_open_clip() -> Iterator[None]:
    """Silence open_clip's "initialized randomly" warning where weights are loaded right after creation."""
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        yield
    finally:
        logging.disable(previous)


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def load_safetensors_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """State dict from a .safetensors file; any other format is refused (we never unpickle user files)."""
    path = Path(path)
    if path.suffix != ".safetensors":
        raise ValueError(
            f"{path}: only .safetensors checkpoints are loaded (pickle-based .pt/.bin files can run code); "
            "convert with safetensors.torch.save_file(torch.load(f, weights_only=True), 'model.safetensors')"
        )
    try:
        state = load_file(str(path), device="cpu")
    except SafetensorError as exc:
        raise ValueError(f"{path}: not a valid safetensors file ({exc})") from exc
    # checkpoints saved from DistributedDataParallel carry a "module." prefix
    if state and all(k.startswith("module.") for k in state):
        state = {k.removeprefix("module."): v for k, v in state.items()}
    return state


def _to_pil(image: ImageInput) -> Image.Image:
    """PIL image from a PIL image or an (H, W, 3) / (H, W) uint8 array."""
    if isinstance(image, Image.Image):
        return image
    array = np.asarray(image)
    channels_ok = array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (1, 3))
    if array.dtype != np.uint8 or not channels_ok:
        raise ValueError(f"arrays must be (H, W, 3) or (H, W) uint8, got {array.shape} {array.dtype}")
    return Image.fromarray(array.squeeze(2) if array.ndim == 3 and array.shape[2] == 1 else array)


class VlmScorer:
    """An open_clip model with its eval transform and tokenizer, named by `vlm_id` in every stored score."""

    def __init__(
        self,
        model: torch.nn.Module,
        preprocess: Callable[[Image.Image], torch.Tensor],
        tokenizer: Callable[[Sequence[str]], torch.Tensor],
        *,
        vlm_id: str,
        threads: int | None = None,
    ) -> None:
        self.model = model.eval()
        self.preprocess = preprocess
        self.tokenizer = tokenizer
        self._vlm_id = vlm_id
        self.threads = threads or default_threads()
        self.device = next(model.parameters()).device

    @classmethod
    def from_pretrained(
        cls,
        model_name: str = DEFAULT_MODEL,
        pretrained: str | None = DEFAULT_PRETRAINED,
        *,
        threads: int | None = None,
        device: str = "cpu",
        cache_dir: str | None = None,
    ) -> VlmScorer:
        """Load by open_clip name + pretrained tag (downloads once); a file path goes to from_checkpoint."""
        if pretrained is None:
            return cls.random_init(model_name, threads=threads, device=device)
        if Path(pretrained).is_file():
            return cls.from_checkpoint(pretrained, model_name, threads=threads, device=device)
        with torch_threads(threads or default_threads()):
            model, _, preprocess = open_clip.create_model_and_transforms(
                model_name, pretrained=pretrained, device=device, cache_dir=cache_dir
            )
        return cls(
            model, preprocess, open_clip.get_tokenizer(model_name),
            vlm_id=f"open_clip/{model_name}/{pretrained}", threads=threads,
        )

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        model_name: str,
        *,
        threads: int | None = None,
        device: str = "cpu",
        image_resize_mode: str | None = None,
    ) -> VlmScorer:
        """Load a local .safetensors checkpoint into the open_clip architecture `model_name` (no pickle)."""
        state = load_safetensors_state_dict(path)
        with torch_threads(threads or default_threads()):
            # pretrained=None: build the architecture only; the weights come from our own safetensors read
            with quiet_open_clip():
                model, _, preprocess = open_clip.create_model_and_transforms(
                    model_name, pretrained=None, device=device, image_resize_mode=image_resize_mode
                )
        # some open_clip versions store logit_scale as a 0-d tensor, others as shape (1,)
        if "logit_scale" in state:
            state["logit_scale"] = state["logit_scale"].reshape(model.logit_scale.shape)
        model.load_state_dict(state, strict=True)
        return cls(
            model, preprocess, open_clip.get_tokenizer(model_name),
            vlm_id=f"open_clip/{model_name}/sha256:{file_sha256(path)}", threads=threads,
        )

    @classmethod
    def random_init(
        cls, model_name: str, *, seed: int = 0, threads: int | None = None, device: str = "cpu"
    ) -> VlmScorer:
        """Random-init architecture (pretrained=None) for tests and timing; seeded, so ids stay honest."""
        with torch_threads(threads or default_threads()), torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model, _, preprocess = open_clip.create_model_and_transforms(
                model_name, pretrained=None, device=device
            )
        return cls(
            model, preprocess, open_clip.get_tokenizer(model_name),
            vlm_id=f"open_clip/{model_name}/random-init:seed={seed}", threads=threads,
        )

    @property
    def vlm_id(self) -> str:
        """Which VLM produced a score: open_clip/<name>/<tag | sha256:<weights> | random-init:seed=N>."""
        return self._vlm_id

    @property
    def logit_scale(self) -> float:
        """The model's learned temperature exp(logit_scale), capped at 100 as in CLIP training."""
        return float(min(self.model.logit_scale.detach().exp().item(), 100.0))

    @cached_property
    def embed_dim(self) -> int:
        """Dimension d of the joint embedding space (measured on one prompt, so any open_clip tower works)."""
        return int(self.encode_texts(["a photo"]).shape[1])

    def preprocess_images(self, images: Sequence[ImageInput]) -> torch.Tensor:
        """Stack open_clip's eval transform over images into an (n, 3, H, W) float tensor."""
        return torch.stack([self.preprocess(_to_pil(img)) for img in images]).to(self.device)

    def encode_pixels(self, pixels: torch.Tensor) -> np.ndarray:
        """Image embeddings of already preprocessed pixels, L2-normalised, as float16 (n, d)."""
        with torch_threads(self.threads), torch.inference_mode():
            features = self.model.encode_image(pixels, normalize=True)
        return features.float().cpu().numpy().astype(np.float16)

    def encode_images(self, images: Sequence[ImageInput], batch_size: int = 32) -> np.ndarray:
        """Image embeddings v, L2-normalised, float16 (n, d): the form stored once per image."""
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        chunks = [
            self.encode_pixels(self.preprocess_images(images[i : i + batch_size]))
            for i in range(0, len(images), batch_size)
        ]
        if not chunks:
            return np.zeros((0, self.embed_dim), dtype=np.float16)
        return np.concatenate(chunks)

    def encode_texts(self, prompts: Sequence[str]) -> np.ndarray:
        """One L2-normalised text embedding per prompt, float32 (k, d)."""
        if len(prompts) == 0:
            raise ValueError("encode_texts needs at least one prompt")
        tokens = self.tokenizer(list(prompts)).to(self.device)
        with torch_threads(self.threads), torch.inference_mode():
            features = self.model.encode_text(tokens, normalize=True)
        return features.float().cpu().numpy()

    def encode_prompts(self, prompts: Sequence[str]) -> np.ndarray:
        """Prompt ensemble t = normalise(mean of normalised prompt embeddings), float32 (d,)."""
        return prompt_ensemble(self.encode_texts(prompts))

    def scenario_embeddings(self, scenario: ScenarioPrompts) -> ScenarioEmbeddings:
        """t_s as the ensemble of the positive prompts, and one embedding t_ni per neutral prompt."""
        return ScenarioEmbeddings(
            positive=self.encode_prompts(scenario.positive), neutrals=self.encode_texts(scenario.neutral)
        )

    def score_embeddings(self, image_embeddings: np.ndarray, scenario: ScenarioPrompts) -> np.ndarray:
        """C_s for stored image embeddings (no image encoder run)."""
        return score_scenario(image_embeddings, self.scenario_embeddings(scenario), self.logit_scale)

    def score(
        self, images: Sequence[ImageInput], scenario: ScenarioPrompts, batch_size: int = 32
    ) -> np.ndarray:
        """C_s from pixels, through the same float16 embeddings that are stored."""
        return self.score_embeddings(self.encode_images(images, batch_size=batch_size), scenario)
