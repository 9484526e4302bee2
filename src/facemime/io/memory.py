"""Giving freed memory back to the system between the stages of a long run.

A long video's fit allocates and frees many chunk-sized arrays; glibc keeps the freed
space in the process's heap, where it counts as resident memory for the rest of the run
(the animation after the fit, hours of live use). :func:`release_free_memory` asks the
allocator to return it (``malloc_trim``); elsewhere than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys

__all__ = ["release_free_memory"]


@functools.lru_cache(maxsize=1)
def _trim():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return libc.malloc_trim
    except (OSError, AttributeError):  # not glibc (musl has no malloc_trim)
        return None


def release_free_memory() -> bool:
    """Return the heap's free space to the system; True where the allocator could."""
    trim = _trim()
    if trim is None:
        return False
    trim(0)
    return True
