"""COCO bbox evaluation end to end: faster-coco-eval (raw and via c4l's coco_metrics) against pycocotools.

    .venv/bin/python bench/bench_coco.py                 # 5,000 images, 500,000 detections
    .venv/bin/python bench/bench_coco.py --images 500    # 50,000 detections

Each timing covers building the GT index, loadRes, evaluate, accumulate and summarize; input copies are made
outside the timers (loadRes annotates its input in place). The 12 stats must agree to 1e-12 (summation order
can differ in the last bit).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import time
from collections.abc import Callable
from importlib.metadata import version
from typing import Any

import numpy as np
from faster_coco_eval import COCO as FastCOCO
from faster_coco_eval import COCOeval_faster
from pycocotools.coco import COCO as RefCOCO
from pycocotools.cocoeval import COCOeval as RefCOCOeval

from c4l.ml.metrics import STAT_KEYS, coco_metrics


def generate(n_images: int, dets_per_image: int, n_categories: int, seed: int) -> tuple[dict, list[dict]]:
    """COCO-like data: ~7 GT boxes per image (COCO val's mean); detections: jittered GT, false positives."""
    rng = np.random.default_rng(seed)
    images = [{"id": i + 1, "width": 640, "height": 480} for i in range(n_images)]
    categories = [{"id": c + 1, "name": f"class{c}"} for c in range(n_categories)]
    annotations: list[dict] = []
    detections: list[dict] = []
    for img in images:
        n_gt = int(rng.poisson(7))
        wh = np.exp(rng.uniform(np.log(6), np.log(320), size=(n_gt, 2)))
        xy = rng.uniform(0, 1, size=(n_gt, 2)) * (np.array([640, 480]) - wh)
        cats = rng.integers(1, n_categories + 1, size=n_gt)
        crowd = rng.random(n_gt) < 0.01
        for (x, y), (w, h), c, z in zip(xy, wh, cats, crowd, strict=True):
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": img["id"],
                    "category_id": int(c),
                    "bbox": [float(x), float(y), float(w), float(h)],
                    "area": float(w * h),
                    "iscrowd": int(z),
                }
            )
        # half the detections sit near GT boxes (true positives and duplicates), half are random
        n_near = dets_per_image // 2 if n_gt else 0
        src = rng.integers(0, max(n_gt, 1), size=n_near)
        near_wh = wh[src] * np.exp(rng.normal(0, 0.15, size=(n_near, 2))) if n_gt else np.zeros((0, 2))
        near_xy = xy[src] + rng.normal(0, 0.1, size=(n_near, 2)) * wh[src] if n_gt else np.zeros((0, 2))
        near_cat = np.where(rng.random(n_near) < 0.8, cats[src], rng.integers(1, n_categories + 1, n_near))
        n_far = dets_per_image - n_near
        far_wh = np.exp(rng.uniform(np.log(6), np.log(320), size=(n_far, 2)))
        far_xy = rng.uniform(0, 1, size=(n_far, 2)) * (np.array([640, 480]) - far_wh)
        far_cat = rng.integers(1, n_categories + 1, size=n_far)
        boxes = np.concatenate([np.hstack([near_xy, near_wh]), np.hstack([far_xy, far_wh])])
        scores = rng.random(dets_per_image)
        labels = np.concatenate([near_cat, far_cat])
        for box, c, s in zip(boxes.tolist(), labels.tolist(), scores.tolist(), strict=True):
            detections.append({"image_id": img["id"], "category_id": int(c), "bbox": box, "score": s})
    return {"images": images, "annotations": annotations, "categories": categories}, detections


def fresh(gt: dict, detections: list[dict]) -> tuple[dict, list[dict]]:
    """Copies deep enough for loadRes and COCOeval, which write into annotation dicts."""
    gt_copy = {key: [dict(x) for x in value] for key, value in gt.items()}
    return gt_copy, [{**d, "bbox": list(d["bbox"])} for d in detections]


def run_pycocotools_api(coco_cls: Any, eval_cls: Any, gt: dict, detections: list[dict]) -> list[float]:
    """The classic pipeline: index GT, loadRes, evaluate, accumulate, summarize; stdout swallowed."""
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = coco_cls()
        coco_gt.dataset = gt
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(detections)
        evaluator = eval_cls(coco_gt, coco_dt, "bbox")
        evaluator.evaluate()
        evaluator.accumulate()
        evaluator.summarize()
    return [float(s) for s in evaluator.stats]


def stat_list(result: dict[str, float]) -> list[float]:
    return [result[key] for key in STAT_KEYS]


def timed(fn: Callable[[], list[float]]) -> tuple[float, list[float]]:
    start = time.perf_counter()
    stats = fn()
    return time.perf_counter() - start, stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=5000)
    parser.add_argument("--dets-per-image", type=int, default=100)
    parser.add_argument("--categories", type=int, default=80)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    gt, dets = generate(args.images, args.dets_per_image, args.categories, args.seed)
    print(
        f"{len(gt['images'])} images, {len(gt['annotations'])} GT boxes, {len(dets)} detections, "
        f"{args.categories} categories; pycocotools {version('pycocotools')}, "
        f"faster-coco-eval {version('faster-coco-eval')}, cpus {os.cpu_count()}"
    )

    g, d = fresh(gt, dets)
    t_fast, s_fast = timed(lambda: run_pycocotools_api(FastCOCO, COCOeval_faster, g, d))
    print(f"faster-coco-eval      {t_fast:8.2f} s")
    g, d = fresh(gt, dets)
    t_ours, s_ours = timed(lambda: stat_list(coco_metrics(g, d, per_class=False)))
    print(f"c4l coco_metrics      {t_ours:8.2f} s   (validation + faster-coco-eval)")
    g, d = fresh(gt, dets)
    t_ref, s_ref = timed(lambda: run_pycocotools_api(RefCOCO, RefCOCOeval, g, d))
    print(f"pycocotools           {t_ref:8.2f} s")

    diff_fast = max(abs(a - b) for a, b in zip(s_fast, s_ref, strict=True))
    diff_ours = max(abs(a - b) for a, b in zip(s_ours, s_ref, strict=True))
    print(f"speed-up faster-coco-eval / pycocotools: {t_ref / t_fast:6.2f}x   (target >= 5x)")
    print(f"speed-up c4l coco_metrics / pycocotools: {t_ref / t_ours:6.2f}x")
    print(f"max |stat difference| vs pycocotools: faster-coco-eval {diff_fast:.3g}, c4l {diff_ours:.3g}")
    within = max(diff_fast, diff_ours) <= 1e-12
    print(f"12 stats equal to 1e-12: {within}   bit-identical: {s_fast == s_ref == s_ours}")
    for key, value in zip(STAT_KEYS, s_ref, strict=True):
        print(f"  {key:10s} {value:.6f}")


if __name__ == "__main__":
    main()
