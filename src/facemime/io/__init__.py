"""Small input/output helpers: outputs written safely (:mod:`.files`) and H.264 video out
(:mod:`.video`, imported on use: it needs PyAV)."""

from __future__ import annotations

from .files import PendingFile, atomic_output, check_writable, existing_file, write_npz

__all__ = ["atomic_output", "check_writable", "existing_file", "write_npz", "PendingFile"]
