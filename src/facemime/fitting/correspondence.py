"""Correspondences between detector landmarks and CANDIDE-3 vertices, from data files.

A table is a text file in ``facemime/data`` with one row a point::

    20 = 263   # left eye, outer corner

that is, ``candide_vertex = landmark_index  # what the point is``. Comments and blank
lines are free; every row must carry a comment naming the point. Tables shipped:

``mediapipe_candide_paper``
    The report's 24 points (eyes, brows, nose, mouth) on MediaPipe's 478 landmarks.
``dlib68_candide``
    The same points on the 68-point iBUG/dlib annotation (0-based indices).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache
from importlib import resources

import numpy as np

from .._arrays import readonly

__all__ = ["Correspondences", "load_correspondences", "TABLES"]

TABLES = ("mediapipe_candide_paper", "mediapipe_candide_dense", "dlib68_candide")
_ROW_RE = re.compile(r"^\s*(\d+)\s*=\s*(\d+)\s*#\s*(\S.*?)\s*$")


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


def parse_correspondences(text: str, name: str = "<table>") -> Correspondences:
    """Parse the text of a correspondence table.

    Raises
    ------
    ValueError
        On a row that is not ``vertex = landmark  # comment``, or a vertex or landmark
        listed twice; the message names the line.
    """
    vertices, landmarks, labels = [], [], []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        m = _ROW_RE.match(stripped)
        if not m:
            raise ValueError(f"{name}:{number}: expected 'vertex = landmark  # what it is', "
                             f"got {stripped!r}")
        v, lm = int(m.group(1)), int(m.group(2))
        if v in vertices:
            raise ValueError(f"{name}:{number}: vertex {v} is listed twice")
        if lm in landmarks:
            raise ValueError(f"{name}:{number}: landmark {lm} is listed twice")
        vertices.append(v)
        landmarks.append(lm)
        labels.append(m.group(3))
    return Correspondences(name, np.array(vertices), np.array(landmarks), tuple(labels))


@cache
def load_correspondences(name: str) -> Correspondences:
    """Load a table shipped in ``facemime/data`` by name (see :data:`TABLES`)."""
    if name not in TABLES:
        raise KeyError(f"no correspondence table {name!r}; expected one of {', '.join(TABLES)}")
    text = resources.files("facemime.data").joinpath(f"{name}.txt").read_text("utf-8")
    return parse_correspondences(text, name)
