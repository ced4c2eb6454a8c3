"""Small DriveSynth sets shared by the synth tests (generated once per session; the machine is small)."""

from __future__ import annotations

import numpy as np
import pytest

from c4l.ml.synth import DOMAINS, SynthSample, generate


def colour_histogram(image: np.ndarray) -> np.ndarray:
    """Per-channel 16-bin histograms plus a joint 4x4x4 RGB histogram, each normalised to sum 1."""
    n = image.shape[0] * image.shape[1]
    per_channel = [np.bincount(image[..., c].ravel() >> 4, minlength=16) / n for c in range(3)]
    q = (image >> 6).astype(np.int32)
    joint = np.bincount(((q[..., 0] * 4 + q[..., 1]) * 4 + q[..., 2]).ravel(), minlength=64) / n
    return np.concatenate([*per_channel, joint])


@pytest.fixture(scope="session")
def domain_sets() -> dict[str, list[SynthSample]]:
    """24 images of every domain (seed 101), reused by the statistics tests."""
    return {d: generate(d, 24, 101) for d in DOMAINS}
