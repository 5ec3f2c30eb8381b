"""Hand the memory a process has freed back to the operating system (glibc only; a no-op elsewhere).

Building a training split allocates and frees gigabytes of medium-sized arrays; glibc keeps much of
that in its heap after ``free`` (its mmap threshold grows with the first large frees), so the process
stays that large for the whole run unless the heap is trimmed once the preparation is done.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc

__all__ = ["release_freed_memory"]


def release_freed_memory() -> bool:
    """Collect garbage, then ``malloc_trim(0)``; True where glibc trimmed, False where it is not glibc."""
    gc.collect()
    name = ctypes.util.find_library("c")
    try:
        trim = ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError, TypeError):
        return False
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    trim(0)
    return True
