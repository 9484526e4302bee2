"""The records' array helpers: read-only arrays that alias nothing writable, and the
frame stack a long video is gathered in."""

from __future__ import annotations

import numpy as np
import pytest

from facemime._arrays import FrameStack, readonly


def test_readonly_copies_what_could_change_and_shares_what_cannot():
    writable = np.arange(6.0)
    frozen = readonly(writable, np.float64)
    writable[0] = 99.0
    assert frozen[0] == 0.0 and not frozen.flags.writeable
    assert readonly(frozen, np.float64) is frozen  # owned and read-only: shared
    assert readonly(frozen, np.float32) is not frozen  # another dtype: converted
    view = frozen[1:]
    assert view.base is not None and readonly(view, np.float64).base is None
    with pytest.raises(ValueError):
        frozen[1] = 5.0


@pytest.mark.parametrize("n", [0, 1, 3, 4, 5, 11])
def test_frame_stack_gives_every_row_in_order(n):
    rng = np.random.default_rng(n)
    rows = rng.normal(size=(n, 5, 3)).astype(np.float32)
    stack = FrameStack((5, 3), np.float32, block=4)
    for row in rows:
        stack.append(row)
    assert len(stack) == n
    out = stack.take()
    assert out.shape == (n, 5, 3) and out.dtype == np.float32 and not out.flags.writeable
    np.testing.assert_array_equal(out, rows)
    assert len(stack) == 0 and stack.take().shape == (0, 5, 3)


def test_frame_stack_copies_each_row():
    stack = FrameStack((2,), np.float64, block=2)
    row = np.array([1.0, 2.0])
    stack.append(row)
    row[:] = 0.0
    np.testing.assert_array_equal(stack.take(), [[1.0, 2.0]])


@pytest.mark.parametrize("n", [0, 3, 7, 8, 12])
def test_frame_stack_with_a_capacity(n):
    """A capacity of 7: seven frames come back as the block itself, others copied."""
    rows = np.arange(n * 2, dtype=np.float64).reshape(n, 2)
    stack = FrameStack((2,), np.float64, block=2, capacity=7)
    for row in rows:
        stack.append(row)
    out = stack.take()
    np.testing.assert_array_equal(out, rows)
    assert not out.flags.writeable and out.base is None
