"""The exceptions facemime raises, and the exit code the command line gives each.

Every error a user can cause derives from :class:`FacemimeError`; the command line
turns one into a single line ``facemime: error: <message>`` on stderr and exits with
its :attr:`~FacemimeError.exit_code`. Messages say what was expected and what came.

Exit codes
----------
0
    Done.
2
    Bad usage or unreadable input: a missing file, something that is neither an
    image nor a video, a corrupt or wrong model file, an unwritable output.
3
    No face was found in any frame.
130
    Interrupted (Ctrl-C); nothing half-written is left behind.
143, 129
    Stopped by SIGTERM or SIGHUP (128 + the signal's number), cleaned up as after Ctrl-C.
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = [
    "FacemimeError",
    "UsageError",
    "OptionError",
    "InputError",
    "ModelError",
    "WfmFormatError",
    "DataError",
    "ModelNotFoundError",
    "NoFaceError",
    "OutputError",
]


class FacemimeError(Exception):
    """Base class of every error a user of facemime can cause."""

    exit_code: int = 2


class UsageError(FacemimeError, ValueError):
    """An option or argument has a value that cannot be used."""


class OptionError(UsageError):
    """An option has a value that cannot be used; the message names the option.

    The library names an option as its parameter (``neutral_count``); the command line
    names it as its flag (``--neutral-count``), with :meth:`spelled`.

    Parameters
    ----------
    template : str
        The message, with ``{0}``, ``{1}``, ... where the options' names go and
        ``{key}`` fields for ``values``.
    *options : str
        The options' parameter names, in the order of the template's fields.
    **values : object
        The other fields of the template (what was given, what is allowed), kept out of
        the template so that braces in them are not read as fields.

    Examples
    --------
    >>> error = OptionError("{0} must be >= 1, got {value}", "neutral_count", value=0)
    >>> str(error)
    'neutral_count must be >= 1, got 0'
    >>> error.spelled({"neutral_count": "--neutral-count"})
    '--neutral-count must be >= 1, got 0'
    """

    def __init__(self, template: str, *options: str, **values: object):
        self.template = template
        self.options = options
        self.values = values
        super().__init__(template.format(*options, **values))

    def spelled(self, names: Mapping[str, str]) -> str:
        """The message with each option named as ``names`` spells it (default: itself)."""
        return self.template.format(*(names.get(o, o) for o in self.options), **self.values)


class InputError(FacemimeError, OSError):
    """An input file is missing, unreadable, or not an image or video."""


class OutputError(FacemimeError, OSError):
    """An output path cannot be written (missing folder, no permission)."""


class ModelError(FacemimeError):
    """A model file is corrupt, of the wrong kind, or fails its checksum."""


class WfmFormatError(ModelError, ValueError):
    """A CANDIDE ``.wfm`` file does not follow the format.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    line : int, optional
        1-based line number where the problem is, if known.
    path : str, optional
        The file being read.
    """

    def __init__(self, message: str, *, line: int | None = None, path: str | None = None):
        self.line = line
        self.path = path
        self.reason = message
        where = path or "<wfm>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {message}")


class DataError(FacemimeError, ValueError):
    """A data file shipped in ``facemime/data`` is not valid TOML or breaks its schema.

    The files are part of the package, so this means a damaged install or an edited
    file; the message names the file, and the line and column or the key at fault.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    file : str
        The file's name (``pose_units.toml``) or path.
    line, column : int, optional
        1-based position of a TOML syntax error, where known.
    key : str, optional
        Dotted path of the offending key (``units.AUV0.lower``), where known.
    """

    def __init__(self, message: str, *, file: str, line: int | None = None,
                 column: int | None = None, key: str | None = None):
        self.file = file
        self.line = line
        self.column = column
        self.key = key
        self.reason = message
        where = file if key is None else f"{file}: {key}"
        super().__init__(f"{where}: {message}")


class ModelNotFoundError(ModelError):
    """No copy of a model could be found locally or downloaded."""


class NoFaceError(FacemimeError):
    """No face was found in any frame of the input."""

    exit_code = 3
