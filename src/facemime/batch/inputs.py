"""What a batch runs on: files, folders, globs and list files, each with its output path.

Every input keeps its path relative to what named it: a folder's videos keep their place
under it (``corpus/s01/take2.mp4`` named by ``corpus`` is ``s01/take2``), a file named
alone or by a glob or a list file keeps its name. Two inputs that would write the same
outputs are an error before any work.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import UsageError
from ..tracking.frames import IMAGE_SUFFIXES

__all__ = ["BatchInput", "VIDEO_SUFFIXES", "expand_inputs"]

#: The suffixes a folder's videos are found by (its photos by IMAGE_SUFFIXES).
VIDEO_SUFFIXES = frozenset({".mp4", ".mov", ".avi", ".mkv", ".webm", ".wmv", ".mpg", ".mpeg",
                            ".m4v", ".flv", ".ts", ".mts", ".3gp"})


@dataclass(frozen=True)
class BatchInput:
    """One input and where its outputs go.

    Attributes
    ----------
    path : Path
        The file (it may be missing: the batch records that).
    name : str
        Its outputs' path under the output folder, without a suffix (``s01/take2``).
    """

    path: Path
    name: str


def _media(folder: Path) -> list[Path]:
    found = [p for p in folder.rglob("*") if p.is_file() and not p.name.startswith(".")
             and p.suffix.lower() in VIDEO_SUFFIXES | IMAGE_SUFFIXES]
    return sorted(found, key=lambda p: p.relative_to(folder).as_posix())


def _list_file(path: Path) -> list[str]:
    lines = path.read_text("utf-8").splitlines()
    entries = [line.strip() for line in lines if line.strip() and not line.startswith("#")]
    return [e if os.path.isabs(e) else str(path.parent / e) for e in entries]


def expand_inputs(specs: list[str]) -> list[BatchInput]:
    """The inputs that ``specs`` name, in order, each once.

    Parameters
    ----------
    specs : list of str
        Files, folders (their videos and photos, recursively), globs (``"*.mp4"``,
        ``"corpus/**/*.avi"``), or list files (``@list.txt``: a path a line, relative to
        the list; ``#`` starts a comment). A file that does not exist is kept: the batch
        records it as failed.

    Raises
    ------
    UsageError
        If nothing is named, a glob or folder matches nothing, or two inputs would write
        the same outputs.
    """
    out: list[BatchInput] = []
    for spec in specs:
        if spec.startswith("@"):
            listed = Path(spec[1:])
            if not listed.is_file():
                raise UsageError(f"no such list file: {spec[1:]!r}")
            out += [BatchInput(Path(p), Path(p).stem) for p in _list_file(listed)]
        elif Path(spec).is_dir():
            folder = Path(spec)
            files = _media(folder)
            if not files:
                raise UsageError(f"folder {spec!r} holds no video or photo")
            out += [BatchInput(p, p.relative_to(folder).with_suffix("").as_posix())
                    for p in files]
        elif glob.has_magic(spec):
            matches = sorted(Path(p) for p in glob.glob(spec, recursive=True)
                             if Path(p).is_file())
            if not matches:
                raise UsageError(f"{spec!r} matches no file")
            out += [BatchInput(p, p.stem) for p in matches]
        else:
            out.append(BatchInput(Path(spec), Path(spec).stem))
    if not out:
        raise UsageError("name at least one input")
    seen: dict[str, Path] = {}
    unique = []
    for item in out:
        if item.name in seen:
            if seen[item.name].resolve() == item.path.resolve():
                continue  # the same file named twice
            raise UsageError(f"{str(seen[item.name])!r} and {str(item.path)!r} would both "
                             f"write {item.name!r}: name their folder instead, so that each "
                             "keeps its relative path")
        seen[item.name] = item.path
        unique.append(item)
    return unique
