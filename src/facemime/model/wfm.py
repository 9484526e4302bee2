"""Reading and writing CANDIDE ``.wfm`` files.

The ``.wfm`` format (Ahlberg 2001, section 3) is Latin-1 text in sections, each
headed by a comment line and holding a count followed by that many data lines::

    # VERTEX LIST:          n, then n lines "x y z"
    # FACE LIST:            n, then n lines "i j k" (0-based vertex indices)
    # ANIMATION UNITS LIST: n, then n units, each: its name in comment lines,
                            m, then m lines "vertex dx dy dz"
    # SHAPE UNITS LIST:     the same, for the shape units
    # ANIMATION PARAMETERS: n, then n lines "unit value"
    # SHAPE PARAMETERS:     n, then n lines "unit value"
    # TEXTURE:              n, then n lines "u v"
    # GLOBAL MOTION:        3 lines: rotation, scale and translation (x y z each)
    # END OF FILE

A unit's name is the first comment line before its count (``# AUV11 Jaw drop
(AU26/27)``, ``# FAP 3 open_jaw``, ``# Head height``); a FAP unit's second comment line
is its FAPU tag (``# MNS``). Ids are normalised: ``AUV11``, ``FAP3``, and ``SU0``..
``SU13`` in file order for the shape units.

:func:`read_wfm` reports malformed input as :class:`~facemime.errors.WfmFormatError`
naming the line and what was expected there. :func:`write_wfm` writes a file that
reads back to equal values.
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, WfmFormatError
from .candide import CandideModel

__all__ = ["read_wfm", "parse_wfm", "write_wfm", "format_wfm"]

ENCODING = "latin-1"

_SECTIONS = (
    "VERTEX LIST",
    "FACE LIST",
    "ANIMATION UNITS LIST",
    "SHAPE UNITS LIST",
    "ANIMATION PARAMETERS",
    "SHAPE PARAMETERS",
    "TEXTURE",
    "GLOBAL MOTION",
)
_SECTION_RE = re.compile(r"^#\s*([A-Z ]+?)\s*:\s*$", re.IGNORECASE)
_ACTION_NAME_RE = re.compile(r"^(AUV|AU|FAP)\s*([0-9]{1,9})(?:\s+(.*))?$", re.IGNORECASE)
_FAPU_RE = re.compile(r"^[A-Z]{1,8}$")
_VERSION_RE = re.compile(r"Candide-?\s*(\d+(?:\.\d+)+)", re.IGNORECASE)


#: Most characters of a line an error message quotes (a binary file has long "lines").
SHOWN = 60


def _shown(text: str) -> str:
    """``text`` quoted for an error message, cut to :data:`SHOWN` characters."""
    return repr(text if len(text) <= SHOWN else text[:SHOWN] + "...")


@dataclass(frozen=True)
class _Line:
    number: int  # 1-based
    text: str  # stripped


class _Cursor:
    """Walks the data lines of a file, remembering the comments passed on the way."""

    def __init__(self, text: str, path: str | None):
        self.path = path
        # Only \n, \r\n and \r end a line: str.splitlines() would also split at Latin-1
        # controls such as \x85 (NEL) or \x0c inside a comment.
        raw_lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
        if raw_lines and raw_lines[-1] == "":
            raw_lines.pop()
        self._lines = [_Line(i + 1, raw.strip()) for i, raw in enumerate(raw_lines)]
        self._pos = 0
        self.comments: list[_Line] = []

    def error(self, message: str, line: int | None = None) -> WfmFormatError:
        if line is None:
            line = self._lines[self._pos].number if self._pos < len(self._lines) else None
            if line is None:
                line = len(self._lines) + 1 if self._lines else 1
        return WfmFormatError(message, line=line, path=self.path)

    def expect_section(self, title: str) -> None:
        while self._pos < len(self._lines):
            line = self._lines[self._pos]
            self._pos += 1
            if not line.text:
                continue
            if not line.text.startswith("#"):
                raise self.error(f"expected the section header '# {title}:', got "
                                 f"{_shown(line.text)}", line.number)
            m = _SECTION_RE.match(line.text)
            if m and m.group(1).upper() == title:
                self.comments = []
                return
            if m and m.group(1).upper() in _SECTIONS:
                raise self.error(
                    f"expected the section header '# {title}:', got '# {m.group(1).upper()}:'",
                    line.number,
                )
        raise self.error(f"unexpected end of file, expected the section header '# {title}:'")

    def next_data(self, what: str) -> _Line:
        """The next non-blank, non-comment line; comments on the way go to ``comments``."""
        while self._pos < len(self._lines):
            line = self._lines[self._pos]
            self._pos += 1
            if not line.text:
                continue
            if line.text.startswith("#"):
                m = _SECTION_RE.match(line.text)
                if m and m.group(1).upper() in _SECTIONS + ("END OF FILE",):
                    raise self.error(f"expected {what}, got the section header {_shown(line.text)}",
                                     line.number)
                self.comments.append(line)
                continue
            return line
        raise self.error(f"unexpected end of file, expected {what}")

    def take_comments(self) -> list[_Line]:
        out, self.comments = self.comments, []
        return out

    def rest(self) -> Iterator[_Line]:
        while self._pos < len(self._lines):
            yield self._lines[self._pos]
            self._pos += 1


def _numbers(cur: _Cursor, line: _Line, kinds: str, what: str) -> list[float | int]:
    """Parse one data line holding exactly ``len(kinds)`` numbers ('i' int, 'f' float)."""
    fields = line.text.split()
    if len(fields) != len(kinds):
        raise cur.error(f"expected {what} ({len(kinds)} numbers), got {_shown(line.text)}",
                        line.number)
    out: list[float | int] = []
    for field, kind in zip(fields, kinds, strict=True):
        try:
            value: float | int = int(field) if kind == "i" else float(field)
        except ValueError:
            number = "an integer" if kind == "i" else "a number"
            raise cur.error(f"expected {number} in {what}, got {_shown(field)}",
                            line.number) from None
        if kind == "f" and not np.isfinite(value):
            raise cur.error(f"expected a finite number in {what}, got {_shown(field)}", line.number)
        out.append(value)
    return out


def _rows(cur: _Cursor, n: int, kinds: str, what: str, fields: str) -> np.ndarray:
    """``n`` data lines of ``len(kinds)`` numbers each, e.g. the vertex list."""
    rows = []
    for i in range(n):
        line = cur.next_data(f"{what} {i} '{fields}'")
        rows.append(_numbers(cur, line, kinds, f"{what} {i}"))
    dtype = np.int64 if "i" in kinds else np.float64
    return np.array(rows, dtype=dtype).reshape(n, len(kinds))


def _count(cur: _Cursor, what: str) -> int:
    line = cur.next_data(f"the number of {what}")
    (n,) = _numbers(cur, line, "i", f"the number of {what}")
    if n < 0:
        raise cur.error(f"expected a non-negative number of {what}, got {n}", line.number)
    return int(n)


def _index(cur: _Cursor, line: _Line, value: int, limit: int, what: str) -> int:
    if not 0 <= value < limit:
        raise cur.error(f"expected {what} in [0, {limit - 1}], got {value}", line.number)
    return value


def _read_units(
    cur: _Cursor, n_vertices: int, kind: str
) -> tuple[np.ndarray, list[str], list[str], list[str | None]]:
    n_units = _count(cur, f"{kind} units")
    # Allocated unit by unit, as read: a huge count must end in a format error at the
    # end of the file, not in np.zeros raising MemoryError or ValueError.
    units: list[np.ndarray] = []
    ids: list[str] = []
    names: list[str] = []
    fapus: list[str | None] = []
    for u in range(n_units):
        count_line = cur.next_data(f"the number of vertices of {kind} unit {u}")
        comments = [c.text.lstrip("#").strip() for c in cur.take_comments()]
        comments = [c for c in comments if c]
        unit_id, name, fapu = _unit_label(comments, u, kind)
        (m,) = _numbers(cur, count_line, "i", f"the number of vertices of {kind} unit {unit_id}")
        if m < 0:
            raise cur.error(f"expected a non-negative vertex count, got {m}", count_line.number)
        seen: set[int] = set()
        unit = np.zeros((n_vertices, 3))
        for _ in range(int(m)):
            line = cur.next_data(f"a displacement 'vertex dx dy dz' of {kind} unit {unit_id}")
            v, dx, dy, dz = _numbers(cur, line, "ifff", f"a displacement of {unit_id}")
            v = _index(cur, line, int(v), n_vertices, "a vertex index")
            if v in seen:
                raise cur.error(f"expected each vertex once per unit, but vertex {v} is listed "
                                f"twice in {kind} unit {unit_id}", line.number)
            seen.add(v)
            unit[v] = (dx, dy, dz)
        units.append(unit)
        ids.append(unit_id)
        names.append(name)
        fapus.append(fapu)
    duplicated = {i for i in ids if ids.count(i) > 1}
    if duplicated:
        repeated = ", ".join(sorted(duplicated))
        raise cur.error(f"expected unique {kind} unit ids; repeated: {repeated}")
    stacked = np.stack(units) if units else np.zeros((0, n_vertices, 3))
    return stacked, ids, names, fapus


def _unit_label(comments: list[str], u: int, kind: str) -> tuple[str, str, str | None]:
    """Id, full name and FAPU tag of a unit from the comment lines above it."""
    if kind == "shape":
        return f"SU{u}", comments[-1] if comments else "", None
    # The label is the last comment that names a unit: notes such as
    # "FAPs not implemented:" may stand between units.
    for i in range(len(comments) - 1, -1, -1):
        m = _ACTION_NAME_RE.match(comments[i])
        if m:
            prefix, number, name = m.group(1).upper(), int(m.group(2)), (m.group(3) or "").strip()
            fapu = None
            if i + 1 < len(comments) and _FAPU_RE.match(comments[i + 1]):
                fapu = comments[i + 1]
            return f"{prefix}{number}", name, fapu
    return f"AU{u}", comments[-1] if comments else "", None


def _read_parameters(cur: _Cursor, n_units: int, kind: str) -> np.ndarray:
    n = _count(cur, f"{kind} parameters")
    values = np.zeros(n_units)
    for _ in range(n):
        line = cur.next_data(f"a {kind} parameter 'unit value'")
        unit, value = _numbers(cur, line, "if", f"a {kind} parameter")
        values[_index(cur, line, int(unit), n_units, f"a {kind} unit index")] = value
    cur.take_comments()
    return values


def parse_wfm(text: str, *, path: str | None = None, sha256: str | None = None) -> CandideModel:
    """Parse the text of a ``.wfm`` file.

    Parameters
    ----------
    text : str
        The whole file, decoded (the format is Latin-1).
    path : str, optional
        Named in error messages.
    sha256 : str, optional
        Recorded on the model.

    Returns
    -------
    CandideModel

    Raises
    ------
    WfmFormatError
        On anything that does not follow the format; the message names the line and
        what was expected there.
    """
    cur = _Cursor(text, path)
    header: list[str] = []
    # Header: comments up to the vertex list.
    for line in cur.rest():
        m = _SECTION_RE.match(line.text)
        if m and m.group(1).upper() == "VERTEX LIST":
            break
        if line.text and not line.text.startswith("#"):
            raise cur.error(f"expected a comment or '# VERTEX LIST:', got {_shown(line.text)}",
                            line.number)
        header.append(line.text[1:] if line.text.startswith("#") else line.text)
    while header and not header[-1].strip():
        header.pop()
    version_match = _VERSION_RE.search(header[0]) if header else None
    version = version_match.group(1) if version_match else ""

    cur.expect_section("VERTEX LIST")
    n_vertices = _count(cur, "vertices")
    vertices = _rows(cur, n_vertices, "fff", "vertex", "x y z")

    cur.expect_section("FACE LIST")
    n_faces = _count(cur, "faces")
    face_rows = []
    for i in range(n_faces):
        line = cur.next_data(f"face {i} 'i j k'")
        idx = _numbers(cur, line, "iii", f"face {i}")
        face_rows.append([_index(cur, line, int(j), n_vertices, f"a vertex index of face {i}")
                          for j in idx])
    triangles = np.array(face_rows, dtype=np.int64).reshape(n_faces, 3)

    cur.expect_section("ANIMATION UNITS LIST")
    action_units, au_ids, au_names, au_fapu = _read_units(cur, n_vertices, "action")
    cur.expect_section("SHAPE UNITS LIST")
    shape_units, _, su_names, _ = _read_units(cur, n_vertices, "shape")
    su_ids = [f"SU{i}" for i in range(len(su_names))]

    cur.expect_section("ANIMATION PARAMETERS")
    animation_parameters = _read_parameters(cur, len(au_ids), "animation")
    cur.expect_section("SHAPE PARAMETERS")
    shape_parameters = _read_parameters(cur, len(su_ids), "shape")

    cur.expect_section("TEXTURE")
    texture = _rows(cur, _count(cur, "texture coordinates"), "ff", "texture coordinate", "u v")

    cur.expect_section("GLOBAL MOTION")
    motion = np.zeros((3, 3))
    for i, what in enumerate(("the global rotation", "the global scale", "the global translation")):
        line = cur.next_data(f"{what} 'x y z'")
        motion[i] = _numbers(cur, line, "fff", what)
    for line in cur.rest():
        if line.text and not line.text.startswith("#"):
            raise cur.error(f"expected the end of the file, got {_shown(line.text)}", line.number)

    return CandideModel(
        vertices=vertices,
        triangles=triangles,
        action_units=action_units,
        action_unit_ids=tuple(au_ids),
        action_unit_names=tuple(au_names),
        action_unit_fapu=tuple(au_fapu),
        shape_units=shape_units,
        shape_unit_ids=tuple(su_ids),
        shape_unit_names=tuple(su_names),
        animation_parameters=animation_parameters,
        shape_parameters=shape_parameters,
        texture_coordinates=texture,
        global_rotation=motion[0],
        global_scale=motion[1],
        global_translation=motion[2],
        header=tuple(header),
        version=version,
        sha256=sha256,
    )


def read_wfm(path: str | os.PathLike[str]) -> CandideModel:
    """Read a CANDIDE ``.wfm`` file.

    Parameters
    ----------
    path : path-like
        The file (Latin-1 text).

    Returns
    -------
    CandideModel
        With :attr:`~CandideModel.sha256` set to the file's checksum.

    Raises
    ------
    InputError
        If the file cannot be read.
    WfmFormatError
        If it is not a well-formed ``.wfm`` file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read CANDIDE model {str(path)!r}: {exc.strerror or exc}") from exc
    if b"\x00" in data[:4096]:
        raise WfmFormatError("expected Latin-1 text, got binary data", line=1, path=str(path))
    return parse_wfm(data.decode(ENCODING), path=str(path), sha256=hashlib.sha256(data).hexdigest())


def _num(value: float) -> str:
    """The shortest text that reads back to exactly ``value``."""
    return np.format_float_positional(float(value), trim="-", unique=True)


def _unit_rows(unit: np.ndarray) -> list[str]:
    rows = np.flatnonzero(np.any(unit != 0, axis=1))
    return [f"{v} " + " ".join(_num(x) for x in unit[v]) for v in rows]


def format_wfm(model: CandideModel) -> str:
    """The text of a ``.wfm`` file holding ``model``; see :func:`write_wfm`."""
    out: list[str] = [f"#{h}" if h else "#" for h in model.header]
    out += ["", "# VERTEX LIST:", str(model.n_vertices)]
    out += [" ".join(_num(x) for x in v) for v in model.vertices]
    out += ["", "# FACE LIST:", str(model.n_triangles)]
    out += [" ".join(str(int(i)) for i in t) for t in model.triangles]
    out += ["", "# ANIMATION UNITS LIST:", str(model.n_action_units), ""]
    for k, unit_id in enumerate(model.action_unit_ids):
        out.append(f"# {unit_id} {model.action_unit_names[k]}".rstrip())
        if model.action_unit_fapu[k]:
            out.append(f"# {model.action_unit_fapu[k]}")
        rows = _unit_rows(model.action_units[k])
        out += [str(len(rows)), *rows, ""]
    out += ["# SHAPE UNITS LIST:", str(model.n_shape_units), ""]
    for k, name in enumerate(model.shape_unit_names):
        if name:
            out.append(f"# {name}")
        rows = _unit_rows(model.shape_units[k])
        out += [str(len(rows)), *rows, ""]
    for title, values in (
        ("ANIMATION PARAMETERS", model.animation_parameters),
        ("SHAPE PARAMETERS", model.shape_parameters),
    ):
        nonzero = np.flatnonzero(values)
        out += [f"# {title}:", str(len(nonzero))]
        out += [f"{i} {_num(values[i])}" for i in nonzero]
        out.append("")
    out += ["# TEXTURE:", str(len(model.texture_coordinates))]
    out += [" ".join(_num(x) for x in uv) for uv in model.texture_coordinates]
    out += ["", "# GLOBAL MOTION:"]
    for vec in (model.global_rotation, model.global_scale, model.global_translation):
        out.append(" ".join(_num(x) for x in vec))
    out += ["", "# END OF FILE", ""]
    return "\n".join(out)


def write_wfm(model: CandideModel, path: str | os.PathLike[str]) -> None:
    """Write ``model`` as a ``.wfm`` file (Latin-1), atomically.

    Reading the file back with :func:`read_wfm` gives a model with equal arrays, ids,
    names and FAPU tags. Rows of a unit whose displacement is zero are not written.

    Parameters
    ----------
    model : CandideModel
    path : path-like
    """
    from ..io import atomic_output

    with atomic_output(path) as tmp:
        Path(tmp).write_bytes(format_wfm(model).encode(ENCODING))
