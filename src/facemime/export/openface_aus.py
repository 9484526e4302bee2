"""FACS action units, as OpenFace writes them, from a fit's CANDIDE-3 units.

OpenFace 2.2's ``FeatureExtraction`` grades 17 action units (``AUnn_r``, intensities
0-5) and detects 18 (``AUnn_c``, 0 or 1: the same and AU28), each list sorted by name
(:data:`OPENFACE_GRADED`, :data:`OPENFACE_DETECTED`). ``data/openface_aus.toml`` says
which CANDIDE units carry each one and with which sign; this module reads it
(:func:`load_au_mapping`) and evaluates it (:func:`au_intensities`):

.. math::

    I_a = \\operatorname{clip}\\Big(\\frac{1}{|U_a|} \\sum_{u \\in U_a}
          \\frac{5\\, s_{au}\\, (\\alpha_u - \\bar\\alpha_u)}{f_{au}},\\ 0,\\ 5\\Big)

with :math:`U_a` the units of row ``a`` that the performance has, :math:`s_{au} = \\pm 1`
their signs, :math:`\\bar\\alpha` the performance's neutral reference and
:math:`f_{au}` the unit's bound in ``data/pose_units.toml`` in the direction of the sign
(measured on real clips: as far as real faces take the unit). ``AUnn_c`` is
:math:`I_a >` the file's ``presence_threshold``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from .._arrays import readonly
from ..data import DataError, as_number, as_table, as_text, check_keys, load_data
from ..fitting.pose import UnitSet, load_unit_set

__all__ = ["OPENFACE_GRADED", "OPENFACE_DETECTED", "MAX_INTENSITY", "AUMapping",
           "load_au_mapping", "au_mapping_from_data", "au_intensities"]

#: The action units OpenFace 2.2 grades, in its column order (``AU01_r`` ...).
OPENFACE_GRADED = ("AU01", "AU02", "AU04", "AU05", "AU06", "AU07", "AU09", "AU10", "AU12",
                   "AU14", "AU15", "AU17", "AU20", "AU23", "AU25", "AU26", "AU45")
#: The action units OpenFace 2.2 detects, in its column order (``AU01_c`` ...).
OPENFACE_DETECTED = tuple(sorted((*OPENFACE_GRADED, "AU28")))
#: FACS's top grade, E, as OpenFace writes it.
MAX_INTENSITY = 5.0

_ROW_KEYS = ("units", "why")


@dataclass(frozen=True, eq=False)
class AUMapping:
    """Action units as weighted sums of CANDIDE units (``data/openface_aus.toml``).

    Attributes
    ----------
    aus : tuple of str, length A
        FACS ids (``AU01``), in OpenFace's column order.
    graded : (A,) ndarray of bool
        Whether OpenFace writes an intensity ``AUnn_r`` of it (all but AU28).
    units : tuple of str, length U
        The CANDIDE unit ids the rows name.
    weights : (A, U) ndarray
        ``5 * sign / full`` where row ``a`` names unit ``u`` (intensity per CANDIDE unit
        of the coefficient relative to neutral), 0 where it does not.
    reasons : tuple of str, length A
        Each row's ``why``.
    left_out : dict of str to str
        OpenFace's action units that no unit carries, and why.
    presence_threshold : float
        ``AUnn_c`` is 1 where the intensity exceeds it.
    """

    aus: tuple[str, ...]
    graded: np.ndarray
    units: tuple[str, ...]
    weights: np.ndarray
    reasons: tuple[str, ...]
    left_out: dict[str, str]
    presence_threshold: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "graded", readonly(self.graded, bool))
        object.__setattr__(self, "weights", readonly(self.weights, np.float64))
        if self.weights.shape != (len(self.aus), len(self.units)):
            raise ValueError(f"weights must have shape {(len(self.aus), len(self.units))}, "
                             f"got {self.weights.shape}")
        if self.graded.shape != (len(self.aus),) or len(self.reasons) != len(self.aus):
            raise ValueError("graded and reasons must have one entry per action unit")


@cache
def load_au_mapping(name: str = "openface_aus") -> AUMapping:
    """The mapping shipped as ``facemime/data/<name>.toml``, gains from ``pose_units``."""
    return au_mapping_from_data(load_data(name), load_unit_set(), f"{name}.toml")


def _full_range(bounds: UnitSet, unit: str, sign: float, file: str, key: str) -> float:
    """The bound of ``unit`` in the direction of ``sign``, > 0."""
    if unit not in bounds.ids:
        raise DataError(f"names {unit!r}, which pose_units.toml does not bound; expected "
                        f"one of {', '.join(bounds.ids)}", file=file, key=key)
    i = bounds.ids.index(unit)
    full = bounds.upper[i] if sign > 0 else -bounds.lower[i]
    if full <= 0:
        raise DataError(f"{unit} cannot move in the direction {sign:+.0f}: its bounds are "
                        f"[{bounds.lower[i]}, {bounds.upper[i]}]", file=file, key=key)
    return float(full)


def _row(row: Any, bounds: UnitSet, file: str, key: str) -> dict[str, float]:
    """One row's ``{unit: 5 * sign / full}``."""
    check_keys(as_table(row, file, key), file, key, required=_ROW_KEYS, optional=("intensity",))
    as_text(row["why"], file, f"{key}.why")
    units = as_table(row["units"], file, f"{key}.units")
    if not units:
        raise DataError("names no unit", file=file, key=f"{key}.units")
    gains = {}
    for unit, sign in units.items():
        at = f"{key}.units.{unit}"
        sign = as_number(sign, file, at)
        if sign not in (1.0, -1.0):
            raise DataError(f"a sign must be 1 or -1, got {sign:g}", file=file, key=at)
        gains[unit] = MAX_INTENSITY * sign / _full_range(bounds, unit, sign, file, at)
    return gains


def _check_order(aus: Sequence[str], left_out: Mapping[str, Any], file: str) -> None:
    """Rows and ``left_out`` together are OpenFace's action units, rows in its order."""
    both = [a for a in aus if a in left_out]
    if both:
        raise DataError(f"{', '.join(both)} both mapped and left out", file=file, key="aus")
    missing = [a for a in OPENFACE_DETECTED if a not in aus and a not in left_out]
    unknown = [a for a in (*aus, *left_out) if a not in OPENFACE_DETECTED]
    if missing or unknown:
        raise DataError(f"must map or leave out each of OpenFace's {', '.join(OPENFACE_DETECTED)}"
                        f"; missing {', '.join(missing) or 'none'}, unknown "
                        f"{', '.join(unknown) or 'none'}", file=file, key="aus")
    if list(aus) != [a for a in OPENFACE_DETECTED if a in aus]:
        raise DataError(f"rows must be in OpenFace's order, {', '.join(OPENFACE_DETECTED)}",
                        file=file, key="aus")


def au_mapping_from_data(data: Mapping[str, Any], bounds: UnitSet,
                         file: str = "<aus>") -> AUMapping:
    """A mapping from the tables of a file like ``data/openface_aus.toml``.

    Parameters
    ----------
    data : mapping
        ``presence_threshold``, a table ``aus`` (``AUnn = { units = { ID = sign },
        why, [intensity = false] }``) and a table ``left_out`` (``AUnn = "why"``).
    bounds : UnitSet
        The units' bounds (``data/pose_units.toml``): each named unit's full range.
    file : str
        The file's name, for the error message.

    Raises
    ------
    DataError
        Naming the key that is missing, unknown, of the wrong type, a unit without
        bounds, a sign other than +-1, or rows that are not OpenFace's action units in
        its order.
    """
    check_keys(data, file, "", required=("presence_threshold", "aus", "left_out"))
    threshold = as_number(data["presence_threshold"], file, "presence_threshold")
    if not 0 <= threshold < MAX_INTENSITY:
        raise DataError(f"must be in [0, 5), got {threshold:g}", file=file,
                        key="presence_threshold")
    rows = as_table(data["aus"], file, "aus")
    left_out = {au: as_text(why, file, f"left_out.{au}")
                for au, why in as_table(data["left_out"], file, "left_out").items()}
    _check_order(tuple(rows), left_out, file)
    gains = {au: _row(row, bounds, file, f"aus.{au}") for au, row in rows.items()}
    graded = [rows[au].get("intensity", True) for au in rows]
    for au, value in zip(rows, graded, strict=True):
        if value is not (au in OPENFACE_GRADED):
            raise DataError(f"intensity must be {'omitted' if au in OPENFACE_GRADED else 'false'}"
                            f": OpenFace {'grades' if au in OPENFACE_GRADED else 'does not grade'}"
                            f" {au}", file=file, key=f"aus.{au}.intensity")
    units = tuple(dict.fromkeys(u for row in gains.values() for u in row))
    weights = np.array([[gains[au].get(u, 0.0) for u in units] for au in rows])
    return AUMapping(aus=tuple(rows), graded=np.array(graded, bool), units=units,
                     weights=weights, reasons=tuple(rows[au]["why"] for au in rows),
                     left_out=left_out, presence_threshold=threshold)


def au_intensities(relative: np.ndarray, unit_ids: Sequence[str], mapping: AUMapping
                   ) -> tuple[tuple[str, ...], np.ndarray]:
    """Each action unit's intensity, from CANDIDE coefficients relative to neutral.

    Parameters
    ----------
    relative : (n, K) array_like
        Coefficients minus the neutral reference
        (:func:`~facemime.performance.series.relative_actions`), CANDIDE's units.
    unit_ids : sequence of str, length K
        Their unit ids.
    mapping : AUMapping

    Returns
    -------
    aus : tuple of str, length A'
        The mapping's action units that name at least one of ``unit_ids``, in order.
    intensity : (n, A') ndarray
        0-5: the mean of each row's present units' ``5 * sign * relative / full``,
        clipped. NaN where a present unit's coefficient is.
    """
    where = {u: i for i, u in enumerate(unit_ids)}
    present = [j for j, u in enumerate(mapping.units) if u in where]
    weights = mapping.weights[:, present]  # (A, U')
    counts = np.count_nonzero(weights, axis=1)
    keep = counts > 0
    values = np.asarray(relative, dtype=np.float64)[:, [where[mapping.units[j]] for j in present]]
    terms = values[:, None, :] * weights  # (n, A, U')
    terms[:, weights == 0] = 0.0  # a unit outside a row brings no NaN into it
    mean = terms.sum(axis=2) / np.maximum(counts, 1)
    aus = tuple(a for a, k in zip(mapping.aus, keep, strict=True) if k)
    return aus, np.clip(mean[:, keep], 0.0, MAX_INTENSITY)
