"""Correspondences between detector landmarks and CANDIDE-3 vertices, from data files.

A table is a TOML file in ``facemime/data`` (read by :func:`facemime.data.load_data`)
whose array ``points`` has one inline table a point::

    points = [
        { vertex = 20, landmark = 263, label = "left eye, outer corner" },
    ]

``vertex`` is the CANDIDE-3 vertex, ``landmark`` the detector's landmark index and
``label`` says what the point is (required). Comments and blank lines are free; no
vertex or landmark may be listed twice. Tables shipped:

``mediapipe_candide_paper``
    The report's 24 points (eyes, brows, nose, mouth) on MediaPipe's 478 landmarks.
``mediapipe_candide_dense``
    Every vertex with a reliable MediaPipe counterpart (:mod:`facemime.fitting.dense`
    derives it; :func:`format_correspondences` writes it).
``dlib68_candide``
    The same points on the 68-point iBUG/dlib annotation (0-based indices).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from .._arrays import readonly
from ..data import DataError, as_index, as_text, check_keys, load_data, toml_string

__all__ = ["Correspondences", "load_correspondences", "correspondences_from_data",
           "format_correspondences", "TABLES"]

TABLES = ("mediapipe_candide_paper", "mediapipe_candide_dense", "dlib68_candide")
_POINT_KEYS = ("vertex", "landmark", "label")


@dataclass(frozen=True, eq=False)
class Correspondences:
    """Pairs of (model vertex, landmark index), one per point.

    Attributes
    ----------
    name : str
        The table's name.
    vertices : (N,) ndarray of int64
        CANDIDE-3 vertex of each point.
    landmarks : (N,) ndarray of int64
        Detector landmark of each point.
    labels : tuple of str, length N
        What each point is.
    """

    name: str
    vertices: np.ndarray
    landmarks: np.ndarray
    labels: tuple[str, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", readonly(self.vertices, np.int64))
        object.__setattr__(self, "landmarks", readonly(self.landmarks, np.int64))
        object.__setattr__(self, "labels", tuple(self.labels))
        if not (len(self.vertices) == len(self.landmarks) == len(self.labels)):
            raise ValueError("vertices, landmarks and labels must have one entry per point")

    def __len__(self) -> int:
        return int(len(self.vertices))

    def rows_of(self, vertices: tuple[int, ...]) -> np.ndarray:
        """Row indices of the given model vertices (each must be in the table)."""
        where = {int(v): i for i, v in enumerate(self.vertices)}
        missing = [v for v in vertices if v not in where]
        if missing:
            raise KeyError(f"table {self.name!r} has no row for CANDIDE vertices {missing}")
        return np.array([where[v] for v in vertices], dtype=np.int64)


def correspondences_from_data(data: Mapping[str, Any], name: str = "<table>"
                              ) -> Correspondences:
    """A correspondence table from the tables of its TOML file (see the module's format).

    Parameters
    ----------
    data : mapping
        As :func:`facemime.data.load_data` gives it.
    name : str
        The table's name; the file is ``<name>.toml``.

    Raises
    ------
    DataError
        On a missing or unknown key, a value of the wrong type, or a vertex or landmark
        listed twice; the message names the file and the point (``points[3]``).
    """
    file = f"{name}.toml"
    check_keys(data, file, "", required=("points",))
    points = data["points"]
    if not isinstance(points, list) or not points:
        raise DataError("must be a non-empty array of points", file=file, key="points")
    vertices: list[int] = []
    landmarks: list[int] = []
    labels: list[str] = []
    for i, point in enumerate(points):
        key = f"points[{i}]"
        if not isinstance(point, dict):
            raise DataError("must be { vertex = .., landmark = .., label = .. }", file=file,
                            key=key)
        check_keys(point, file, key, required=_POINT_KEYS)
        v = as_index(point["vertex"], file, f"{key}.vertex")
        lm = as_index(point["landmark"], file, f"{key}.landmark")
        if v in vertices:
            raise DataError(f"vertex {v} is listed twice", file=file, key=key)
        if lm in landmarks:
            raise DataError(f"landmark {lm} is listed twice", file=file, key=key)
        vertices.append(v)
        landmarks.append(lm)
        labels.append(as_text(point["label"], file, f"{key}.label"))
    return Correspondences(name, np.array(vertices), np.array(landmarks), tuple(labels))


@cache
def load_correspondences(name: str) -> Correspondences:
    """Load a table shipped in ``facemime/data`` by name (see :data:`TABLES`)."""
    if name not in TABLES:
        raise KeyError(f"no correspondence table {name!r}; expected one of {', '.join(TABLES)}")
    return correspondences_from_data(load_data(name), name)


def format_correspondences(table: Correspondences, header: str) -> str:
    """The TOML text of a correspondence data file: ``header`` as comment lines, then the
    ``points`` array, one row a point (what :func:`correspondences_from_data` reads)."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    lines += ["", "points = ["]
    lines += [f"    {{ vertex = {f'{v},':<4} landmark = {f'{lm},':<4} label = "
              f"{toml_string(label)} }}," for v, lm, label in
              zip(table.vertices, table.landmarks, table.labels, strict=True)]
    lines.append("]")
    return "\n".join(lines) + "\n"
