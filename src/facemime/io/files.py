"""Writing outputs safely: a temporary file beside the target, renamed on success.

An interrupted run (an error, Ctrl-C) removes the temporary file, so no half-written
output is ever left under the name the user asked for.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import InputError, OutputError

__all__ = ["atomic_output", "check_writable", "existing_file", "PendingFile"]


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
        fd, self.tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.",
                                        suffix=f".part{self.path.suffix}", dir=folder)
        os.close(fd)

    def commit(self) -> Path:
        """Move the temporary file to the final name."""
        os.chmod(self.tmp, 0o666 & ~_umask())
        os.replace(self.tmp, self.path)
        return self.path

    def discard(self) -> None:
        """Delete the temporary file (idempotent)."""
        with contextlib.suppress(OSError):
            os.unlink(self.tmp)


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
        If the folder is missing or not writable.
    """
    pending = PendingFile(path)
    try:
        yield pending.tmp
        pending.commit()
    except BaseException:
        pending.discard()
        raise
