"""Image verification: allowed formats decode; the bad files of issue 4 are rejected with a reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from curator.verify import RejectedFileError, verify_image
from tests.curator_samples import bad_files, bomb_png, encoded, png_bytes

pytestmark = pytest.mark.unit

LIMIT = 40_000_000


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("fmt", ["JPEG", "PNG", "WEBP"])
def test_allowed_formats_decode_with_their_size(tmp_path: Path, fmt: str) -> None:
    image = verify_image(_write(tmp_path, f"a.{fmt.lower()}", encoded(1, fmt)), max_pixels=LIMIT)
    assert (image.width, image.height, image.format) == (160, 96, fmt)


@pytest.mark.parametrize(("name", "phrase"), [
    ("empty.jpg", "empty file"),
    ("notes.jpg", "not a JPEG, PNG or WebP image"),
    ("truncated.png", "cannot decode"),
    ("bomb.png", "decompression bomb"),
])
def test_bad_files_are_rejected_with_a_reason(tmp_path: Path, name: str, phrase: str) -> None:
    with pytest.raises(RejectedFileError, match=phrase):
        verify_image(_write(tmp_path, name, bad_files()[name]), max_pixels=LIMIT)


def test_other_formats_are_refused_even_when_pillow_reads_them(tmp_path: Path) -> None:
    gif = encoded(2, "GIF")
    with pytest.raises(RejectedFileError, match="not a JPEG, PNG or WebP"):
        verify_image(_write(tmp_path, "a.png", gif), max_pixels=LIMIT)


def test_pixel_cap_is_ours_not_pillows(tmp_path: Path) -> None:
    # below Pillow's own limit (where it would only warn): our cap still refuses it before decoding
    path = _write(tmp_path, "wide.png", bomb_png(4000, 3000))
    with pytest.raises(RejectedFileError, match=r"4000x3000 = 12,000,000 pixels, above the limit of 10,000,000"):
        verify_image(path, max_pixels=10_000_000)


def test_a_valid_png_under_the_cap_passes(tmp_path: Path) -> None:
    assert verify_image(_write(tmp_path, "ok.png", png_bytes(3)), max_pixels=160 * 96).width == 160
