"""Small helpers for the immutable arrays that facemime's records hold."""

from __future__ import annotations

import numpy as np

__all__ = ["readonly", "FrameStack"]


def readonly(array: object, dtype: type | np.dtype) -> np.ndarray:
    """``array`` as a read-only array of ``dtype`` that aliases nothing writable.

    A copy, except for an array that is already read-only, of ``dtype``, and owns its
    memory (as the records' own fields and :meth:`FrameStack.take` are): nothing can
    write through it, so records share it instead of doubling their memory.
    """
    if (isinstance(array, np.ndarray) and not array.flags.writeable and array.base is None
            and array.dtype == np.dtype(dtype)):
        return array
    out: np.ndarray = np.array(array, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


class FrameStack:
    """Per-frame arrays of one shape, appended one at a time, stacked once at the end.

    Rows go into blocks of ``block`` frames, so a long video costs its frames once,
    not a list of small arrays and then their stack: :meth:`take` copies the blocks into
    the result one by one, letting each go as it is copied.

    Parameters
    ----------
    shape : tuple of int
        Shape of one frame's array.
    dtype : dtype
    block : int, default 256
        Frames a block holds.
    capacity : int, optional
        Frames expected (a video's count): the first block holds them all, and if as
        many come, :meth:`take` returns it without a copy.
    """

    def __init__(self, shape: tuple[int, ...], dtype: type | np.dtype, *, block: int = 256,
                 capacity: int | None = None):
        self.shape, self.dtype, self.block = tuple(shape), np.dtype(dtype), int(block)
        self._blocks: list[np.ndarray] = []
        self._n = 0
        self._first = int(capacity) if capacity and capacity > 0 else self.block

    def __len__(self) -> int:
        return self._n

    def append(self, row: np.ndarray) -> None:
        """Add one frame's array (copied)."""
        at = self._n if self._n < self._first else (self._n - self._first) % self.block
        if at == 0:
            rows = self._first if not self._blocks else self.block
            self._blocks.append(np.empty((rows, *self.shape), self.dtype))
        self._blocks[-1][at] = row
        self._n += 1

    def take(self) -> np.ndarray:
        """(n, *shape) every frame appended, read-only; the stack is empty after."""
        blocks, self._blocks = self._blocks, []
        n, self._n = self._n, 0
        if len(blocks) == 1 and len(blocks[0]) == n:  # exactly as many as expected
            out = blocks[0]
        else:
            out = np.empty((n, *self.shape), self.dtype)
            start = 0
            for k in range(len(blocks)):
                rows = min(len(blocks[k]), n - start)
                out[start:start + rows] = blocks[k][:rows]
                start += rows
                blocks[k] = out[:0]  # the block can go now
        out.setflags(write=False)
        return out
