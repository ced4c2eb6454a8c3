"""Pick the VLM a deployment asked for: the cached demo model, an open_clip name + tag, or a checkpoint."""

from __future__ import annotations

from pathlib import Path

from c4l.ml.vlm.recipe import CARD_FILE, demo_vlm_dir
from c4l.ml.vlm.scorer import VlmScorer

DEMO_SPEC = "demo"
OPENCLIP_PREFIX = "openclip:"


def load_vlm(spec: str, *, data_dir: str | Path, threads: int | None = None) -> VlmScorer:
    """Scorer for a settings string: "demo", "openclip:<model>:<pretrained tag>" or "<weights>.safetensors".

    "demo" needs `c4l vlm train-demo` to have run; "openclip:ViT-B-32:laion2b_s34b_b79k" downloads once.
    A checkpoint path needs its architecture: "openclip:<model>:/path/to/weights.safetensors".
    """
    if spec == DEMO_SPEC:
        from c4l.ml.vlm.demo import load_demo_vlm

        directory = demo_vlm_dir(data_dir)
        if not (directory / CARD_FILE).is_file():
            raise FileNotFoundError(f"no demo VLM in {directory}; run `c4l vlm train-demo` first")
        return load_demo_vlm(directory, threads=threads)
    if spec.startswith(OPENCLIP_PREFIX):
        model_name, sep, pretrained = spec.removeprefix(OPENCLIP_PREFIX).partition(":")
        if not model_name or not sep or not pretrained:
            raise ValueError(f"VLM spec {spec!r} must look like openclip:<model>:<pretrained tag or file>")
        return VlmScorer.from_pretrained(model_name, pretrained, threads=threads)
    if spec.endswith(".safetensors"):
        from c4l.ml.vlm.demo import load_demo_vlm

        # a bare checkpoint must carry a demo-style card next to it that names its architecture
        return load_demo_vlm(Path(spec), threads=threads)
    raise ValueError(f"unknown VLM spec {spec!r}: use demo, openclip:<model>:<tag> or a .safetensors path")
