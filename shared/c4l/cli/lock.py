"""A pid lock per data dir, so two stacks never share one; a lock left by a killed run is taken over."""

from __future__ import annotations

import os
from pathlib import Path


class DataDirLocked(RuntimeError):
    """Another live process holds this data dir."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def acquire(data_dir: Path, name: str = "c4l") -> tuple[Path, int | None]:
    """Take `<data_dir>/<name>.lock`; return its path and the pid of a stale lock it replaced, if any."""
    lock = data_dir / f"{name}.lock"
    stale: int | None = None
    while True:
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or "0")
            except (OSError, ValueError):
                pid = 0
            if pid and _alive(pid) and pid != os.getpid():
                raise DataDirLocked(
                    f"{lock} is held by running process {pid}: stop it (kill {pid}) or use another --data-dir"
                ) from None
            stale = pid or None
            lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as handle:
            handle.write(str(os.getpid()))
        return lock, stale


def release(lock: Path) -> None:
    try:
        if lock.read_text().strip() == str(os.getpid()):
            lock.unlink()
    except OSError:
        pass
