"""The demo VLM's recipe: its open_clip architecture, training defaults and file layout (no torch import)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

DEMO_MODEL_NAME = "c4l-demo-vit-v1"
# Sized for a 2-core CPU: 16 px patches on a 64x96 frame (24 tokens; DriveSynth's 5:3 frame loses only a
# thin strip to the centre crop), width 128 / head_width 32 = 4 heads. Fog and glare are global appearance,
# so coarse patches lose little. The captions are templated, so a 2-layer, 64-wide text tower is enough;
# a 3-layer 128-wide one cost twice the time and extracted no better (docs/vlm.md).
DEMO_MODEL_CFG: dict[str, Any] = {
    "embed_dim": 128,
    "vision_cfg": {"image_size": [64, 96], "layers": 4, "width": 128, "head_width": 32, "patch_size": 16},
    "text_cfg": {"context_length": 32, "vocab_size": 49408, "width": 64, "heads": 2, "layers": 2},
}
WEIGHTS_FILE = "model.safetensors"
CARD_FILE = "card.json"
CARD_FORMAT = "c4l-demo-vlm/1"
# The training recipe's version, written into every card: `c4l demo` and `c4l bench paper` retrain a cached
# demo VLM of an older recipe (its scores would not be this recipe's). 1: ClipLoss on degree captions and a
# calibrated logit scale; 2: plus the graded C_s loss (c4l.ml.vlm.graded); 3: plus its pairwise severity
# ranking term; 4: the same training, its logit scale calibrated on each scenario's own held-out frames only
# (c4l.ml.vlm.graded.CALIBRATION_ROWS). A card without one is recipe 1.
DEMO_RECIPE = 4
TARGET_SCENARIOS = ("fog", "light_pollution")
# What `c4l demo` and `c4l bench paper` train and docs/vlm.md measures (degree captions, the graded C_s loss
# with its ranking term, the logit scale calibrated on each scenario's own held-out frames: fog P 0.98 / R 0.90,
# light pollution P 0.97 / R 0.91 on 600 fresh images, Spearman with severity 0.80 / 0.77, 15% / 6% of the
# extracted above 0.95; the mean of five trainings, bench/vlm_confidence.py).
DEFAULT_N_IMAGES = 900
DEFAULT_EPOCHS = 12
DEFAULT_EVAL_N = 600
# held-out frames the logit scale is calibrated on (temperature scaling, docs/vlm.md)
DEFAULT_CALIBRATION_N = 300



def demo_vlm_dir(data_dir: str | Path) -> Path:
    """Where the demo VLM is cached: <data_dir>/models/demo-vlm/."""
    return Path(data_dir) / "models" / "demo-vlm"
