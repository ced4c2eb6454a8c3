"""Replay batches for the paper's G: every batch mixes core-set and corner samples at a fixed ratio."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
from torch.utils.data import Sampler


class ReplaySampler(Sampler[list[int]]):
    """Batch sampler over ``ConcatDataset([core, corner])``: indices ``[0, n_core)`` are core, then corner.

    Each batch holds ``core_per_batch`` core and ``corner_per_batch`` corner samples; by default the core
    share is ``n_core / (n_core + n_corner)``, rounded, with at least one of each when both exist. An epoch
    is ``ceil(n_corner / corner_per_batch)`` batches, so every corner sample is seen once per epoch; the last
    batch is topped up with corner samples from the next shuffle to keep its size and ratio. Core samples
    are drawn without replacement within an epoch (reshuffled when exhausted). The order depends only on
    ``(seed, epoch)``: call `set_epoch` before each epoch, as with DistributedSampler. With
    ``n_corner == 0`` an epoch is one pass over the core set.
    """

    def __init__(
        self,
        n_core: int,
        n_corner: int,
        batch_size: int,
        *,
        core_fraction: float | None = None,
        seed: int,
    ) -> None:
        if n_core < 0 or n_corner < 0:
            raise ValueError(f"dataset sizes must be >= 0, got n_core={n_core}, n_corner={n_corner}")
        if n_core + n_corner == 0:
            raise ValueError("both core and corner sets are empty: nothing to train on")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if core_fraction is not None and not 0.0 <= core_fraction <= 1.0:
            raise ValueError(f"core_fraction must be in [0, 1], got {core_fraction}")
        self.n_core = n_core
        self.n_corner = n_corner
        self.batch_size = batch_size
        self.core_fraction = core_fraction
        self.seed = seed
        self.epoch = 0
        self.core_per_batch = self._core_per_batch()
        self.corner_per_batch = batch_size - self.core_per_batch

    def _core_per_batch(self) -> int:
        """How many of a batch's slots go to the core set."""
        if self.n_core == 0:
            if self.core_fraction:
                raise ValueError(f"core_fraction={self.core_fraction} but the core set is empty")
            return 0
        if self.n_corner == 0:
            return self.batch_size
        fraction = self.core_fraction
        if fraction is None:
            fraction = self.n_core / (self.n_core + self.n_corner)
        if fraction == 0.0:
            return 0  # asked for no replay explicitly
        if fraction == 1.0:
            raise ValueError("core_fraction=1.0 leaves no room for corner samples; the epoch is undefined")
        if self.batch_size < 2:
            raise ValueError("batch_size must be >= 2 to put core and corner samples in every batch")
        return min(max(round(self.batch_size * fraction), 1), self.batch_size - 1)

    def set_epoch(self, epoch: int) -> None:
        """Select the shuffle of this epoch."""
        self.epoch = epoch

    def __len__(self) -> int:
        if self.corner_per_batch == 0:
            return math.ceil(self.n_core / self.batch_size)
        return math.ceil(self.n_corner / self.corner_per_batch)

    def __iter__(self) -> Iterator[list[int]]:
        rng = np.random.default_rng([self.seed, self.epoch])
        n_batches = len(self)
        n_core_draws = n_batches * self.core_per_batch
        if self.corner_per_batch == 0:
            n_core_draws = self.n_core  # a core-only epoch is one plain pass; its last batch may be short
        core = _draw(rng, self.n_core, n_core_draws)
        corner = _draw(rng, self.n_corner, n_batches * self.corner_per_batch) + self.n_core
        for b in range(n_batches):
            batch = core[b * self.core_per_batch : (b + 1) * self.core_per_batch].tolist()
            batch += corner[b * self.corner_per_batch : (b + 1) * self.corner_per_batch].tolist()
            yield batch

    def state_dict(self) -> dict[str, Any]:
        """JSON-able state: the sampler's order is a pure function of these."""
        return {
            "n_core": self.n_core, "n_corner": self.n_corner, "batch_size": self.batch_size,
            "core_fraction": self.core_fraction, "seed": self.seed, "epoch": self.epoch,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the epoch, refusing a state from differently sized data."""
        mine = self.state_dict()
        for key in ("n_core", "n_corner", "batch_size", "core_fraction", "seed"):
            if state.get(key) != mine[key]:
                raise ValueError(f"sampler state has {key}={state.get(key)!r}, this run has {mine[key]!r}")
        self.epoch = int(state["epoch"])


def _draw(rng: np.random.Generator, n: int, count: int) -> np.ndarray:
    """`count` indices from range(n): whole shuffles in a row, so no index repeats before all were drawn."""
    if n == 0 or count == 0:
        return np.empty(0, dtype=np.int64)
    shuffles = [rng.permutation(n) for _ in range(math.ceil(count / n))]
    return np.concatenate(shuffles)[:count].astype(np.int64)
