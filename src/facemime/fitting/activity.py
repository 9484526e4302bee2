"""How much each action unit moves on a clip: dead units and units held at a bound.

A unit of the default set must earn its place: on real faces it must move (else it is
dead weight, and its penalty only pulls the fit), and it must not sit at one of its
bounds (else the bound, not the face, decides the fit, and the motion it cannot make
leaks into the units beside it). :func:`unit_activity` measures both on a fitted
clip; ``tools/unit_activity.py`` runs it over the shared clips, for
``docs/performance.md`` and the bounds of ``data/pose_units.toml``.

The range of a unit is measured where a viewer sees it: the motion of the vertex it
moves most, between the 1st and the 99th percentile of its coefficient over the
clip's frames, as a fraction of the mask's outer-eye-corner distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.candide import CandideModel
from ..model.vertices import OUTER_EYE_CORNERS
from .pose import UnitSet

__all__ = ["UnitActivity", "unit_activity", "unit_sizes", "DEAD_RANGE", "PINNED_SHARE",
           "EYE_CORNERS"]

#: A unit whose largest vertex moves less than this fraction of the outer-eye-corner
#: distance between the 1st and the 99th percentile of a clip is dead on that clip.
DEAD_RANGE = 0.01
#: A unit at one of its bounds in more than this share of a clip's frames is pinned.
PINNED_SHARE = 0.05
#: CANDIDE-3's outer eye corners (the subject's left, right).
EYE_CORNERS = OUTER_EYE_CORNERS


@dataclass(frozen=True)
class UnitActivity:
    """One unit's activity on one clip.

    Attributes
    ----------
    unit : str
    low, high : float
        1st and 99th percentiles of the coefficient over the frames with a face.
    extent : float
        Motion of the unit's largest vertex between ``low`` and ``high``, as a fraction
        of the outer-eye-corner distance.
    at_lower, at_upper : float
        Share of the frames with the coefficient at the lower (upper) bound.
    """

    unit: str
    low: float
    high: float
    extent: float
    at_lower: float
    at_upper: float

    @property
    def dead(self) -> bool:
        return self.extent < DEAD_RANGE

    @property
    def pinned(self) -> bool:
        return max(self.at_lower, self.at_upper) > PINNED_SHARE


def unit_sizes(model: CandideModel, units: tuple[str, ...]) -> np.ndarray:
    """(K,) largest vertex displacement of each unit over eye-corner distance (model).

    ``size * coefficient`` is then how far, in eye-corner distances, the unit moves its
    most mobile vertex.
    """
    a, b = EYE_CORNERS
    eye = float(np.linalg.norm(model.vertices[a] - model.vertices[b]))
    index = [model.action_unit_index(u) for u in units]
    return np.linalg.norm(model.action_units[index], axis=2).max(axis=1) / eye


def unit_activity(actions: np.ndarray, success: np.ndarray, units: UnitSet,
                  sizes: np.ndarray) -> list[UnitActivity]:
    """Range and bound shares of each unit over a clip.

    Parameters
    ----------
    actions : (n, K) array_like
        Fitted coefficients (unsmoothed: smoothing moves values off a bound).
    success : (n,) array_like of bool
    units : UnitSet
        The bounds the coefficients were fitted with.
    sizes : (K,) array_like
        From :func:`unit_sizes`.

    Returns
    -------
    list of UnitActivity, one a unit, in the set's order

    Raises
    ------
    ValueError
        If no frame has a face or the shapes disagree.
    """
    a = np.asarray(actions, dtype=np.float64)[np.asarray(success, bool)]
    if a.ndim != 2 or a.shape[1] != len(units.ids) or len(sizes) != len(units.ids):
        raise ValueError(f"actions must be (n, {len(units.ids)}) with one size a unit")
    if not len(a):
        raise ValueError("no frame with a face")
    low, high = np.percentile(a, [1, 99], axis=0)
    tol = 1e-4 * np.maximum(units.upper - units.lower, 1e-9)
    at_lower = (a <= units.lower + tol).mean(axis=0)
    at_upper = (a >= units.upper - tol).mean(axis=0)
    extent = (high - low) * np.asarray(sizes, dtype=np.float64)
    return [UnitActivity(u, float(lo), float(hi), float(e), float(al), float(au))
            for u, lo, hi, e, al, au in zip(units.ids, low, high, extent, at_lower, at_upper,
                                            strict=True)]
