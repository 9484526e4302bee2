"""What the commands share: the parser, option groups, outputs, logging, progress, errors.

The commands parse, make the library's option objects (which check themselves), call
the library and report; the library's :class:`~facemime.errors.OptionError` names an
option by its parameter, and :func:`error_message` names it by the flag, from
:data:`FLAGS`.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..errors import FacemimeError, OptionError, UsageError

log = logging.getLogger("facemime")

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_NO_FACE = 3
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130

#: The flag of each library option that a command sets from one.
FLAGS = {
    "method": "--method",
    "neutral_frame": "--neutral-frame",
    "neutral_count": "--neutral-count",
    "neutral": "--neutral-from",
    "action_units": "--actions",
    "smoothing": "--smooth",
    "vertices": "--vertices",
    "mode": "--mode",
    "max_faces": "--max-faces",
    "fps": "--fps",
    "jobs": "--jobs",
    "frame": "--frame",
    "views": "--views",
    "size": "--size",
    "yaw": "--yaw",
    "renderer": "--renderer",
    "mouth": "--mouth",
    "still": "--still",
    "target": "--target",
    "head_motion": "--head-motion",
    "relative": "--relative",
    "port": "--port",
}


class Parser(argparse.ArgumentParser):
    """argparse, with usage errors as one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{message} (see '{self.prog} --help')")


def error_message(exc: FacemimeError) -> str:
    """The one line of an error, naming options by their flags."""
    return exc.spelled(FLAGS) if isinstance(exc, OptionError) else str(exc)


def common_options() -> argparse.ArgumentParser:
    """The parent parser of every command: the models, quiet and verbose."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--candide", metavar="PATH",
                        help="CANDIDE-3 model file (default: $FACEMIME_CANDIDE, the user "
                             "cache, or a download from the CANDIDE site)")
    common.add_argument("--landmarker", metavar="PATH",
                        help="MediaPipe face_landmarker.task (default: $FACEMIME_LANDMARKER, "
                             "the user cache, or a download from Google's address)")
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    common.add_argument("-v", "--verbose", action="count", default=0,
                        help="say more (-vv: debug output and tracebacks)")
    return common


def tracking_options(p: argparse.ArgumentParser) -> None:
    """--mode, --max-faces, --fps and --jobs: the fields of TrackOptions."""
    from ..tracking.tracker import TRACKER_MODES, TrackOptions

    defaults = TrackOptions()
    p.add_argument("--mode", choices=TRACKER_MODES, default=defaults.mode,
                   help="landmarker running mode (default auto: IMAGE for one still, "
                        "VIDEO otherwise)")
    p.add_argument("--max-faces", type=int, default=defaults.max_faces, metavar="N",
                   help="most faces to consider when several are in view (default "
                        f"{defaults.max_faces})")
    p.add_argument("--fps", type=float, metavar="FPS",
                   help="frame rate of an image sequence (default 25)")
    p.add_argument("--jobs", type=int, default=defaults.jobs, metavar="N",
                   help="track a video in N segments at once, one a core (default 1)")


def track_options(args: argparse.Namespace):
    """The TrackOptions of --mode, --max-faces, --fps and --jobs (checked)."""
    from ..tracking.tracker import TrackOptions

    return TrackOptions(mode=args.mode, max_faces=args.max_faces, fps=args.fps,
                        jobs=getattr(args, "jobs", 1))


def neutral_from_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--neutral-from", metavar="PHOTO|PERF.json",
                   help="pose method: calibrate from a separate neutral recording, as live "
                        "trackers do: a photo (or video, or track .npz) of the same face at "
                        "rest, tracked and fitted, or a PERF.json from 'fit'; its shape units "
                        "become the identity and its neutral action units the reference")


def output_file(text: str, suffixes: tuple[str, ...], what: str) -> Path:
    """An output that can be written and ends in one of ``suffixes``; ``what`` names it
    in the error (``fit output must end in .json, got 'x.txt'``)."""
    from ..io import check_writable

    out = check_writable(text)
    if out.suffix.lower() not in suffixes:
        raise UsageError(f"{what} must end in {' or '.join(suffixes)}, got {text!r}")
    return out


class Progress:
    """A tqdm bar on stderr driven by the library's ``progress(done, total)`` callback."""

    def __init__(self, description: str, *, enabled: bool):
        self.description = description
        self.enabled = enabled
        self._bar: Any = None  # a tqdm bar once the first frame is done

    def __call__(self, done: int, total: int | None) -> None:
        if not self.enabled or (total is not None and total <= 1):
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=self.description, unit="frame", leave=False,
                             file=sys.stderr, dynamic_ncols=True)
        self._bar.update(done - self._bar.n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


@contextlib.contextmanager
def progress(description: str, args: argparse.Namespace) -> Iterator[Progress]:
    """A :class:`Progress` bar for the length of a step, unless --quiet."""
    bar = Progress(description, enabled=not args.quiet)
    try:
        yield bar
    finally:
        bar.close()


class LineHandler(logging.Handler):
    """Log records as ``facemime: warning: ...`` lines on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = record.levelname.lower()
            prefix = "facemime: " if record.levelno < logging.WARNING else f"facemime: {level}: "
            text = record.getMessage()
            if record.exc_info:
                text += "\n" + logging.Formatter().formatException(record.exc_info)
            sys.stderr.write(f"{prefix}{text}\n")
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


@contextlib.contextmanager
def logging_to_stderr(verbosity: int) -> Iterator[None]:
    """Send the library's log records to stderr as lines, for the length of a command."""
    root = logging.getLogger("facemime")
    saved = (root.handlers[:], root.propagate, root.level)
    root.handlers[:] = [LineHandler()]
    root.propagate = False
    root.setLevel(logging.WARNING if verbosity <= 0 else
                  logging.INFO if verbosity == 1 else logging.DEBUG)
    try:
        yield
    finally:
        root.handlers[:], root.propagate = saved[0], saved[1]
        root.setLevel(saved[2])


@contextlib.contextmanager
def native_chatter_hidden(verbosity: int) -> Iterator[None]:
    """Hide what native libraries (MediaPipe, TFLite) print straight to fd 2.

    facemime's own messages and the progress bar still reach the terminal: sys.stderr
    is pointed at a duplicate of the original fd 2 while fd 2 goes to /dev/null. Only
    done when sys.stderr is the process's real stderr, and not with -vv.
    """
    try:
        real = sys.__stderr__ is not None and sys.stderr is sys.__stderr__ \
            and sys.stderr.fileno() == 2
    except (AttributeError, OSError, ValueError):
        real = False
    if verbosity >= 2 or not real:
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    ours = os.fdopen(saved, "w", buffering=1, encoding=sys.stderr.encoding,
                     errors="backslashreplace")
    previous = sys.stderr
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    os.close(devnull)
    sys.stderr = ours
    try:
        yield
    finally:
        ours.flush()
        os.dup2(saved, 2)
        sys.stderr = previous
        ours.close()


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where the program is, so that it unwinds as after
    Ctrl-C (temporary files and folders removed)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


#: The signals that stop the program as Ctrl-C does.
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP")
                     if hasattr(signal, name))


def _stop(signum: int, frame: object) -> None:
    raise Stopped(signum)


@contextlib.contextmanager
def stop_signals_as_interrupts() -> Iterator[None]:
    """While inside, SIGTERM and SIGHUP raise :class:`Stopped` (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {s: signal.signal(s, _stop) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)
