"""Archive safety: members outside the root, links and oversized members are refused; caps hold."""

from __future__ import annotations

import stat
import zipfile
from pathlib import Path

import pytest

from curator.archives import ArchiveError, ArchiveLimits, archive_kind, iter_members, unsafe_name_reason
from tests.curator_samples import png_bytes, tar_bytes, zip_bytes

pytestmark = pytest.mark.unit

LIMITS = ArchiveLimits(max_members=100, max_member_bytes=1 << 20, max_total_bytes=8 << 20)


def _members(tmp_path: Path, name: str, data: bytes, limits: ArchiveLimits = LIMITS) -> dict[str, str | None]:
    path = tmp_path / name
    path.write_bytes(data)
    work = tmp_path / "work"
    work.mkdir(exist_ok=True)
    kind = archive_kind(name, path)
    assert kind is not None
    result = {}
    for member in iter_members(path, kind, workdir=work, limits=limits):
        if member.path is not None:
            # extracted under a generated name inside the work dir, whatever the member was called
            assert member.path.parent == work and member.path.read_bytes()
        result[member.name] = member.reason
    assert not any(tmp_path.parent.glob("x.png")) and not (tmp_path / "x.png").exists()
    return result


@pytest.mark.parametrize("name", ["../../x.png", "a/../../x.png", "/etc/x.png", "C:\\x.png", "..\\..\\x.png"])
def test_names_outside_the_root_are_unsafe(name: str) -> None:
    assert "outside the extraction root" in (unsafe_name_reason(name) or "")


@pytest.mark.parametrize("name", ["x.png", "images/x.png", "a/./b/x.png", "..x.png"])
def test_ordinary_names_are_safe(name: str) -> None:
    assert unsafe_name_reason(name) is None


@pytest.mark.parametrize(("name", "build"), [
    ("set.zip", zip_bytes),
    ("set.tar", tar_bytes),
    ("set.tar.gz", lambda m: tar_bytes(m, mode="w:gz")),
    ("set.tgz", lambda m: tar_bytes(m, mode="w:gz")),
])
def test_every_archive_kind_yields_its_members_and_refuses_traversal(tmp_path: Path, name: str, build) -> None:
    members = {"images/a.png": png_bytes(1), "b.png": png_bytes(2), "../../x.png": png_bytes(3)}
    result = _members(tmp_path, name, build(members))
    assert result["images/a.png"] is None and result["b.png"] is None
    assert "path traversal" in result["../../x.png"]


def test_tar_links_are_refused(tmp_path: Path) -> None:
    data = tar_bytes({"a.png": png_bytes(1)}, symlinks={"link.png": "/etc/passwd"})
    result = _members(tmp_path, "links.tar", data)
    assert result == {"a.png": None, "link.png": "symbolic link: links are not extracted"}


def test_zip_symlinks_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "links.zip"
    with zipfile.ZipFile(path, "w") as archive:
        info = zipfile.ZipInfo("link.png")
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        archive.writestr(info, "/etc/passwd")
    assert _members(tmp_path, "links.zip", path.read_bytes()) == {"link.png": "symbolic link: links are not extracted"}


def test_member_count_cap(tmp_path: Path) -> None:
    members = {f"{i}.png": png_bytes(i) for i in range(5)}
    limits = ArchiveLimits(max_members=3, max_member_bytes=1 << 20, max_total_bytes=8 << 20)
    result = _members(tmp_path, "many.zip", zip_bytes(members), limits)
    assert [r for r in result.values() if r is None] == [None] * 3
    assert "more than 3 members" in result["3.png"] and "4.png" not in result


def test_member_and_total_size_caps(tmp_path: Path) -> None:
    big = b"\0" * 5000  # compresses to almost nothing: the declared/real size counts, not the archive size
    limits = ArchiveLimits(max_members=10, max_member_bytes=4000, max_total_bytes=5000)
    result = _members(tmp_path, "bomb.zip", zip_bytes({"big.png": big, "a.png": b"1" * 3000, "b.png": b"2" * 3000}),
                      limits)
    assert "above the 4,000 byte limit per member" in result["big.png"]
    assert result["a.png"] is None
    assert "total uncompressed limit" in result["b.png"]


def test_tar_member_that_lies_about_nothing_is_still_capped_while_reading(tmp_path: Path) -> None:
    limits = ArchiveLimits(max_members=10, max_member_bytes=100, max_total_bytes=1000)
    result = _members(tmp_path, "t.tar.gz", tar_bytes({"a.png": b"x" * 101}, mode="w:gz"), limits)
    assert "limit" in result["a.png"]


def test_corrupt_archives_raise_archive_error(tmp_path: Path) -> None:
    for name, data in [("c.zip", b"PK\x03\x04garbage" * 10), ("c.tar.gz", b"\x1f\x8b\x08garbage")]:
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(ArchiveError):
            list(iter_members(path, archive_kind(name, path), workdir=tmp_path, limits=LIMITS))


def test_kind_comes_from_magic_bytes_before_the_name(tmp_path: Path) -> None:
    path = tmp_path / "photo.png"
    path.write_bytes(zip_bytes({"a.png": png_bytes(1)}))
    assert archive_kind("photo.png", path) == "zip"
    path.write_bytes(png_bytes(1))
    assert archive_kind("photo.png", path) is None
    assert archive_kind("named.zip", path) == "zip"  # a .zip that is not one: read as zip, rejected as corrupt
