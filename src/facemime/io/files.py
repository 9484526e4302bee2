"""Writing outputs safely: a temporary file beside the target, renamed on success.

An interrupted run (an error, Ctrl-C) removes the temporary file, so no half-written
output is ever left under the name the user asked for.
"""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import tempfile
import threading
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import InputError, OutputError

__all__ = ["atomic_output", "check_writable", "existing_file", "write_npz", "PendingFile",
           "discard_pending",
           "disk_full", "full_disk_is_an_error", "FULL"]


def existing_file(path: str | os.PathLike[str], what: str) -> Path:
    """``path``, checked before any work: it must be a file.

    Raises
    ------
    InputError
        ``"<what> '<path>' does not exist"`` if there is no such file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} {str(path)!r} does not exist")
    return path


def check_writable(path: str | os.PathLike[str]) -> Path:
    """Check, before any work, that ``path`` can be created or replaced.

    Parameters
    ----------
    path : path-like
        The output file.

    Returns
    -------
    Path
        ``path`` as a :class:`~pathlib.Path`.

    Raises
    ------
    OutputError
        If its folder does not exist or is not writable, or ``path`` is a folder.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"output {str(path)!r} is a folder, expected a file name")
    if not folder.is_dir():
        raise OutputError(f"output folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {str(folder)!r} is not writable")
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: The temporary files made and neither committed nor discarded yet.
_PENDING: set[str] = set()
_HELD = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
              if hasattr(signal, name))


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold Ctrl-C, SIGTERM and SIGHUP (POSIX, main thread) until the block is done, so
    that a temporary file is never made without being known to :func:`discard_pending`."""
    if not hasattr(signal, "pthread_sigmask") or \
            threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def discard_pending() -> None:
    """Delete every temporary file not yet committed or discarded: what a stop signal
    (which may arrive between making one and the code that would discard it) leaves."""
    for tmp in list(_PENDING):
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        _PENDING.discard(tmp)


class PendingFile:
    """A temporary file beside ``path`` that becomes ``path`` on :meth:`commit`.

    The temporary name keeps the target's suffix, so writers that choose a format
    from the file name (``.npz``, ``.mp4``, ``.png``) work unchanged.

    Parameters
    ----------
    path : path-like
        The final output file; its folder is checked with :func:`check_writable`.

    Attributes
    ----------
    path : Path
        The final name.
    tmp : str
        The temporary file to write.
    """

    def __init__(self, path: str | os.PathLike[str]):
        self.path = check_writable(path)
        folder = self.path.parent if str(self.path.parent) else Path(".")
        with _signals_held():
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.",
                                       suffix=f".part{self.path.suffix}", dir=folder)
            _PENDING.add(tmp)
            os.close(fd)
        self.tmp = tmp

    def commit(self) -> Path:
        """Move the temporary file to the final name."""
        os.chmod(self.tmp, 0o666 & ~_umask())
        os.replace(self.tmp, self.path)
        _PENDING.discard(self.tmp)
        return self.path

    def discard(self) -> None:
        """Delete the temporary file (idempotent)."""
        with contextlib.suppress(OSError):
            os.unlink(self.tmp)
        _PENDING.discard(self.tmp)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[str]:
    """Yield a temporary path in the target's folder; rename it to ``path`` on success.

    Parameters
    ----------
    path : path-like
        The final output file.

    Yields
    ------
    str
        The temporary file to write (its suffix is the target's).

    Raises
    ------
    OutputError
        If the folder is missing or not writable, or the disk fills up (nothing is left
        behind then either).
    """
    pending = PendingFile(path)
    try:
        with full_disk_is_an_error(pending.path):
            yield pending.tmp
            pending.commit()
    except BaseException:
        pending.discard()
        raise


#: The errors of a full disk (or quota).
FULL = frozenset(e for e in (errno.ENOSPC, getattr(errno, "EDQUOT", None)) if e is not None)


def disk_full(path: str | os.PathLike[str]) -> OutputError:
    """The error for a disk that filled up while ``path`` was written."""
    return OutputError(f"no space left on device writing {str(path)!r}")


@contextlib.contextmanager
def full_disk_is_an_error(path: str | os.PathLike[str]) -> Iterator[None]:
    """Turn a full disk (or quota) inside into :func:`disk_full`'s error for ``path``."""
    try:
        yield
    except OSError as exc:
        if exc.errno in FULL:
            raise disk_full(path) from None
        raise


#: Bytes of an array handed to the compressor at a time (:func:`write_npz`).
NPZ_PIECE = 1 << 20


def write_npz(file: BinaryIO, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` as a compressed ``.npz`` that :func:`numpy.load` reads.

    What :func:`numpy.savez_compressed` writes, but each array goes to the compressor in
    pieces of :data:`NPZ_PIECE` bytes straight from its memory, so that saving a long
    track costs no copy of it.
    """
    with zipfile.ZipFile(file, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, value in arrays.items():
            array = np.asarray(value)
            if array.dtype.hasobject:
                raise ValueError(f"{name}: object arrays are not written")
            array = np.require(array, requirements="C")  # keeps a 0-d array 0-d
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array_header_1_0(
                    member, np.lib.format.header_data_from_array_1_0(array))
                data = array.reshape(-1).view(np.uint8)
                for start in range(0, len(data), NPZ_PIECE):
                    member.write(data[start:start + NPZ_PIECE].data)
