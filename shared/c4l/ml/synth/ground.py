"""The ground plane: verge, sidewalks, kerbs, road surface, lane markings and crossings."""

from __future__ import annotations

import cv2
import numpy as np

from . import materials as mat
from .scene import Camera, Scene
from .sprites import ONE, SHIFT


def ground_quads(
    cam: Camera, x0: np.ndarray, x1: np.ndarray, z0: np.ndarray, z1: np.ndarray
) -> list[np.ndarray]:
    """Fixed-point image polygons of ground rectangles [x0, x1] x [z0, z1] (arrays, one per rectangle)."""
    x0, x1, z0, z1 = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in (x0, x1, z0, z1)))
    xs = np.stack([x0, x1, x1, x0], axis=-1)
    zs = np.stack([z0, z0, z1, z1], axis=-1)
    pts = np.stack([cam.u(xs, zs), cam.v(0.0, zs)], axis=-1)
    return list(np.round(pts * ONE).astype(np.int32).reshape(-1, 4, 2))


def _fill(
    albedo: np.ndarray, material: np.ndarray, polys: list[np.ndarray], colour: tuple, code: int
) -> None:
    """Paint ground polygons into albedo and material (the ground's depth is already set per row)."""
    if polys:
        cv2.fillPoly(albedo, polys, colour, cv2.LINE_8, SHIFT)
        cv2.fillPoly(material, polys, code, cv2.LINE_8, SHIFT)


def draw_ground(scene: Scene, albedo: np.ndarray, material: np.ndarray) -> None:
    """Verge, sidewalks, kerbs, road, lane markings and an optional crosswalk (ground depth is per row)."""
    cam, road = scene.camera, scene.road
    bottom_z = cam.focal * cam.mount / max(cam.height - cam.horizon, 1.0)
    near, far = 0.6 * bottom_z, 3000.0
    left, right, walk = road.left, road.right, road.sidewalk
    # rectangles (x0, x1, z0, z1) per layer, in painter's order
    layers: list[tuple[list[tuple[float, float, float, float]], tuple, int]] = [
        (
            [(left - walk, left, near, far), (right, right + walk, near, far)],
            road.sidewalk_colour,
            mat.SIDEWALK,
        ),
        (
            [(left - 0.2, left, near, far), (right, right + 0.2, near, far)],
            tuple(min(c * 1.25, 1.0) for c in road.sidewalk_colour),
            mat.SIDEWALK,
        ),
        ([(left, right, near, far)], road.asphalt, mat.ROAD),
    ]
    marks = [(left + 0.15, left + 0.3, near, far), (right - 0.3, right - 0.15, near, far)]
    centre = []
    period = road.dash + road.gap
    starts = [z for z in np.arange(road.phase - period, 150.0, period).tolist() if z + road.dash > near]
    for lane in range(1, road.lanes):
        x = left + lane * road.lane_width
        if lane == road.oncoming:
            centre.append((x - 0.08, x + 0.08, near, far))
        else:
            marks += [(x - 0.07, x + 0.07, max(z, near), z + road.dash) for z in starts]
    if road.crosswalk_z is not None:
        zc = road.crosswalk_z
        marks += [(x, x + 0.5, zc, zc + 3.0) for x in np.arange(left + 0.3, right - 0.4, 1.0).tolist()]
    layers += [(marks, road.marking_colour, mat.MARKING), (centre, road.centre_colour, mat.MARKING)]
    rects = np.array([r for rs, _, _ in layers for r in rs])
    polys = ground_quads(cam, rects[:, 0], rects[:, 1], rects[:, 2], rects[:, 3])
    # rows above the horizon become sky or buildings later
    cv2.rectangle(albedo, (0, max(int(cam.horizon) - 1, 0)), (cam.width, cam.height), road.verge_colour, -1)
    start = 0
    for rs, colour, code in layers:
        _fill(albedo, material, polys[start : start + len(rs)], colour, code)
        start += len(rs)
