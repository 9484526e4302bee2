"""Small helpers for the immutable arrays that facemime's records hold."""

from __future__ import annotations

import numpy as np

__all__ = ["readonly"]


def readonly(array: object, dtype: type | np.dtype) -> np.ndarray:
    """A read-only copy of ``array`` as ``dtype`` (the records' fields never alias input)."""
    out: np.ndarray = np.array(array, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out
