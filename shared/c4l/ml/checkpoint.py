"""Checkpoints as safetensors: tensors in the file, everything else JSON in its header. Nothing is unpickled.

A weights file holds ``name -> tensor`` plus a JSON metadata dict (the model card). A training-state
file holds ``model/*``, ``best/*``, ``optimizer/state/<param>/<key>`` and ``rng/*`` tensors; optimizer
param groups, scheduler, sampler, RNG and loop counters go to the header as JSON. Writes are atomic
(temp file + rename), so a worker killed mid-write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from c4l.ml.engine import RngState, StateDict, TrainState

WEIGHTS_FORMAT = "c4l.weights/1"
TRAIN_STATE_FORMAT = "c4l.train_state/1"
TRAIN_STATE_FILENAME = "train_state.safetensors"
# safetensors refuses headers above 100 MB; checking first gives a clear error for non-safetensors files
_MAX_HEADER_BYTES = 100_000_000


class CheckpointError(ValueError):
    """A file that is not a checkpoint of the expected kind (wrong format, corrupt, or not safetensors)."""


def save_weights(model_state: StateDict, path: str | os.PathLike[str], metadata: dict[str, Any]) -> Path:
    """Write model weights and a JSON-able metadata dict (e.g. the model card) to one safetensors file."""
    header = {"format": "pt", "c4l_format": WEIGHTS_FORMAT, "c4l_metadata": _dumps(metadata)}
    return _write(Path(path), {k: _portable(v) for k, v in model_state.items()}, header)


def load_weights(path: str | os.PathLike[str]) -> tuple[StateDict, dict[str, Any]]:
    """Read weights and metadata written by `save_weights`; a foreign safetensors file gives its header."""
    tensors, header = _read(Path(path))
    kind = header.get("c4l_format")
    if kind == TRAIN_STATE_FORMAT:
        raise CheckpointError(f"{path} is a training state; read it with load_train_state")
    if kind is None:
        return tensors, dict(header)
    if kind != WEIGHTS_FORMAT:
        raise CheckpointError(f"{path} has unsupported format {kind!r}")
    return tensors, _loads(header["c4l_metadata"])


def train_state_path(dir_or_path: str | os.PathLike[str]) -> Path:
    """The training-state file: the path itself if it names a .safetensors file, else dir/default name."""
    path = Path(dir_or_path)
    return path if path.suffix == ".safetensors" else path / TRAIN_STATE_FILENAME


def save_train_state(state: TrainState, dir_or_path: str | os.PathLike[str]) -> Path:
    """Write a resumable training state to one safetensors file; returns its path."""
    tensors: dict[str, torch.Tensor] = {}
    tensors.update({f"model/{k}": _portable(v) for k, v in state.model_state.items()})
    if state.best_model_state is not None:
        tensors.update({f"best/{k}": _portable(v) for k, v in state.best_model_state.items()})
    optimizer_json: dict[str, Any] = {"param_groups": state.optimizer_state["param_groups"], "state": {}}
    for param_id, param_state in state.optimizer_state["state"].items():
        plain = {}
        for key, value in param_state.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optimizer/state/{param_id}/{key}"] = _portable(value)
            else:
                plain[key] = value
        optimizer_json["state"][str(param_id)] = plain
    tensors["rng/torch"] = _portable(state.rng.torch)
    for i, cuda_state in enumerate(state.rng.cuda):
        tensors[f"rng/cuda/{i}"] = _portable(cuda_state)
    body = {
        "epoch": state.epoch, "global_step": state.global_step, "optimizer": optimizer_json,
        "scheduler": state.scheduler_state, "sampler": state.sampler_state, "config": state.config,
        "rng": {"numpy": state.rng.numpy, "python": state.rng.python, "cuda_devices": len(state.rng.cuda)},
        "best_metric": state.best_metric, "best_epoch": state.best_epoch,
        "has_best_model_state": state.best_model_state is not None, "history": state.history,
    }
    header = {"format": "pt", "c4l_format": TRAIN_STATE_FORMAT, "c4l_state": _dumps(body)}
    return _write(train_state_path(dir_or_path), tensors, header)


def load_train_state(dir_or_path: str | os.PathLike[str]) -> TrainState:
    """Read a training state written by `save_train_state` (tensors on CPU)."""
    path = train_state_path(dir_or_path)
    tensors, header = _read(path)
    if header.get("c4l_format") != TRAIN_STATE_FORMAT:
        raise CheckpointError(f"{path} is not a training state (format {header.get('c4l_format')!r})")
    body = _loads(header["c4l_state"])

    def section(prefix: str) -> StateDict:
        return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}

    optimizer_state: dict[str, Any] = {"param_groups": body["optimizer"]["param_groups"], "state": {}}
    for param_id, plain in body["optimizer"]["state"].items():
        optimizer_state["state"][int(param_id)] = dict(plain)
    for key, value in section("optimizer/state/").items():
        param_id, name = key.split("/", 1)
        optimizer_state["state"].setdefault(int(param_id), {})[name] = value
    # Optimizer.load_state_dict maps state to params by position in this order
    optimizer_state["state"] = dict(sorted(optimizer_state["state"].items()))
    rng = RngState(
        torch=tensors["rng/torch"],
        cuda=[tensors[f"rng/cuda/{i}"] for i in range(body["rng"]["cuda_devices"])],
        numpy=body["rng"]["numpy"],
        python=body["rng"]["python"],
    )
    return TrainState(
        epoch=body["epoch"], global_step=body["global_step"], model_state=section("model/"),
        optimizer_state=optimizer_state, scheduler_state=body["scheduler"], rng=rng,
        sampler_state=body["sampler"], config=body["config"], best_metric=body["best_metric"],
        best_epoch=body["best_epoch"], history=body["history"],
        best_model_state=section("best/") if body["has_best_model_state"] else None,
    )


def _portable(tensor: torch.Tensor) -> torch.Tensor:
    """A CPU, contiguous, detached tensor, as safetensors stores them."""
    return tensor.detach().cpu().contiguous()


def _write(path: Path, tensors: dict[str, torch.Tensor], header: dict[str, str]) -> Path:
    """Write atomically: a reader sees the old file or the whole new one, never half of it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    save_file(tensors, str(tmp), metadata=header)
    _canonicalise_header(tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def _canonicalise_header(path: Path) -> None:
    """Sort the safetensors `__metadata__` keys in place, so equal weights give equal bytes (and sha256).

    safetensors writes that map from a Rust HashMap, whose order changes from process to process. The header
    keeps its length (padded with spaces, as the format allows), so no tensor offset moves.
    """
    data = path.read_bytes()
    (length,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + length])
    if isinstance(header.get("__metadata__"), dict):
        header["__metadata__"] = dict(sorted(header["__metadata__"].items()))
    text = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode()
    if len(text) > length:
        return  # cannot happen: sorting keys never lengthens the JSON
    path.write_bytes(data[:8] + text + b" " * (length - len(text)) + data[8 + length :])


def _read(path: Path) -> tuple[StateDict, dict[str, str]]:
    """All tensors (on CPU) and the header metadata of a safetensors file; anything else: CheckpointError."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            prefix = f.read(9)
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc}") from exc
    # safetensors = u64 little-endian header length, JSON header ("{"), raw bytes; pickle or zip fails here
    if len(prefix) < 9 or prefix[8:9] != b"{":
        raise CheckpointError(f"{path} is not a safetensors file")
    (header_len,) = struct.unpack("<Q", prefix[:8])
    if header_len > min(_MAX_HEADER_BYTES, size - 8):
        raise CheckpointError(f"{path} is not a safetensors file (header length {header_len})")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            metadata = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # safetensors raises its own error types for corrupt headers and data
        raise CheckpointError(f"{path} is not a valid safetensors file: {exc}") from exc
    return tensors, metadata


def _dumps(obj: Any) -> str:
    """JSON with tuples kept as tuples (optimizer betas), so a round trip gives back equal objects."""
    return json.dumps(_encode(obj), allow_nan=True)


def _loads(text: str) -> Any:
    """Inverse of `_dumps`."""
    return _decode(json.loads(text))


def _encode(obj: Any) -> Any:
    """Mark tuples; refuse tensors, which belong in the tensor part of the file."""
    if isinstance(obj, tuple):
        return {"__tuple__": [_encode(v) for v in obj]}
    if isinstance(obj, list):
        return [_encode(v) for v in obj]
    if isinstance(obj, dict):
        if not all(isinstance(k, str) for k in obj):
            raise TypeError(f"checkpoint JSON needs string keys, got {sorted(map(repr, obj))[:3]}")
        return {k: _encode(v) for k, v in obj.items()}
    if isinstance(obj, torch.Tensor):
        raise TypeError("a tensor reached the JSON part of a checkpoint")
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, str | int | float | bool):
        return obj
    raise TypeError(f"cannot store {type(obj).__name__} in checkpoint JSON")


def _decode(obj: Any) -> Any:
    """Undo `_encode`."""
    if isinstance(obj, dict):
        if set(obj) == {"__tuple__"}:
            return tuple(_decode(v) for v in obj["__tuple__"])
        return {k: _decode(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_decode(v) for v in obj]
    return obj


__all__ = [
    "CheckpointError",
    "TRAIN_STATE_FILENAME",
    "load_train_state",
    "load_weights",
    "save_train_state",
    "save_weights",
    "train_state_path",
]
