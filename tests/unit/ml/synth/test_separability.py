"""The domains differ in simple image statistics, so a VLM has something to find."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from c4l.ml.synth import DOMAINS, generate

from .conftest import colour_histogram

pytestmark = pytest.mark.unit


def test_logistic_regression_on_colour_histograms_tells_the_six_domains_apart(domain_sets: dict) -> None:
    x = np.array([colour_histogram(s.image) for d in DOMAINS for s in domain_sets[d]])
    y = np.array([i for i, d in enumerate(DOMAINS) for _ in domain_sets[d]])
    held_out = [(colour_histogram(s.image), i) for i, d in enumerate(DOMAINS) for s in generate(d, 15, 202)]
    xt, yt = np.array([f for f, _ in held_out]), np.array([i for _, i in held_out])
    clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=3000)).fit(x, y)
    accuracy = float((clf.predict(xt) == yt).mean())
    assert accuracy >= 0.9, accuracy
