"""CANDIDE-3's named vertices, from ``data/candide_vertices.toml``.

The code takes the mask's vertex numbers from here only: the eyes' parts (corners, lid
margins, crease, the lower lid band and the eyeball quad, as :class:`Eye`), the inner lip
loop and the pairs across it, the outer mouth corners, the nose tip and the chin. The
data file says what each vertex is and why it is named; this module reads it once, at
import (:func:`named_vertices_from_data` checks its schema), and exposes the names as
constants of plain ints and tuples:

=========================  =====================================================
:data:`EYES`               ``(left, right)`` :class:`Eye`
:data:`LEFT_EYE_CORNERS`   ``(outer, inner)`` of the subject's left eye (x > 0)
:data:`RIGHT_EYE_CORNERS`  ``(outer, inner)`` of the right eye
:data:`OUTER_EYE_CORNERS`  ``(left, right)`` outer corners
:data:`MOUTH_LOOP`         the inner lip loop, 8 vertices from the left corner
:data:`INNER_LIP_LEFT`     ``(upper, lower)`` inner lips left of the midline
:data:`INNER_LIP_MIDLINE`  ``(upper, lower)`` on the midline
:data:`INNER_LIP_RIGHT`    ``(upper, lower)`` right of the midline
:data:`MOUTH_CORNERS`      ``(left, right)`` outer lip corners
:data:`NOSE_TIP`           the nose tip
:data:`CHIN`               the chin
=========================  =====================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..data import DataError, as_index, as_indices, as_table, check_keys, load_data

__all__ = ["Eye", "NamedVertices", "named_vertices_from_data", "NAMED", "EYES",
           "LEFT_EYE_CORNERS", "RIGHT_EYE_CORNERS", "OUTER_EYE_CORNERS", "MOUTH_LOOP",
           "INNER_LIP_LEFT", "INNER_LIP_MIDLINE", "INNER_LIP_RIGHT", "MOUTH_CORNERS",
           "NOSE_TIP", "CHIN", "LOOP_LENGTH"]

FILE = "candide_vertices.toml"
_EYE_PARTS = ("corners", "upper", "lower", "crease", "below", "eyeball")
_MOUTH_KEYS = ("loop", "inner_left", "inner_midline", "inner_right", "corners")
_MIDLINE_KEYS = ("nose_tip", "chin")
#: Vertices in the inner lip loop (its corners are entries 0 and 4, the midline 2 and 6).
LOOP_LENGTH = 8


@dataclass(frozen=True)
class Eye:
    """The vertices of one eye of CANDIDE-3 (see ``data/candide_vertices.toml``).

    Attributes
    ----------
    side : str
        ``left`` or ``right``, the subject's own.
    outer, inner : int
        The corners.
    upper, lower, crease, below : tuple of int
        Upper-lid margin, lower-lid margin, lid crease and the lower lid band's lower
        edge, one vertex a column, outer to inner.
    eyeball : tuple of int
        The eyeball quad behind the margins.
    """

    side: str
    outer: int
    inner: int
    upper: tuple[int, ...]
    lower: tuple[int, ...]
    crease: tuple[int, ...]
    below: tuple[int, ...]
    eyeball: tuple[int, ...]

    @property
    def margin(self) -> tuple[int, ...]:
        """The upper lid's edge from corner to corner: outer, upper margin, inner."""
        return (self.outer, *self.upper, self.inner)

    @property
    def fold(self) -> tuple[int, ...]:
        """The crease from corner to corner: outer, crease, inner."""
        return (self.outer, *self.crease, self.inner)


@dataclass(frozen=True)
class NamedVertices:
    """Every named vertex of the data file (the module's constants, together).

    Attributes
    ----------
    eyes : tuple of Eye
        Left, right.
    mouth_loop : tuple of int
        The inner lip loop: left corner, upper lip (left, middle, right), right corner,
        lower lip (right, middle, left).
    inner_lip_left, inner_lip_midline, inner_lip_right : tuple of int
        ``(upper, lower)`` inner-lip vertices across the opening.
    mouth_corners : tuple of int
        The outer lip corners, left then right.
    nose_tip, chin : int
    """

    eyes: tuple[Eye, Eye]
    mouth_loop: tuple[int, ...]
    inner_lip_left: tuple[int, ...]
    inner_lip_midline: tuple[int, ...]
    inner_lip_right: tuple[int, ...]
    mouth_corners: tuple[int, ...]
    nose_tip: int
    chin: int


def _eye(data: Mapping[str, Any], side: str, file: str) -> Eye:
    key = f"eyes.{side}"
    check_keys(as_table(data, file, key), file, key, required=_EYE_PARTS)
    outer, inner = as_indices(data["corners"], file, f"{key}.corners", length=2)
    upper, lower, crease, below = (as_indices(data[p], file, f"{key}.{p}")
                                   for p in _EYE_PARTS[1:5])
    if not upper or not len(upper) == len(lower) == len(crease) == len(below):
        raise DataError("needs one vertex a column in each of upper, lower, crease and below",
                        file=file, key=key)
    eyeball = as_indices(data["eyeball"], file, f"{key}.eyeball")
    return Eye(side, outer, inner, upper, lower, crease, below, eyeball)


def named_vertices_from_data(data: Mapping[str, Any], file: str = FILE) -> NamedVertices:
    """The named vertices of a file like ``data/candide_vertices.toml``.

    Raises
    ------
    DataError
        On a missing or unknown key, a value that is not a vertex (an integer >= 0) or an
        array of them of the right length, or an inner-lip pair outside the loop.
    """
    check_keys(data, file, "", required=("eyes", "mouth", "midline"))
    eyes = as_table(data["eyes"], file, "eyes")
    check_keys(eyes, file, "eyes", required=("left", "right"))
    mouth = as_table(data["mouth"], file, "mouth")
    check_keys(mouth, file, "mouth", required=_MOUTH_KEYS)
    loop = as_indices(mouth["loop"], file, "mouth.loop", length=LOOP_LENGTH)
    lips = [as_indices(mouth[k], file, f"mouth.{k}", length=2) for k in _MOUTH_KEYS[1:4]]
    for name, pair in zip(_MOUTH_KEYS[1:4], lips, strict=True):
        if not set(pair) <= set(loop):
            raise DataError(f"{pair} must lie on the loop {loop}", file=file,
                            key=f"mouth.{name}")
    midline = as_table(data["midline"], file, "midline")
    check_keys(midline, file, "midline", required=_MIDLINE_KEYS)
    return NamedVertices(
        eyes=(_eye(eyes["left"], "left", file), _eye(eyes["right"], "right", file)),
        mouth_loop=loop,
        inner_lip_left=lips[0],
        inner_lip_midline=lips[1],
        inner_lip_right=lips[2],
        mouth_corners=as_indices(mouth["corners"], file, "mouth.corners", length=2),
        nose_tip=as_index(midline["nose_tip"], file, "midline.nose_tip"),
        chin=as_index(midline["chin"], file, "midline.chin"),
    )


#: All the names, as read from the shipped file.
NAMED = named_vertices_from_data(load_data("candide_vertices"))
#: The two eyes, (left, right).
EYES = NAMED.eyes
#: CANDIDE-3 vertices of the outer and inner corners of the subject's left eye (the
#: viewer's right) and right eye; their midpoints define the eye line.
LEFT_EYE_CORNERS = (EYES[0].outer, EYES[0].inner)
RIGHT_EYE_CORNERS = (EYES[1].outer, EYES[1].inner)
#: The outer eye corners (the subject's left, right): their distance measures a face.
OUTER_EYE_CORNERS = (EYES[0].outer, EYES[1].outer)
#: The inner lip loop: left corner, upper lip (left, middle, right), right corner, lower
#: lip (right, middle, left).
MOUTH_LOOP = NAMED.mouth_loop
#: Inner-lip (upper, lower) pairs across the opening: left of, on and right of the midline.
INNER_LIP_LEFT = NAMED.inner_lip_left
INNER_LIP_MIDLINE = NAMED.inner_lip_midline
INNER_LIP_RIGHT = NAMED.inner_lip_right
#: The outer lip corners, the subject's left then right.
MOUTH_CORNERS = NAMED.mouth_corners
#: The nose tip (pronasale).
NOSE_TIP = NAMED.nose_tip
#: The chin's vertex: jaw drop (AUV11) moves it, the lip units do not.
CHIN = NAMED.chin
