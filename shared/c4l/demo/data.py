"""Generate (once) and cache the demo's DriveSynth sets under the data dir."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from c4l.demo.profiles import DemoProfile
from c4l.ml.synth import RENDER_VERSION, write_dataset


@dataclass(frozen=True)
class DemoData:
    routine: Path           # clear scenes: the routine set
    pool: Path              # the mixed corner pool users upload
    external: dict[str, Path]  # per corner case, a fixed external test set
    # pool_per_round profiles: one fresh pool per round (scenario -> folder), used instead of `pool`
    round_pools: dict[str, Path] | None = None


def prepare_data(root: Path, profile: DemoProfile) -> DemoData:
    """Write the routine set, the corner pool and the external test sets, reusing any already written.

    Each set has its own seed, so the external test sets share no scene with the pool; DriveSynth writes
    atomically (temp dir + rename), so a folder that exists is complete.
    """
    root.mkdir(parents=True, exist_ok=True)
    seed = profile.seed

    def ensure(name: str, domain: str, n: int, set_seed: int, mix: dict[str, float] | None = None) -> Path:
        out = root / name
        if _render_version(out) != RENDER_VERSION:  # missing, or frames an older DriveSynth drew
            write_dataset(out, domain, n, set_seed, size=profile.size, mix=mix, overwrite=True)
        return out

    routine = ensure("routine", "clear", profile.n_routine, seed * 1000 + 1)
    pool = ensure("pool", "mixed", profile.n_pool, seed * 1000 + 2, dict(profile.pool_mix))
    external = {
        scenario: ensure(f"external_{scenario}", scenario, profile.n_external, seed * 1000 + 3 + i)
        for i, scenario in enumerate(profile.rounds)
    }
    round_pools = None
    if profile.pool_per_round:
        round_pools = {
            scenario: ensure(f"pool_{scenario}", "mixed", profile.n_pool, seed * 1000 + 50 + i, dict(profile.pool_mix))
            for i, scenario in enumerate(profile.rounds)
        }
    return DemoData(routine, pool, external, round_pools)


def _render_version(folder: Path) -> int | None:
    """The DriveSynth render version a written set was drawn with (1 before sets recorded it); None: no set."""
    try:
        info = json.loads((folder / "meta.json").read_text())["info"]
    except (OSError, ValueError, KeyError):
        return None
    return int(info.get("render_version", 1))
