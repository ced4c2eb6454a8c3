"""CLIP-style scoring of images against scenario prompts (E_VLM), and the offline demo VLM."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from c4l.ml.vlm.confidence import ScenarioEmbeddings, confidence, extract, prompt_ensemble
from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS, ScenarioPrompts

if TYPE_CHECKING:
    from c4l.ml.vlm.demo import DemoVlmReport, load_demo_vlm, train_demo_vlm
    from c4l.ml.vlm.scorer import DEFAULT_MODEL, DEFAULT_PRETRAINED, VlmScorer

# torch and open_clip load only when a scorer is asked for: prompts and stored-embedding scoring stay light
_LAZY = {
    "VlmScorer": "c4l.ml.vlm.scorer",
    "DEFAULT_MODEL": "c4l.ml.vlm.scorer",
    "DEFAULT_PRETRAINED": "c4l.ml.vlm.scorer",
    "DemoVlmReport": "c4l.ml.vlm.demo",
    "load_demo_vlm": "c4l.ml.vlm.demo",
    "train_demo_vlm": "c4l.ml.vlm.demo",
}


def __getattr__(name: str) -> Any:
    """Import the torch-backed names on first use (PEP 562)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BUILTIN_SCENARIOS",
    "DEFAULT_MODEL",
    "DEFAULT_PRETRAINED",
    "DemoVlmReport",
    "ScenarioEmbeddings",
    "ScenarioPrompts",
    "VlmScorer",
    "confidence",
    "extract",
    "load_demo_vlm",
    "prompt_ensemble",
    "train_demo_vlm",
]
