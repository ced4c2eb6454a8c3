"""Building blocks beside the road: facades, near end faces and window grids, with per-pixel facade depth."""

from __future__ import annotations

import cv2
import numpy as np

from . import materials as mat
from .scene import Building, Camera, Scene
from .sprites import ONE, SHIFT

# metres stored for sky pixels (exp(-beta * 1000) is 0 in any real fog); facades are capped just below it
SKY_DEPTH = 1000.0
GLASS_TINT = (0.75, 0.9, 1.15)  # window glass reflects the (blue) sky; Building.glass scales it
MAX_BUILDINGS = 50  # five surface codes each must fit the uint8 surface map


def _window_quads(scene: Scene, bs: list[Building]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fixed-point quads of the resolvable windows of `bs`, their building index, and which are lit at night.

    A window narrower than a pixel is not drawn (it would alias); `draw_buildings` tints the far part of the
    facade by the mean glass coverage instead. Lit windows follow a hash of (building, floor, column) so the
    same windows are lit in every rendering of a scene.
    """
    cam = scene.camera
    x, z0, z1, floor, spacing, height = np.array([(b.x, b.z0, b.z1, b.floor, b.spacing, b.height) for b in bs]).T
    z_end = np.minimum(z1 - 1.8, np.sqrt(cam.focal * np.abs(x) * 1.2))
    floors = np.maximum(np.ceil((height - 3.2) / floor), 0).astype(int)
    cols = np.maximum(np.ceil((z_end - z0 - 1.0) / spacing), 0).astype(int)
    count = floors * cols
    total = int(count.sum())
    if total == 0:
        return np.zeros((0, 4, 2), np.int32), np.zeros(0, int), np.zeros(0, bool)
    owner = np.repeat(np.arange(len(bs)), count)
    j = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    ky, kz = j // cols[owner], j % cols[owner]
    y = 1.2 + ky * floor[owner]
    z = z0[owner] + 1.0 + kz * spacing[owner]
    xo = x[owner]
    u0, u1 = cam.u(xo, z), cam.u(xo, z + 1.2)
    # corners (u0, bottom), (u0, top), (u1, top far), (u1, bottom far), written in place: a stack per corner
    # cost more than the arithmetic at a few hundred windows
    pts = np.empty((total, 4, 2))
    pts[:, 0, 0] = pts[:, 1, 0] = u0
    pts[:, 2, 0] = pts[:, 3, 0] = u1
    pts[:, 0, 1] = cam.v(y, z)
    pts[:, 1, 1] = cam.v(y + 1.5, z)
    pts[:, 2, 1] = cam.v(y + 1.5, z + 1.2)
    pts[:, 3, 1] = cam.v(y, z + 1.2)
    key = (ky * 7919 + kz * 104729 + owner * 1299709 + scene.texture_seed) % 1000003
    lit = (key * 2654435761 % 4294967296) / 4294967296.0 < scene.lit_windows
    pts *= ONE
    return np.rint(pts, out=pts).astype(np.int32), owner, lit


def draw_buildings(scene: Scene, albedo: np.ndarray, material: np.ndarray, zbuf: np.ndarray) -> None:
    """Facades, near end faces and windows, far to near (painter's order), with per-pixel facade depth.

    Surfaces are painted as codes into a uint8 map (five per building: end face, near facade, far facade,
    window, lit window); colour, material and depth then come from per-code tables in a few whole-region
    passes, which is far cheaper than painting every polygon into every buffer.
    """
    cam = scene.camera
    h, w = zbuf.shape
    bs = sorted(scene.buildings, key=lambda b: b.z0)[:MAX_BUILDINGS]
    if not bs:
        return
    quads, owner, lit = _window_quads(scene, bs)
    order = np.lexsort((lit, owner))
    quads, owner, lit = quads[order], owner[order], lit[order]
    groups = np.searchsorted(owner * 2 + lit, np.arange(2 * len(bs) + 1))
    # three faces per building: the near end face, the facade up to where windows resolve, the facade beyond
    x = np.array([b.x for b in bs])
    z0, z1 = np.array([b.z0 for b in bs]), np.array([b.z1 for b in bs])
    top = np.array([b.height for b in bs])
    zc = np.clip(np.sqrt(cam.focal * np.abs(x) * 1.2), z0, z1)
    out = x + np.where(x > 0, 15.0, -15.0)
    zero = np.zeros_like(x)
    fx = np.stack([np.stack([x, out, out, x], 1), np.stack([x] * 4, 1), np.stack([x] * 4, 1)], 1)
    fy = np.stack([np.stack([zero, zero, top, top], 1), np.stack([zero, top, top, zero], 1)] * 2, 1)[:, :3]
    fz = np.stack([np.stack([z0] * 4, 1), np.stack([z0, z0, zc, zc], 1), np.stack([zc, zc, z1, z1], 1)], 1)
    pu, pv = cam.u(fx, fz), cam.v(fy, fz)
    c0, r0 = max(int(pu.min()) - 1, 0), max(int(pv.min()) - 1, 0)
    c1, r1 = min(int(pu.max()) + 2, w), min(int(pv.max()) + 2, h)
    if c0 >= c1 or r0 >= r1:
        return
    # polygons in the coordinates of the buildings' bounding box, where all the work happens
    faces = np.round(np.stack([pu - c0, pv - r0], -1) * ONE).astype(np.int32)
    quads = quads - np.array([c0 * ONE, r0 * ONE], np.int32)
    codes = np.zeros((r1 - r0, c1 - c0), np.uint8)
    for i in range(len(bs) - 1, -1, -1):  # sorted by z0: far to near
        base = 5 * i + 1
        for k in range(3):
            cv2.fillPoly(codes, faces[i, k : k + 1], base + k, cv2.LINE_8, SHIFT)
        for on in (0, 1):
            a, e = groups[2 * i + on], groups[2 * i + on + 1]
            if e > a:
                cv2.fillPoly(codes, quads[a:e], base + 3 + on, cv2.LINE_8, SHIFT)

    region = (slice(r0, r1), slice(c0, c1))
    _surfaces_from_codes(codes, bs, cam, c0, albedo[region], material[region], zbuf[region])


def _surfaces_from_codes(
    codes: np.ndarray, bs: list[Building], cam: Camera, c0: int,
    albedo: np.ndarray, material: np.ndarray, zbuf: np.ndarray,
) -> None:
    """Colour, material and depth of the painted surface codes (five per building), written where a code is set.

    `albedo`, `material` and `zbuf` are the buffers' views of the buildings' bounding box, whose first column
    is image column `c0`.
    """
    x = np.array([b.x for b in bs])
    z0, z1 = np.array([b.z0 for b in bs]), np.array([b.z1 for b in bs])

    def lut(per_code: np.ndarray, dtype: type = np.float32) -> np.ndarray:
        table = np.zeros(256, dtype)
        table[1 : per_code.size + 1] = per_code.ravel()
        return cv2.LUT(codes, table)

    colour = np.array([b.colour for b in bs], np.float32)
    glass = np.array([b.glass for b in bs], np.float32)[:, None] * np.array(GLASS_TINT, np.float32)
    # end face in shade; the far facade takes the mean colour of its unresolved windows
    table = np.stack([0.72 * colour, colour, 0.78 * colour + 0.22 * glass, glass, glass], axis=1)  # (n, 5, 3)
    # one three-channel lookup on the codes in three channels: a third of the passes of a lookup per channel
    rgb_table = np.zeros((256, 1, 3), np.float32)
    rgb_table[1 : 5 * len(bs) + 1, 0] = table.reshape(-1, 3)
    colours = cv2.LUT(cv2.cvtColor(codes, cv2.COLOR_GRAY2RGB), rgb_table)
    painted = cv2.compare(codes, 0, cv2.CMP_GT)
    cv2.copyTo(colours, painted, albedo)
    materials = np.array([mat.FACADE] * 3 + [mat.WINDOW, mat.LIT_WINDOW], np.uint8)
    cv2.copyTo(lut(np.tile(materials, len(bs)), np.uint8), painted, material)
    # depth: on the plane x = X, z = f |X| / |u - cx|; clipping to [z0, z1] also gives the end face (the
    # columns beyond the facade's near edge) its constant depth z0
    f32 = np.float32
    cols = np.abs(np.arange(c0, c0 + codes.shape[1], dtype=f32) + f32(0.5 - cam.cx))[None, :]
    plane = lut(np.repeat(np.abs(x), 5))
    z = np.clip(
        f32(cam.focal) * plane / np.maximum(cols, f32(1e-3)),
        lut(np.repeat(z0, 5)),
        lut(np.repeat(np.maximum(z1, z0), 5)),
    )
    cv2.copyTo(np.minimum(z, f32(SKY_DEPTH * 0.99)), painted, zbuf)
