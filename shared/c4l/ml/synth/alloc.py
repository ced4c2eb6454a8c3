"""Keep freed heap memory in the process (glibc): per-frame numpy temporaries then do not re-fault pages."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


@functools.lru_cache(maxsize=1)
def keep_freed_heap() -> bool:
    """Raise glibc's mmap/trim thresholds once per process; return whether it applied (False off glibc).

    A 320x192 RGB float frame is 0.7 MB, above glibc's default mmap threshold, and the heap is trimmed as soon
    as a frame's temporaries are freed: every full-frame numpy operation then page-faults a fresh buffer,
    which measured 3-5x slower than the arithmetic itself. Memory above the peak working set is still
    returned; buffers over 32 MB are still mmapped.
    """
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok = mallopt(_M_MMAP_THRESHOLD, 32 << 20) == 1
    return ok and mallopt(_M_TRIM_THRESHOLD, 128 << 20) == 1
