"""Verify an uploaded image by decoding it: JPEG, PNG and WebP only, under a pixel cap (decompression bombs)."""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

from PIL import Image, UnidentifiedImageError

ALLOWED_FORMATS: tuple[str, ...] = ("JPEG", "PNG", "WEBP")
MEDIA_TYPES: dict[str, str] = {"JPEG": "image/jpeg", "PNG": "image/png", "WEBP": "image/webp"}


class RejectedFileError(Exception):
    """A file that cannot join a batch; `reason` says why, for the batch's rejection list."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class VerifiedImage:
    """What decoding told us about an accepted image."""

    width: int
    height: int
    format: str


def harden_decoders(max_pixels: int) -> None:
    """Make decoders refuse huge images process-wide: Pillow's bomb warning becomes an error, OpenCV is capped.

    Pillow only warns between MAX_IMAGE_PIXELS and twice that; OpenCV reads its cap from the environment
    when cv2 is first imported, so this must run before anything imports cv2.
    """
    Image.MAX_IMAGE_PIXELS = max_pixels
    warnings.filterwarnings("error", category=Image.DecompressionBombWarning)
    os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(max_pixels))


def verify_image(path: str | Path, *, max_pixels: int) -> VerifiedImage:
    """Decode the whole image, or raise RejectedFileError naming why it is not acceptable."""
    if os.path.getsize(path) == 0:
        raise RejectedFileError("empty file (0 bytes)")
    try:
        # formats=...: Pillow never even tries its other decoders (GIF, TIFF, PSD, ...) on hostile bytes
        with Image.open(path, formats=ALLOWED_FORMATS) as image:
            width, height = image.size
            # checked before decoding: a header may declare any size for a few bytes of data
            if width * height > max_pixels:
                raise RejectedFileError(
                    f"image declares {width}x{height} = {width * height:,} pixels, above the limit of "
                    f"{max_pixels:,} (possible decompression bomb)"
                )
            kind = str(image.format)
            image.load()
    except RejectedFileError:
        raise
    except UnidentifiedImageError:
        raise RejectedFileError("not a JPEG, PNG or WebP image") from None
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
        raise RejectedFileError(f"possible decompression bomb: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - any decoder failure on untrusted bytes rejects the file
        raise RejectedFileError(f"cannot decode: {type(exc).__name__}: {exc}") from None
    if width < 1 or height < 1:
        raise RejectedFileError(f"image has no pixels ({width}x{height})")
    return VerifiedImage(width=width, height=height, format=kind)
