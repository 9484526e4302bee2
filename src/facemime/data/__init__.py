"""The data files facemime ships, and the one loader that reads them.

Every table of the package (correspondences, unit bounds, smoothing, regions, CANDIDE's
named vertices) is a TOML file here, ``facemime/data/<name>.toml``, whose comments say
why each row is there. :func:`load_data` reads one into a dict (``tomllib``; ``tomli``
on Python 3.10), once; a file that is not valid TOML raises
:class:`~facemime.errors.DataError` with the file's name and the line and column.

The dict is all this module knows: each reader validates its own schema (the keys, their
types, the names it knows) with the small checks below, which raise the same error with
the file and the dotted key at fault:

:func:`check_keys`
    A table has the keys it must and no others.
:func:`as_number`, :func:`as_text`, :func:`as_table`, :func:`as_index`, :func:`as_indices`
    A value of the right type (a TOML integer is a number too; a boolean is never one).

:func:`toml_string` writes a string as TOML for the tools that write a data file.
"""

from __future__ import annotations

import copy
import re
import sys
from collections.abc import Iterable, Mapping
from functools import cache
from importlib import resources
from typing import Any

from ..errors import DataError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["DataError", "load_data", "parse_data", "data_names", "check_keys", "as_number",
           "as_text", "as_table", "as_index", "as_indices", "toml_string"]

_NAME = re.compile(r"^[a-z0-9_]+$")
_POSITION = re.compile(r"\(at line (\d+), column (\d+)\)")


def parse_data(source: str, file: str) -> dict[str, Any]:
    """The tables of a TOML text.

    Parameters
    ----------
    source : str
        The file's text.
    file : str
        Its name or path, for the error message.

    Raises
    ------
    DataError
        If the text is not TOML; the message (and the error's ``line`` and ``column``)
        say where.
    """
    try:
        return tomllib.loads(source)
    except tomllib.TOMLDecodeError as err:
        line, column = getattr(err, "lineno", None), getattr(err, "colno", None)
        if line is None and (m := _POSITION.search(str(err))):
            line, column = int(m.group(1)), int(m.group(2))
        raise DataError(f"not valid TOML: {err}", file=file, line=line,
                        column=column) from err


def data_names() -> tuple[str, ...]:
    """The names of the shipped data files (without ``.toml``), sorted."""
    return tuple(sorted(p.name[:-5] for p in resources.files(__name__).iterdir()
                        if p.name.endswith(".toml")))


@cache
def _parsed(name: str) -> dict[str, Any]:
    if not _NAME.match(name):
        raise DataError("a data file's name is lower-case letters, digits and _",
                        file=f"{name}.toml")
    path = resources.files(__name__).joinpath(f"{name}.toml")
    if not path.is_file():
        raise DataError(f"no such data file; shipped: {', '.join(data_names())}",
                        file=f"{name}.toml")
    return parse_data(path.read_text("utf-8"), f"{name}.toml")


def load_data(name: str) -> dict[str, Any]:
    """The tables of ``facemime/data/<name>.toml``.

    Parameters
    ----------
    name : str
        The file's name without ``.toml`` (``pose_units``).

    Returns
    -------
    dict
        As ``tomllib`` reads it; a fresh copy each call (the file is read once).

    Raises
    ------
    DataError
        If no such file is shipped, or it is not TOML.
    """
    return copy.deepcopy(_parsed(name))


# -- schema checks ------------------------------------------------------------------
def check_keys(mapping: Mapping[str, Any], file: str, key: str, *,
               required: Iterable[str] = (), optional: Iterable[str] = ()) -> None:
    """Raise unless ``mapping`` has every ``required`` key and no key outside both.

    ``key`` is the mapping's own dotted path in the file (``""`` for the whole file).
    """
    required = tuple(required)
    known = set(required) | set(optional)
    missing = [k for k in required if k not in mapping]
    if missing:
        raise DataError(f"lacks {', '.join(missing)}", file=file, key=key or None)
    unknown = [k for k in mapping if k not in known]
    if unknown:
        raise DataError(f"has unknown {', '.join(unknown)}; expected "
                        f"{', '.join(sorted(known))}", file=file, key=key or None)


def _got(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def as_number(value: Any, file: str, key: str) -> float:
    """``value`` as a float: a TOML float or integer (not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DataError(f"must be a number, got {_got(value)}", file=file, key=key)
    return float(value)


def as_text(value: Any, file: str, key: str, *, empty: bool = False) -> str:
    """``value``, a string (non-blank unless ``empty``)."""
    if not isinstance(value, str) or not (empty or value.strip()):
        raise DataError(f"must be a {'' if empty else 'non-empty '}string, got {_got(value)}",
                        file=file, key=key)
    return value


def as_table(value: Any, file: str, key: str) -> dict[str, Any]:
    """``value``, a TOML table."""
    if not isinstance(value, dict):
        raise DataError(f"must be a table, got {_got(value)}", file=file, key=key)
    return value


def as_index(value: Any, file: str, key: str) -> int:
    """``value``, an index: an integer >= 0."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise DataError(f"must be an integer >= 0, got {_got(value)}", file=file, key=key)
    return value


def as_indices(value: Any, file: str, key: str, *, length: int | None = None
                ) -> tuple[int, ...]:
    """``value``, an array of indices (integers >= 0), as a tuple; of ``length`` if given."""
    if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value):
        raise DataError(f"must be an array of integers >= 0, got {_got(value)}",
                        file=file, key=key)
    if length is not None and len(value) != length:
        raise DataError(f"must have {length} entries, got {len(value)}", file=file, key=key)
    return tuple(value)


def toml_string(value: str) -> str:
    """``value`` as a TOML basic string, quoted, with the characters TOML forbids escaped."""
    out = []
    for char in value:
        if char in '"\\':
            out.append("\\" + char)
        elif (ord(char) < 0x20 and char != "\t") or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04X}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'
