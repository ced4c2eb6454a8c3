"""Clean rendering of a scene: albedo, depth, materials, instance ids, lamps (no lighting yet)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from . import materials as mat
from .buildings import SKY_DEPTH, draw_buildings
from .ground import draw_ground, ground_quads
from .optics import rgb3
from .scene import Camera, Scene
from .spec import CATEGORY_ID
from .sprites import (
    SHIFT,
    Lamp,
    Pen,
    draw_object,
    draw_pole,
    draw_sign,
    draw_tree,
    pole_extent,
    sign_extent,
    tree_extent,
)

Z_BIAS = 0.3  # a sprite wins ties with the ground under its own feet
MIN_VISIBLE = 0.3  # objects with less of their silhouette on screen and unoccluded are not labelled
MIN_BOX_SIDE = 2.0  # px; a visible sliver thinner than this is not labelled either


@dataclass(frozen=True)
class Light:
    """A light source placed in the frame: world position (m), pixel position, radius (px), visibility."""

    kind: str
    x: float
    y: float
    z: float
    u: float
    v: float
    radius: float
    visible: bool


@dataclass
class Raster:
    """Domain-independent buffers of one scene; domains turn these into an image."""

    albedo: np.ndarray  # (H, W, 3) float32 reflectance under daylight
    zbuf: np.ndarray  # (H, W) float32 forward depth (m)
    depth: np.ndarray  # (H, W) float32 distance along the viewing ray (m); SKY_DEPTH for sky
    material: np.ndarray  # (H, W) uint8 materials.* codes
    instances: np.ndarray  # (H, W) int16: i + 1 for labelled object i (order of `boxes`), 0 elsewhere
    shadow: np.ndarray  # (H, W) float32 in [0, 1]: contact shadows under road users
    lights: list[Light]
    boxes: np.ndarray  # (n, 4) float32 xyxy visible extent of the labelled objects
    labels: np.ndarray  # (n,) int64 category ids
    kept: np.ndarray  # (n,) int64 index into scene.objects of each labelled object
    visible: np.ndarray  # (len(scene.objects),) float32 visible fraction of every object


@dataclass
class _Buffers:
    albedo: np.ndarray
    zbuf: np.ndarray
    material: np.ndarray
    instances: np.ndarray  # uint8 while drawing: at most MAX_OBJECTS road users


def _place(
    buf: _Buffers,
    cam: Camera,
    x_left: float,
    z: float,
    size: tuple[float, float],
    draw: Callable[[Pen, object], list[Lamp]],
    item: object,
    instance: int,
    mirror: bool = False,
) -> tuple[list[tuple[Lamp, float, float]], int, tuple[int, int, int, int]]:
    """Draw a billboard sprite at depth z and z-test it in; return lamps (with x, z), area, clipped ROI."""
    height, width = buf.zbuf.shape
    s = cam.focal / z
    u_left, v_base = float(cam.u(x_left, z)), float(cam.v(0.0, z))
    u0 = math.floor(u_left) - 1
    v0 = math.floor(v_base - size[1] * s) - 1
    cw, ch = math.ceil(size[0] * s) + 3, math.ceil(size[1] * s) + 3
    x0, y0, x1, y1 = max(u0, 0), max(v0, 0), min(u0 + cw, width), min(v0 + ch, height)
    if x0 >= x1 or y0 >= y1:
        return [], 1, (0, 0, 0, 0)
    canvas = np.full((ch, cw, 4), mat.EMPTY, np.float32)
    lamps = draw(Pen(canvas, s, u_left - u0, v_base - v0, size[0], mirror), item)
    drawn = canvas[..., 3] >= 0
    area = int(np.count_nonzero(drawn))
    c = canvas[y0 - v0 : y1 - v0, x0 - u0 : x1 - u0]
    zr = buf.zbuf[y0:y1, x0:x1]
    m = drawn[y0 - v0 : y1 - v0, x0 - u0 : x1 - u0] & (zr > z - Z_BIAS)
    cv2.copyTo(c[..., :3], m.view(np.uint8), buf.albedo[y0:y1, x0:x1])
    np.copyto(zr, z, where=m)
    np.copyto(buf.material[y0:y1, x0:x1], c[..., 3], casting="unsafe", where=m)
    np.copyto(buf.instances[y0:y1, x0:x1], instance, casting="unsafe", where=m)
    return [(lamp, x_left + lamp.x, z - 0.05) for lamp in lamps], max(area, 1), (x0, y0, x1, y1)


def _shadow_quads(scene: Scene) -> list[np.ndarray]:
    """Ground footprints (slightly enlarged) under every road user."""
    cam = scene.camera
    if not scene.objects:
        return []
    x = np.array([o.x for o in scene.objects])
    half = np.array([0.5 * o.width + 0.15 for o in scene.objects])
    z = np.array([o.z for o in scene.objects])
    length = np.array([o.length for o in scene.objects])
    return ground_quads(cam, x - half, x + half, np.maximum(z - 0.15, 0.5), z + length)


def _visible_boxes(
    buf: _Buffers, scene: Scene, areas: list[int], rois: list[tuple[int, int, int, int]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Visible-extent boxes of the objects passing the visibility rules; every object's visible fraction."""
    boxes, labels, kept = [], [], []
    visible = np.zeros(len(scene.objects), np.float32)
    for i, (o, area, (x0, y0, x1, y1)) in enumerate(zip(scene.objects, areas, rois, strict=True)):
        if x1 <= x0:
            continue
        ys, xs = np.nonzero(buf.instances[y0:y1, x0:x1] == i + 1)
        visible[i] = len(xs) / area
        if visible[i] < MIN_VISIBLE:
            continue
        box = (x0 + xs.min(), y0 + ys.min(), x0 + xs.max() + 1, y0 + ys.max() + 1)
        if box[2] - box[0] < MIN_BOX_SIDE or box[3] - box[1] < MIN_BOX_SIDE:
            continue
        boxes.append(box)
        labels.append(CATEGORY_ID[o.category])
        kept.append(i)
    return (
        np.asarray(boxes, np.float32).reshape(-1, 4),
        np.asarray(labels, np.int64),
        np.asarray(kept, np.int64),
        visible,
    )


def rasterize(scene: Scene) -> Raster:
    """Render the scene's geometry: albedo, depth, materials, visible-extent boxes, lamps and windows."""
    cam = scene.camera
    w, h = cam.width, cam.height
    rows = np.arange(h, dtype=np.float32) + 0.5 - cam.horizon
    ground_z = np.where(rows > 0, cam.focal * cam.mount / np.maximum(rows, 1e-3), SKY_DEPTH)
    ground_z = np.minimum(ground_z, SKY_DEPTH * 0.99).astype(np.float32)
    buf = _Buffers(
        albedo=np.zeros((h, w, 3), np.float32),
        zbuf=np.repeat(ground_z[:, None], w, axis=1),
        material=np.repeat(np.where(rows > 0, mat.VERGE, mat.SKY).astype(np.uint8)[:, None], w, axis=1),
        instances=np.zeros((h, w), np.uint8),
    )
    buf.zbuf[rows <= 0] = SKY_DEPTH
    draw_ground(scene, buf.albedo, buf.material)
    shadow = np.zeros((h, w), np.float32)
    cv2.fillPoly(shadow, _shadow_quads(scene), 1.0, cv2.LINE_8, SHIFT)
    draw_buildings(scene, buf.albedo, buf.material, buf.zbuf)

    placed: list[tuple[list[tuple[Lamp, float, float]], str]] = []
    for t in scene.trees:
        tw, th = tree_extent(t)
        placed.append((_place(buf, cam, t.x - 0.5 * tw, t.z, (tw, th), draw_tree, t, 0)[0], "tree"))
    for p in scene.poles:
        pw, ph = pole_extent(p)
        x_left = p.x - 0.2 if p.arm > 0 else p.x - (pw - 0.2)
        placed.append((_place(buf, cam, x_left, p.z, (pw, ph), draw_pole, p, 0, mirror=p.arm < 0)[0], "pole"))
    for s in scene.signs:
        sw, sh = sign_extent(s)
        placed.append((_place(buf, cam, s.x - 0.5 * sw, s.z, (sw, sh), draw_sign, s, 0)[0], "sign"))
    areas, rois = [], []
    for i, o in enumerate(scene.objects):
        lamps, area, roi = _place(
            buf,
            cam,
            o.x - 0.5 * o.width,
            o.z,
            (o.width, o.height),
            draw_object,
            o,
            i + 1,
            mirror=o.view == "side" and o.heading < 0,
        )
        placed.append((lamps, o.category))
        areas.append(area)
        rois.append(roi)

    boxes, labels, kept, visible = _visible_boxes(buf, scene, areas, rois)
    lut = np.zeros(256, np.uint8)
    lut[kept + 1] = np.arange(1, len(kept) + 1)
    instances = cv2.LUT(buf.instances, lut).astype(np.int16)

    lights = []
    for lamps, _ in placed:
        for lamp, x, z in lamps:
            u, v = float(cam.u(x, z)), float(cam.v(lamp.y, z))
            iu, iv = int(u), int(v)
            seen = 0 <= u < w and 0 <= v < h and buf.zbuf[iv, iu] >= z - 0.2
            lights.append(Light(lamp.kind, x, lamp.y, z, u, v, cam.focal * lamp.radius / z, bool(seen)))

    # texture: low-frequency albedo variation (x0.9-1.1) so flat regions are not perfectly flat
    tex = np.random.default_rng(scene.texture_seed).random((h // 4 + 2, w // 4 + 2), dtype=np.float32)
    tex = cv2.resize(tex * np.float32(0.2) + np.float32(0.9), (w, h), interpolation=cv2.INTER_LINEAR)
    buf.albedo *= rgb3(tex)

    du = ((np.arange(w, dtype=np.float32) + 0.5 - cam.cx) / cam.focal) ** 2
    dv = ((np.arange(h, dtype=np.float32) + 0.5 - cam.horizon) / cam.focal) ** 2
    # sky pixels hold SKY_DEPTH in zbuf, so the cap leaves them at exactly SKY_DEPTH
    depth = np.minimum(buf.zbuf * np.sqrt(1.0 + du[None, :] + dv[:, None]), np.float32(SKY_DEPTH))
    return Raster(
        albedo=buf.albedo,
        zbuf=buf.zbuf,
        depth=depth.astype(np.float32),
        material=buf.material,
        instances=instances,
        shadow=shadow,
        lights=lights,
        boxes=boxes,
        labels=labels,
        kept=kept,
        visible=visible,
    )
