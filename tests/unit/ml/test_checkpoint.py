"""Checkpoints: exact round trips through safetensors + JSON, and nothing is ever unpickled."""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from safetensors import safe_open

from c4l.ml.checkpoint import (
    TRAIN_STATE_FILENAME,
    CheckpointError,
    load_train_state,
    load_weights,
    save_train_state,
    save_weights,
)
from c4l.ml.data import DetectionDataset, DetectionRecord
from c4l.ml.detectors import build_detector
from c4l.ml.engine import TrainConfig, TrainState, fit, seed_everything

pytestmark = pytest.mark.unit


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


def _records(n: int) -> list[DetectionRecord]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        image = rng.integers(0, 255, (64, 96, 3), dtype=np.uint8)
        out.append(DetectionRecord(i, image, np.array([[8.0, 8.0, 40.0, 30.0]]), np.array([1])))
    return out


@pytest.fixture(scope="module")
def trained_state() -> TrainState:
    """The TrainState after epoch 1 of 2, with an epoch-1 best kept separately by epoch 2."""
    seed_everything(0)
    model = build_detector("fcos_tiny", 2, min_size=64, max_size=96)
    states: list[TrainState] = []

    def keep(result: Any, state: TrainState) -> None:
        # clone: TrainState aliases the live tensors
        states.append(
            TrainState(
                **{
                    **state.__dict__,
                    "model_state": {k: v.clone() for k, v in state.model_state.items()},
                    "best_model_state": None
                    if state.best_model_state is None
                    else {k: v.clone() for k, v in state.best_model_state.items()},
                }
            )
        )

    metrics = iter([0.7, 0.2])
    data = DetectionDataset(_records(4))
    fit(
        model,
        data,
        data,
        None,
        TrainConfig(epochs=2, batch_size=2, seed=0),
        on_epoch_end=keep,
        val_metric=lambda preds: next(metrics),
    )
    return states[-1]


def _same(a: Any, b: Any) -> bool:
    """Deep equality where tensors must match exactly, dtype and values."""
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and _same(vars(a), vars(b))
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return (
            isinstance(a, torch.Tensor)
            and isinstance(b, torch.Tensor)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and torch.equal(a, b)
        )
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def test_weights_round_trip_exactly_with_metadata(tmp_path: Path) -> None:
    seed_everything(1)
    model = build_detector("fcos_tiny", 4)
    card = {
        "architecture": "fcos_tiny",
        "classes": ["vehicle", "pedestrian", "cyclist"],
        "metrics": {"AP": 0.5},
        "parent": None,
        "seed": 1,
    }
    path = save_weights(model.state_dict(), tmp_path / "model.safetensors", card)
    state, metadata = load_weights(path)
    assert metadata == card
    assert _same(state, dict(model.state_dict()))
    assert not list(tmp_path.glob(".*.tmp"))  # the temp file was renamed into place


def test_foreign_safetensors_files_give_their_raw_header(tmp_path: Path) -> None:
    from safetensors.torch import save_file

    save_file({"w": torch.ones(2)}, str(tmp_path / "hf.safetensors"), metadata={"format": "pt"})
    state, metadata = load_weights(tmp_path / "hf.safetensors")
    assert metadata == {"format": "pt"} and torch.equal(state["w"], torch.ones(2))


def test_train_state_round_trips_exactly(trained_state: TrainState, tmp_path: Path) -> None:
    assert trained_state.best_epoch == 1 and trained_state.best_model_state is not None
    assert trained_state.optimizer_state["state"]  # AdamW moments exist after a step
    path = save_train_state(trained_state, tmp_path)
    assert path == tmp_path / TRAIN_STATE_FILENAME
    loaded = load_train_state(tmp_path)
    for name in trained_state.__dataclass_fields__:
        assert _same(getattr(loaded, name), getattr(trained_state, name)), name
    # tuples (AdamW betas) come back as tuples, integer optimizer keys as integers
    assert loaded.optimizer_state["param_groups"][0]["betas"] == (0.9, 0.999)
    assert all(isinstance(k, int) for k in loaded.optimizer_state["state"])


def test_train_state_tensors_live_in_the_file_and_the_rest_in_its_json_header(
    trained_state: TrainState, tmp_path: Path
) -> None:
    path = save_train_state(trained_state, tmp_path / "epoch-0002.safetensors")
    with safe_open(str(path), framework="pt") as f:
        keys = set(f.keys())
        header = json.loads(f.metadata()["c4l_state"])
    assert "rng/torch" in keys and any(k.startswith("optimizer/state/") for k in keys)
    assert any(k.startswith("best/") for k in keys) and any(k.startswith("model/") for k in keys)
    assert header["epoch"] == 2 and header["config"]["epochs"] == 2
    assert len(header["rng"]["python"][1]) == 625 and len(header["rng"]["numpy"]["state"]["key"]) == 624


def test_loaded_state_restores_an_optimizer(trained_state: TrainState, tmp_path: Path) -> None:
    save_train_state(trained_state, tmp_path)
    model = build_detector("fcos_tiny", 2, min_size=64, max_size=96)
    model.load_state_dict(load_train_state(tmp_path).model_state)
    optimizer = torch.optim.AdamW(
        [
            {"params": [p for p in model.parameters() if p.ndim > 1]},
            {"params": [p for p in model.parameters() if p.ndim <= 1]},
        ]
    )
    optimizer.load_state_dict(load_train_state(tmp_path).optimizer_state)
    assert _same(optimizer.state_dict()["state"], trained_state.optimizer_state["state"])


class _Exploit:
    """A pickle payload that would leave a marker file behind if anything unpickled it."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return (os.system, (f"touch {self.marker}",))


@pytest.mark.parametrize("writer", ["pickle", "torch.save"])
def test_pickle_payloads_are_rejected_and_never_run(tmp_path: Path, writer: str) -> None:
    marker = tmp_path / "pwned"
    path = tmp_path / "model.safetensors"
    payload = {"weight": torch.ones(2), "x": _Exploit(marker)}
    if writer == "pickle":
        path.write_bytes(pickle.dumps(payload))
    else:
        torch.save(payload, path)
    for load in (load_weights, load_train_state):
        with pytest.raises(CheckpointError, match="not a safetensors file"):
            load(path)
    assert not marker.exists()


def test_corrupt_and_mismatched_files_are_clear_errors(trained_state: TrainState, tmp_path: Path) -> None:
    path = save_train_state(trained_state, tmp_path)
    with pytest.raises(CheckpointError, match="training state"):
        load_weights(path)
    weights = save_weights({"w": torch.ones(1)}, tmp_path / "w.safetensors", {})
    with pytest.raises(CheckpointError, match="not a training state"):
        load_train_state(weights)
    truncated = tmp_path / "cut.safetensors"
    truncated.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError):
        load_train_state(truncated)
    with pytest.raises(CheckpointError, match="cannot read"):
        load_weights(tmp_path / "missing.safetensors")


def test_equal_weights_give_equal_bytes(tmp_path) -> None:
    """safetensors writes its metadata map in hash order; we canonicalise it so sha256 means "same weights"."""
    import hashlib

    import torch

    from c4l.ml.checkpoint import save_weights

    state = {"a.weight": torch.arange(6.0).reshape(2, 3), "b.bias": torch.ones(3)}
    card = {f"key{i}": i for i in range(20)}
    digests = {hashlib.sha256(save_weights(state, tmp_path / f"w{i}.safetensors", card).read_bytes()).hexdigest()
               for i in range(5)}
    assert len(digests) == 1
