"""Per-frame confidence of a fit, from its residual and from the detector's view.

``confidence = fit * view``, both in [0, 1]:

- ``fit = exp(-(q / RESIDUAL_SCALE)^2 / 2)``, ``q`` the residual as a fraction of the
  outer-eye-corner distance: 0.88 at 2.5%, 0.61 at 5% (the bound the tests use for a
  good fit), 0.14 at 10%.
- ``view``: the fraction of the fitted points the detector saw inside the frame, ramped
  from 0 at :data:`MIN_INSIDE` to 1 when all are inside; landmarks off the edge of the
  picture are the detector's guesses.

Frames with no face have confidence 0. Frames below :data:`LOW_CONFIDENCE` are marked
(``Performance.low_confidence``) and animation eases over them
(:func:`facemime.performance.series.ease_over`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["LOW_CONFIDENCE", "MIN_INSIDE", "RESIDUAL_SCALE", "frame_confidence",
           "inside_fraction"]

RESIDUAL_SCALE = 0.05
MIN_INSIDE = 0.5
LOW_CONFIDENCE = 0.5


def inside_fraction(points: np.ndarray, width: int, height: int) -> np.ndarray:
    """(n,) fraction of each frame's (x, y) points inside a ``width`` x ``height`` frame.

    All ones when the frame size is unknown (0).
    """
    p = np.asarray(points)  # comparisons: exact in the points' own precision
    if width <= 0 or height <= 0:
        return np.ones(p.shape[0])
    inside = ((p[..., 0] >= 0) & (p[..., 0] <= width) & (p[..., 1] >= 0)
              & (p[..., 1] <= height))
    return inside.mean(axis=1)


def frame_confidence(normalised_residual: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """(n,) confidence in [0, 1]; 0 where the residual is NaN (no fit)."""
    q = np.asarray(normalised_residual, dtype=np.float64)
    fit = np.exp(-0.5 * (q / RESIDUAL_SCALE) ** 2)
    view = np.clip((np.asarray(inside, dtype=np.float64) - MIN_INSIDE) / (1 - MIN_INSIDE),
                   0.0, 1.0)
    return np.where(np.isfinite(q), fit * view, 0.0)
