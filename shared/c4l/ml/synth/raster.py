"""Clean rendering of a scene: albedo, depth, materials, instance ids, lamps (no lighting yet)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from . import materials as mat
from .buildings import SKY_DEPTH, draw_buildings
from .ground import draw_ground, ground_quads
from .scene import Camera, Scene
from .spec import CATEGORY_ID
from .sprites import (
    SHIFT,
    TAG,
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


class Light(NamedTuple):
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

    albedo: np.ndarray  # (H, W, 3) float32 reflectance under daylight, before `texture`
    texture: np.ndarray  # (H, W) float32 low-frequency albedo variation (x0.9-1.1); shading multiplies it in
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


class _Sprite(NamedTuple):
    """A billboard to draw: world depth and left edge (m), size (m), its drawing and what it draws."""

    z: float
    x_left: float
    size: tuple[float, float]
    draw: Callable[[Pen, object], list[Lamp]]
    item: object
    instance: int  # i + 1 for labelled road user i, 0 for clutter
    mirror: bool = False


def _scene_sprites(scene: Scene) -> list[_Sprite]:
    """Trees, poles, signs and road users, in scene order (the order of their lamps in `Raster.lights`)."""
    out = []
    for t in scene.trees:
        tw, th = tree_extent(t)
        out.append(_Sprite(t.z, t.x - 0.5 * tw, (tw, th), draw_tree, t, 0))
    for p in scene.poles:
        pw, ph = pole_extent(p)
        x_left = p.x - 0.2 if p.arm > 0 else p.x - (pw - 0.2)
        out.append(_Sprite(p.z, x_left, (pw, ph), draw_pole, p, 0, mirror=p.arm < 0))
    for s in scene.signs:
        sw, sh = sign_extent(s)
        out.append(_Sprite(s.z, s.x - 0.5 * sw, (sw, sh), draw_sign, s, 0))
    for i, o in enumerate(scene.objects):
        mirror = o.view == "side" and o.heading < 0
        out.append(_Sprite(o.z, o.x - 0.5 * o.width, (o.width, o.height), draw_object, o, i + 1, mirror))
    return out


def _extents(
    cam: Camera, sprites: list[_Sprite], order: list[int]
) -> list[tuple[int, float, float, float, int, int, int, int]]:
    """Per sprite in `order`: index, scale (px/m), left edge and base (px), canvas origin and size (px).

    One numpy pass over all sprites (the same IEEE arithmetic as Camera.u / Camera.v, so the same pixels).
    """
    z = np.array([sprites[k].z for k in order], np.float64)
    x_left = np.array([sprites[k].x_left for k in order], np.float64)
    size = np.array([sprites[k].size for k in order], np.float64).reshape(-1, 2)
    s = cam.focal / z
    u_left, v_base = cam.u(x_left, z), cam.v(0.0, z)
    u0 = np.floor(u_left).astype(np.int64) - 1
    v0 = np.floor(v_base - size[:, 1] * s).astype(np.int64) - 1
    cw = np.ceil(size[:, 0] * s).astype(np.int64) + 3
    ch = np.ceil(size[:, 1] * s).astype(np.int64) + 3
    columns = (s, u_left, v_base, u0, v0, cw, ch)
    return list(zip(order, *(c.tolist() for c in columns), strict=True))


def _draw_sprites(
    buf: _Buffers, cam: Camera, sprites: list[_Sprite]
) -> tuple[list[list[tuple[Lamp, float, float]]], list[int], list[tuple[int, int, int, int]]]:
    """Draw every sprite into one canvas far to near, then z-test the canvas into the buffers in one pass.

    Billboards have one depth each, so painting far to near settles sprite-over-sprite occlusion; each pixel's
    tag then gives its sprite's depth for the test against the ground and facades. Returns per sprite its lamps
    (with world x and z), and per road user its full silhouette area (px, off-screen parts included) and ROI.
    """
    height, width = buf.zbuf.shape
    depth_of = np.full(256, np.inf, np.float32)  # by tag; tag 255 is the empty canvas (code -1)
    instance_of = np.zeros(256, np.uint8)
    lamps: list[list[tuple[Lamp, float, float]]] = [[] for _ in sprites]
    areas: dict[int, int] = {k: 1 for k, sp in enumerate(sprites) if sp.instance}
    rois: dict[int, tuple[int, int, int, int]] = {k: (0, 0, 0, 0) for k in areas}
    if len(sprites) >= 255:
        raise ValueError(f"{len(sprites)} sprites: at most 254 fit the canvas tags")
    order = sorted(range(len(sprites)), key=lambda k: -sprites[k].z)  # stable: ties keep scene order
    placed = []
    for tag, (k, s, u_left, v_base, u0, v0, cw, ch) in enumerate(_extents(cam, sprites, order), start=1):
        x0, y0, x1, y1 = max(u0, 0), max(v0, 0), min(u0 + cw, width), min(v0 + ch, height)
        if x0 < x1 and y0 < y1:
            placed.append((tag, k, s, u_left, v_base, (u0, v0, cw, ch), (x0, y0, x1, y1)))
    if not placed:
        return lamps, list(areas.values()), list(rois.values())
    # the canvas spans only the sprites' union (60% of the frame on average): every pass below is memory-bound
    bx0, by0 = min(p[6][0] for p in placed), min(p[6][1] for p in placed)
    bx1, by1 = max(p[6][2] for p in placed), max(p[6][3] for p in placed)
    canvas = np.full((by1 - by0, bx1 - bx0, 4), mat.EMPTY, np.float32)
    for tag, k, s, u_left, v_base, (u0, v0, cw, ch), (x0, y0, x1, y1) in placed:
        sp = sprites[k]
        # drawing into the view clips to the sprite's extent, as its own canvas did
        view = canvas[y0 - by0 : y1 - by0, x0 - bx0 : x1 - bx0]
        found = sp.draw(Pen(view, s, u_left - x0, v_base - y0, sp.size[0], sp.mirror, tag), sp.item)
        lamps[k] = [(lamp, sp.x_left + lamp.x, sp.z - 0.05) for lamp in found]
        depth_of[tag], instance_of[tag] = sp.z, sp.instance
        if sp.instance:
            rois[k] = (x0, y0, x1, y1)
            if (x0, y0, x1, y1) == (u0, v0, u0 + cw, v0 + ch):  # all on screen, and nothing nearer drawn yet
                # codes are whole numbers: this sprite's run from TAG * tag to TAG * tag + 15, both inclusive
                mine = cv2.inRange(cv2.extractChannel(view, 3), TAG * tag, TAG * tag + TAG - 1)
                areas[k] = max(cv2.countNonZero(mine), 1)
            else:  # cropped by the frame: the silhouette's full area needs its own canvas
                own = np.full((ch, cw, 4), mat.EMPTY, np.float32)
                sp.draw(Pen(own, s, u_left - u0, v_base - v0, sp.size[0], sp.mirror), sp.item)
                areas[k] = max(int(np.count_nonzero(own[..., 3] >= 0)), 1)
    region = (slice(by0, by1), slice(bx0, bx1))
    code = cv2.extractChannel(canvas, 3).astype(np.int16)
    tags = (code >> 4).astype(np.uint8)  # TAG = 16; the empty code -1 becomes tag 255
    sprite_z = cv2.LUT(tags, depth_of)
    shown = cv2.compare(buf.zbuf[region], sprite_z - np.float32(Z_BIAS), cv2.CMP_GT)
    cv2.copyTo(cv2.cvtColor(canvas, cv2.COLOR_RGBA2RGB), shown, buf.albedo[region])
    cv2.copyTo(sprite_z, shown, buf.zbuf[region])
    cv2.copyTo((code & (TAG - 1)).astype(np.uint8), shown, buf.material[region])
    cv2.copyTo(cv2.LUT(tags, instance_of), shown, buf.instances[region])
    return lamps, list(areas.values()), list(rois.values())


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
        own = (buf.instances[y0:y1, x0:x1] == i + 1).view(np.uint8)
        visible[i] = np.count_nonzero(own) / area
        if visible[i] < MIN_VISIBLE:
            continue
        bx, by, bw, bh = cv2.boundingRect(own)
        if bw < MIN_BOX_SIDE or bh < MIN_BOX_SIDE:
            continue
        boxes.append((x0 + bx, y0 + by, x0 + bx + bw, y0 + by + bh))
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

    sprite_lamps, areas, rois = _draw_sprites(buf, cam, _scene_sprites(scene))

    boxes, labels, kept, visible = _visible_boxes(buf, scene, areas, rois)
    lut = np.zeros(256, np.uint8)
    lut[kept + 1] = np.arange(1, len(kept) + 1)
    instances = cv2.LUT(buf.instances, lut).astype(np.int16)

    lights = []
    for lamps in sprite_lamps:
        for lamp, x, z in lamps:
            u, v = float(cam.u(x, z)), float(cam.v(lamp.y, z))
            iu, iv = int(u), int(v)
            seen = 0 <= u < w and 0 <= v < h and buf.zbuf[iv, iu] >= z - 0.2
            lights.append(Light(lamp.kind, x, lamp.y, z, u, v, cam.focal * lamp.radius / z, bool(seen)))

    # texture: low-frequency albedo variation (x0.9-1.1) so flat regions are not perfectly flat; the domains
    # fold it into their own per-pixel factor (one full-frame pass less than multiplying the albedo here)
    tex = np.random.default_rng(scene.texture_seed).random((h // 4 + 2, w // 4 + 2), dtype=np.float32)
    tex = cv2.resize(tex * np.float32(0.2) + np.float32(0.9), (w, h), interpolation=cv2.INTER_LINEAR)

    du = ((np.arange(w, dtype=np.float32) + 0.5 - cam.cx) / cam.focal) ** 2
    dv = ((np.arange(h, dtype=np.float32) + 0.5 - cam.horizon) / cam.focal) ** 2
    # sky pixels hold SKY_DEPTH in zbuf, so the cap leaves them at exactly SKY_DEPTH
    depth = buf.zbuf * np.sqrt(1.0 + du[None, :] + dv[:, None])
    np.minimum(depth, np.float32(SKY_DEPTH), out=depth)
    return Raster(
        albedo=buf.albedo,
        texture=tex,
        zbuf=buf.zbuf,
        depth=depth,
        material=buf.material,
        instances=instances,
        shadow=shadow,
        lights=lights,
        boxes=boxes,
        labels=labels,
        kept=kept,
        visible=visible,
    )
