"""Datasets on disk: DIR/images/*.png, DIR/annotations.json (COCO) and DIR/meta.json, written atomically."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .captions import severity
from .generate import iter_samples
from .sample import SynthSample
from .spec import CATEGORIES, DEFAULT_SIZE, RENDER_VERSION, SynthInputError, check_request

FORMAT_VERSION = 1
# Sensor noise barely compresses: zlib level 1, Huffman-only coding after the AVG filter writes a frame in
# a third of the default's time, and smaller (measured at 320x192: 1.7 ms, 132 KiB vs 5.5 ms, 137 KiB).
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]
if hasattr(cv2, "IMWRITE_PNG_FILTER"):
    PNG_PARAMS += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_AVG]


def check_output(out_dir: Path, overwrite: bool) -> None:
    """Raise SynthInputError unless out_dir can be (re)created: absent or empty (or `overwrite`), writable."""
    if out_dir.exists() or out_dir.is_symlink():
        if not out_dir.is_dir():
            raise SynthInputError(f"output {out_dir} exists and is not a directory: choose another --out")
        if not overwrite and any(out_dir.iterdir()):
            raise SynthInputError(
                f"output directory {out_dir} is not empty: pass --overwrite or choose another --out"
            )
    ancestor = out_dir.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise SynthInputError(f"cannot create {out_dir}: {ancestor} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise SynthInputError(f"cannot write under {ancestor}: choose a writable --out")


def encode_png(image: np.ndarray) -> bytes:
    """Lossless PNG bytes of an RGB image; identical pixels give identical bytes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), PNG_PARAMS)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def coco_entries(sample: SynthSample, image_id: int, first_annotation_id: int) -> tuple[dict, list[dict]]:
    """COCO image record and annotations (bbox xywh of the visible extent, area = w * h, iscrowd 0).

    Each annotation also carries `visibility` (contrast and saturated fraction, see c4l.ml.synth.visibility),
    and a fog or glare image its `severity` (fog beta, glare lift: captions.severity of its meta); COCO
    readers ignore keys they do not know.
    """
    h, w = sample.image.shape[:2]
    image = {"id": image_id, "file_name": sample.file_name, "width": int(w), "height": int(h)}
    strength = severity(sample.domain, sample.meta)
    if strength is not None:
        image["severity"] = strength
    annotations = []
    seen = sample.visibility or [None] * len(sample.boxes)
    for k, (box, label, vis) in enumerate(zip(sample.boxes.tolist(), sample.labels.tolist(), seen, strict=True)):
        x0, y0, x1, y1 = (round(float(v), 2) for v in box)
        bw, bh = round(x1 - x0, 2), round(y1 - y0, 2)
        annotations.append(
            {
                "id": first_annotation_id + k,
                "image_id": image_id,
                "category_id": int(label),
                "bbox": [x0, y0, bw, bh],
                "area": round(bw * bh, 2),
                "iscrowd": 0,
                **({"visibility": vis} if vis is not None else {}),
            }
        )
    return image, annotations


def _dump(path: Path, obj: Any, indent: int | None) -> None:
    """JSON with a fixed key order and no timestamps, so the same dataset gives the same bytes."""
    path.write_text(
        json.dumps(obj, indent=indent, sort_keys=True, separators=(",", ":") if indent is None else None)
        + "\n"
    )


def _commit(tmp: Path, out_dir: Path) -> None:
    """Move the finished temp dir into place; an existing output is moved aside first and removed after."""
    if out_dir.exists():
        old = out_dir.parent / f".{out_dir.name}.{uuid.uuid4().hex[:8]}.old"
        os.rename(out_dir, old)
        try:
            os.rename(tmp, out_dir)
        except BaseException:
            os.rename(old, out_dir)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, out_dir)


def write_dataset(
    out_dir: Path,
    domain: str,
    n: int,
    seed: int,
    size: tuple[int, int] = DEFAULT_SIZE,
    mix: dict[str, float] | None = None,
    overwrite: bool = False,
) -> Path:
    """Generate and write a dataset into a temp dir beside out_dir, then rename it into place; return out_dir.

    Bad requests raise SynthInputError before anything is written; a failure midway leaves no trace.
    """
    out_dir = Path(out_dir).absolute()
    size, weights = check_request(domain, n, size, mix, seed)
    check_output(out_dir, overwrite)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".partial", dir=out_dir.parent))
    except OSError as exc:
        raise SynthInputError(f"cannot write under {out_dir.parent}: {exc.strerror}") from None
    try:
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; the dataset is meant to be shared
        (tmp / "images").mkdir()
        images, annotations, metas = [], [], []
        for i, sample in enumerate(iter_samples(domain, n, seed, size, mix)):
            (tmp / "images" / sample.file_name).write_bytes(encode_png(sample.image))
            image, anns = coco_entries(sample, i + 1, len(annotations) + 1)
            images.append(image)
            annotations.extend(anns)
            metas.append({"file_name": sample.file_name, "image_id": i + 1, **sample.meta})
        info = {
            "description": "DriveSynth synthetic street scenes",
            "version": FORMAT_VERSION,
            "render_version": RENDER_VERSION,
            "domain": domain,
            "seed": seed,
            "n": n,
            "size": list(size),
            "mix": weights,
        }
        _dump(
            tmp / "annotations.json",
            {"info": info, "images": images, "annotations": annotations, "categories": CATEGORIES},
            None,
        )
        _dump(tmp / "meta.json", {"info": info, "images": metas}, 1)
        _commit(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
