"""The benchmark's data per seed: routine (clear) splits, the mixed corner pool, fixed external test sets; cached."""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from c4l.ml.data import DetectionRecord
from c4l.ml.synth import CATEGORIES, RENDER_VERSION, generate
from c4l.ml.synth.captions import SEVERITY_MEASURE, severity
from c4l.paper.profiles import (
    EXTERNAL_SEED_OFFSET,
    POOL_SEED_OFFSET,
    ROUTINE_SEED_OFFSET,
    BenchProfile,
    digest,
)

# image ids are unique across all sets of one seed, so one COCO evaluation can never mix two images up
ID_BASE: dict[str, int] = {"routine": 0, "pool": 1_000_000, "external": 2_000_000}
EXTERNAL_ID_STRIDE = 1_000_000


@dataclass
class SynthSet:
    """Generated images held in memory: pixels (n, H, W, 3) uint8, xyxy boxes, labels 1..3, true domains, ids."""

    name: str
    images: np.ndarray
    boxes: list[np.ndarray]
    labels: list[np.ndarray]
    domains: list[str]
    ids: np.ndarray
    # per image: how strongly it shows its corner case (fog beta, glare lift; NaN for other domains)
    severity: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, indices: Sequence[int] | np.ndarray, name: str) -> SynthSet:
        """The images at `indices` (positions in this set), keeping their ids."""
        idx = np.asarray(indices, dtype=np.int64)
        return SynthSet(
            name=name, images=self.images[idx], boxes=[self.boxes[i] for i in idx],
            labels=[self.labels[i] for i in idx], domains=[self.domains[i] for i in idx], ids=self.ids[idx],
            severity=None if self.severity is None else self.severity[idx],
        )

    def severity_by_id(self) -> dict[int, float]:
        """Image id → severity for the images that have one (c4l.ml.strata)."""
        if self.severity is None:
            return {}
        return {int(i): float(v) for i, v in zip(self.ids, self.severity, strict=True) if np.isfinite(v)}

    def records(self, source: str = "corner") -> list[DetectionRecord]:
        """Detection records over the in-memory pixels (no copies)."""
        return [
            DetectionRecord(int(i), img, b, lab, source=source)
            for i, img, b, lab in zip(self.ids, self.images, self.boxes, self.labels, strict=True)
        ]

    def save(self, path: Path) -> None:
        """Write to one .npz (atomically: a killed run never leaves half a cache file)."""
        counts = np.asarray([len(b) for b in self.boxes], dtype=np.int64)
        payload = {
            "images": self.images, "ids": self.ids, "counts": counts,
            "boxes": np.concatenate(self.boxes) if len(self.boxes) else np.zeros((0, 4), np.float32),
            "labels": np.concatenate(self.labels) if len(self.labels) else np.zeros(0, np.int64),
            "domains": np.asarray(self.domains, dtype=str), "name": np.asarray(self.name),
            **({} if self.severity is None else {"severity": self.severity,
                                                 "severity_measure": np.asarray(SEVERITY_MEASURE)}),
        }
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".npz")
        os.close(fd)
        try:
            np.savez(tmp, **payload)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    @classmethod
    def load(cls, path: Path) -> SynthSet:
        """Inverse of `save`."""
        with np.load(path, allow_pickle=False) as data:
            offsets = np.concatenate([[0], np.cumsum(data["counts"])])
            boxes, labels = data["boxes"], data["labels"]
            return cls(
                name=str(data["name"]), images=data["images"], ids=data["ids"],
                boxes=[boxes[a:b] for a, b in zip(offsets[:-1], offsets[1:], strict=True)],
                labels=[labels[a:b] for a, b in zip(offsets[:-1], offsets[1:], strict=True)],
                domains=[str(d) for d in data["domains"]],
                # a severity measured another way (glare strength, before the glare lift) reads as none
                severity=data["severity"] if "severity_measure" in data.files
                and str(data["severity_measure"]) == SEVERITY_MEASURE else None,
            )


def ground_truth(sets: SynthSet | Sequence[DetectionRecord]) -> dict[str, Any]:
    """COCO ground truth (bbox xywh, area w·h) of a set or of records."""
    records = sets.records() if isinstance(sets, SynthSet) else sets
    images, annotations = [], []
    for record in records:
        images.append({"id": record.image_id})
        for box, label in zip(record.boxes, record.labels, strict=True):
            x0, y0, x1, y1 = (float(v) for v in box)
            annotations.append({
                "id": len(annotations) + 1, "image_id": record.image_id, "category_id": int(label),
                "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0), "iscrowd": 0,
            })
    return {"images": images, "annotations": annotations, "categories": [dict(c) for c in CATEGORIES]}


def _render(name: str, domain: str, n: int, seed: int, profile: BenchProfile, id_base: int) -> SynthSet:
    """Generate one set with DriveSynth."""
    mix = profile.pool_mix if domain == "mixed" else None
    samples = generate(domain, n, seed, size=profile.size, mix=mix)
    return SynthSet(
        name=name, images=np.stack([s.image for s in samples]),
        boxes=[np.asarray(s.boxes, np.float32).reshape(-1, 4) for s in samples],
        labels=[np.asarray(s.labels, np.int64).reshape(-1) for s in samples],
        domains=[s.domain for s in samples], ids=id_base + np.arange(n, dtype=np.int64),
        severity=np.asarray([_severity(s) for s in samples], dtype=np.float64),
    )


def _severity(sample: Any) -> float:
    value = severity(sample.domain, sample.meta)
    return math.nan if value is None else value


@dataclass
class SeedData:
    """One seed's sets: routine train/val/test (clear), the mixed pool, and one external test set per scenario."""

    routine_train: SynthSet
    routine_val: SynthSet
    routine_test: SynthSet
    pool: SynthSet
    external: dict[str, SynthSet]

    def describe(self) -> dict[str, Any]:
        """Sizes and domain counts, for results.json."""
        domains, counts = np.unique(self.pool.domains, return_counts=True)
        return {
            "routine": {"train": len(self.routine_train), "val": len(self.routine_val),
                        "test": len(self.routine_test)},
            "pool": {"n": len(self.pool), "domains": {str(d): int(c) for d, c in zip(domains, counts, strict=True)}},
            "external": {s: len(v) for s, v in self.external.items()},
        }


def data_key(profile: BenchProfile, seed: int) -> str:
    """Cache key of a seed's data: only the fields that change the pixels."""
    fields = ("size", "n_routine_train", "n_routine_val", "n_routine_test", "n_pool", "n_external",
              "rounds", "pool_mix")
    # DriveSynth's render version too: a cache of frames the generator no longer draws is rendered again
    return digest("data", seed, {k: getattr(profile, k) for k in fields}, RENDER_VERSION)


def seed_data(profile: BenchProfile, seed: int, cache_dir: Path) -> SeedData:
    """Generate (or read back) one seed's data; the routine set is split train/val/test by position."""
    folder = cache_dir / f"data-{data_key(profile, seed)}"
    names = ["routine_train", "routine_val", "routine_test", "pool", *(f"external_{s}" for s in profile.rounds)]
    sets = {n: SynthSet.load(folder / f"{n}.npz") for n in names} if all(
        (folder / f"{n}.npz").is_file() for n in names) else {}
    # a cache written before per-image severity (or its current measure) is rendered again: same pixels
    if not sets or any(v.severity is None for v in sets.values()):
        folder.mkdir(parents=True, exist_ok=True)
        routine = _render("routine", "clear", profile.n_routine, ROUTINE_SEED_OFFSET + seed, profile,
                          ID_BASE["routine"])
        # DriveSynth images are i.i.d. given the seed, so consecutive blocks are a random split
        a, b = profile.n_routine_train, profile.n_routine_train + profile.n_routine_val
        sets = {
            "routine_train": routine.subset(range(0, a), "routine_train"),
            "routine_val": routine.subset(range(a, b), "routine_val"),
            "routine_test": routine.subset(range(b, profile.n_routine), "routine_test"),
            "pool": _render("pool", "mixed", profile.n_pool, POOL_SEED_OFFSET + seed, profile, ID_BASE["pool"]),
        }
        for k, scenario in enumerate(profile.rounds):
            base = ID_BASE["external"] + k * EXTERNAL_ID_STRIDE
            sets[f"external_{scenario}"] = _render(
                f"external_{scenario}", scenario, profile.n_external, EXTERNAL_SEED_OFFSET + seed, profile, base
            )
        for n in names:
            sets[n].save(folder / f"{n}.npz")
    return SeedData(
        routine_train=sets["routine_train"], routine_val=sets["routine_val"], routine_test=sets["routine_test"],
        pool=sets["pool"], external={s: sets[f"external_{s}"] for s in profile.rounds},
    )
