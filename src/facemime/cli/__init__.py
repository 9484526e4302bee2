"""The ``facemime`` command line: parse, call the library, map errors to exit codes.

Every error is one line on stderr, ``facemime: error: ...``; exit codes are 0 (done),
2 (bad usage or unreadable input), 3 (no face in any frame), 130 (interrupted), 143 and
129 (stopped by SIGTERM or SIGHUP, which are handled as Ctrl-C: everything half-written
is removed on the way out).

One module a group of commands (:mod:`.track`: track and overlay, :mod:`.fit`,
:mod:`.animate`: animate and demo, :mod:`.export`: export and view, :mod:`.models`,
:mod:`.live`, :mod:`.batch`),
each with ``add_parsers(sub, common)``; what they share is in :mod:`.common`.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Sequence

from .. import __version__
from ..errors import FacemimeError
from ..io.files import discard_pending
from . import animate, batch, export, fit, live, models, track
from .common import (
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    Parser,
    Stopped,
    common_options,
    error_message,
    log,
    logging_to_stderr,
    native_chatter_hidden,
    stop_signals_as_interrupts,
)

__all__ = ["main", "build_parser"]

#: The modules of the commands, in the order ``--help`` lists them.
COMMANDS = (track, fit, animate, models, export, live, batch)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``facemime``."""
    common = common_options()
    parser = Parser(
        prog="facemime",
        description="Performance-driven face animation with the CANDIDE-3 face mask.",
        epilog="Exit codes: 0 done, 2 bad usage or unreadable input, 3 no face found, "
               "130 interrupted.",
    )
    parser.add_argument("--version", action="version", version=f"facemime {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for module in COMMANDS:
        module.add_parsers(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``facemime`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    parser = build_parser()
    try:
        with stop_signals_as_interrupts():
            return _run(parser, argv)
    except Stopped as stop:  # a signal during the clean-up of another error
        discard_pending()
        sys.stderr.write(f"facemime: stopped by {signal.Signals(stop.signum).name}\n")
        return 128 + stop.signum


def _run(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    verbosity = 0
    try:
        args = parser.parse_args(argv)
        verbosity = getattr(args, "verbose", 0)
        run: Callable[[argparse.Namespace], int] | None = getattr(args, "run", None)
        if run is None:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        with native_chatter_hidden(verbosity), logging_to_stderr(verbosity):
            try:
                return run(args)
            except FacemimeError:
                if verbosity >= 2:
                    log.exception("traceback")
                raise
    except FacemimeError as exc:
        sys.stderr.write(f"facemime: error: {error_message(exc)}\n")
        return exc.exit_code
    except Stopped as stop:
        discard_pending()  # a file a signal came too early for the code to discard
        sys.stderr.write(f"facemime: stopped by {signal.Signals(stop.signum).name}\n")
        return 128 + stop.signum
    except KeyboardInterrupt:
        discard_pending()
        sys.stderr.write("facemime: interrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:
        if verbosity >= 2:
            raise
        sys.stderr.write(f"facemime: error: internal error: {type(exc).__name__}: {exc} "
                         "(run with -vv for details)\n")
        return EXIT_INTERNAL
