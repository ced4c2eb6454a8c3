"""How visible each labelled object is in the final image: contrast against its surround, saturated share.

Measured on the 8-bit output the detector sees, after the domain's physics and the sensor:

- ``contrast``: Weber contrast |L_o - L_s| / L_s of the object's mean luma L_o (its own visible pixels) against
  the mean luma L_s of the unlabelled pixels in a ring of `RING` px around its box (luma Y' = 0.299 R' +
  0.587 G' + 0.114 B', as ISO 18844 computes flare). Koschmieder's law makes it fall as exp(-beta * d) in fog;
  under 0.05 (`INVISIBLE`) an object is at the threshold that defines meteorological visibility.
- ``saturated_fraction``: the share of the pixels of its box with any channel at 255.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np

RING = 4  # px around the box whose unlabelled pixels are the object's surround
INVISIBLE = 0.05  # Weber contrast under which an object counts as invisible (the visibility threshold)
_FLOOR = 1.0  # luma (of 255) under which a surround counts as black, so the contrast stays finite


def object_visibility(image: np.ndarray, instances: np.ndarray, boxes: np.ndarray) -> list[dict[str, float]]:
    """Per box (in order): {"contrast": Weber contrast, "saturated_fraction": share of box pixels at 255}.

    `instances` holds i + 1 on the visible pixels of box i (SynthSample.instances); a box with no unlabelled
    pixels around it (an object framed by others) is measured against every pixel around it that is not its own.
    Everything but the luma and the saturation mask is computed on each box's own region.
    """
    if len(boxes) == 0:
        return []
    h, w = instances.shape
    saturated = None  # most frames of most domains have no pixel at 255
    if cv2.minMaxLoc(image.reshape(h, -1))[1] >= 255:
        # a pixel with any channel at 255: OpenCV passes over the frame once, where numpy's any() over the
        # channel axis costs about 1 ms; the luma of the 0/255 channel mask is > 0 exactly where one is set
        at_255 = cv2.compare(image.reshape(h, -1), 254, cv2.CMP_GT).reshape(image.shape)
        saturated = cv2.cvtColor(at_255, cv2.COLOR_RGB2GRAY)
    luma = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)  # per pixel, so one pass serves every box's ring
    out = []
    for i, box in enumerate(np.asarray(boxes).tolist()):
        x0, y0, x1, y1 = int(box[0]), int(box[1]), math.ceil(box[2]), math.ceil(box[3])
        ring = (slice(max(y0 - RING, 0), min(y1 + RING, h)), slice(max(x0 - RING, 0), min(x1 + RING, w)))
        ids, lum = instances[ring], luma[ring]
        own = (ids == i + 1).view(np.uint8)
        around = (ids == 0).view(np.uint8)
        if not around.any():
            around = 1 - own
        lo = cv2.mean(lum, mask=own)[0] if own.any() else cv2.mean(lum)[0]
        ls = max(cv2.mean(lum, mask=around)[0] if around.any() else lo, _FLOOR)
        share = 0.0
        inside = saturated[y0:y1, x0:x1] if saturated is not None else None
        if inside is not None and inside.size:
            # numpy's float64, as before: its round() (scale, rint) is what the stored metadata holds
            share = np.float64(cv2.countNonZero(inside)) / inside.size
        out.append({"contrast": round(abs(lo - ls) / ls, 4), "saturated_fraction": round(share, 4)})
    return out


def summarise(records: Iterable[dict[str, float]]) -> dict[str, float]:
    """Visibility statistics of a set of objects: count, median contrast and saturated fraction, shares."""
    records = list(records)
    contrast = np.array([r["contrast"] for r in records], np.float64)
    if contrast.size == 0:
        return {"objects": 0}
    saturated = np.array([r["saturated_fraction"] for r in records], np.float64)
    return {
        "objects": int(contrast.size),
        "median_contrast": round(float(np.median(contrast)), 4),
        "median_saturated_fraction": round(float(np.median(saturated)), 4),
        "share_below_invisible": round(float(np.mean(contrast < INVISIBLE)), 4),
        "share_with_saturated_pixels": round(float(np.mean(saturated > 0)), 4),
        "share_mostly_saturated": round(float(np.mean(saturated >= 0.5)), 4),
    }
