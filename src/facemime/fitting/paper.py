"""The report's method: CANDIDE-3 fitted to frontal 2D points by linear least squares.

The model (Ahlberg 2001) is

    g(sigma, alpha) = R s (g0 + S sigma + A alpha) + t                         (Eq. 1)

For a frontal face the report removes the in-plane rotation first: the tracked points
are rotated upright about the midpoint of the eyes so that the eye line is level
(Eq. 2), and z is dropped. Eq. 1 then becomes linear in the unknowns

    x = (s, s sigma_1..L, s alpha_1..K, t_x, t_y)                              (Eq. 3)

    [u_i]   [ g_xi   S_xi..   A_xi..  1  0 ]
    [v_i] = [-g_yi  -S_yi..  -A_yi..  0  1 ] x         (image y grows downwards)

stacked over the corresponding points into ``b = M x``, solved as ``x = (M'M)^-1 M'b``
(Eq. 4), here with an SVD least-squares solver rather than an explicit inverse. The
report solves it twice: on a neutral frame with ``alpha = 0`` for the shape units
(step 1), then on every frame with ``sigma`` fixed for the action units (step 2). In
step 2 ``M`` is the same for every frame, so all frames are solved in one call.

All functions are pure and work on arrays; :func:`facemime.fitting.fit` composes them
into a :class:`~facemime.performance.Performance`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._arrays import readonly
from ..model.vertices import LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS

__all__ = [
    "LEFT_EYE_CORNERS",
    "RIGHT_EYE_CORNERS",
    "PAPER_ACTION_UNITS",
    "eye_roll",
    "rotate_points",
    "design_matrix",
    "observable_units",
    "LinearFit",
    "solve_linear",
]

#: The six action units of the report: upper lip raiser, jaw drop, lip stretcher,
#: brow lowerer, lip corner depressor, outer brow raiser.
PAPER_ACTION_UNITS = ("AUV0", "AUV11", "AUV2", "AUV3", "AUV14", "AUV5")

#: Shape units the report's method leaves out although they move x or y:
#: "Eyes vertical difference" tilts the eye line, which the method has already used
#: to define the roll, so the two cannot be told apart.
ROLL_CONFOUNDED_SHAPE_UNITS = ("SU12",)


def eye_roll(points: np.ndarray, left_rows: np.ndarray, right_rows: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """In-plane angle of the eye line, and the point between the eyes (Eq. 2).

    Parameters
    ----------
    points : (..., P, 2) array_like
        Image points in pixels (y down).
    left_rows, right_rows : (E,) array_like of int
        Rows of ``points`` on the subject's left and right eye (the corners).

    Returns
    -------
    angle : (...) ndarray
        Radians from the image x axis to the line from the right eye's centre to the
        left eye's, measured towards +y (clockwise on screen).
    centre : (..., 2) ndarray
        Midpoint between the two eye centres, pixels.
    """
    p = np.asarray(points, dtype=np.float64)
    left = p[..., left_rows, :].mean(axis=-2)
    right = p[..., right_rows, :].mean(axis=-2)
    d = left - right
    return np.arctan2(d[..., 1], d[..., 0]), 0.5 * (left + right)


def rotate_points(points: np.ndarray, angle: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Rotate image points by ``angle`` (radians, towards +y) about ``centre``.

    Parameters
    ----------
    points : (..., P, 2) array_like
    angle : (...) array_like
    centre : (..., 2) array_like

    Returns
    -------
    (..., P, 2) ndarray
    """
    p = np.asarray(points, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)[..., None, :]
    cos, sin = np.cos(angle)[..., None], np.sin(angle)[..., None]
    d = p - c
    return np.stack([cos * d[..., 0] - sin * d[..., 1], sin * d[..., 0] + cos * d[..., 1]],
                    axis=-1) + c


def design_matrix(base: np.ndarray, units: np.ndarray) -> np.ndarray:
    """``M`` of Eq. 3 for a base shape and displacement units at the fitted points.

    Parameters
    ----------
    base : (P, 3) array_like
        Model coordinates of the points (``g0``, or ``g0 + S sigma`` in step 2).
    units : (K, P, 3) array_like
        Unit displacements at the points.

    Returns
    -------
    (2P, K + 3) ndarray
        Rows: the P x-coordinates, then the P y-coordinates. Columns: scale, the K
        scaled units, t_x, t_y.
    """
    base = np.asarray(base, dtype=np.float64)
    units = np.asarray(units, dtype=np.float64)
    n = base.shape[0]
    m = np.zeros((2 * n, units.shape[0] + 3))
    m[:n, 0], m[n:, 0] = base[:, 0], -base[:, 1]
    m[:n, 1:-2], m[n:, 1:-2] = units[:, :, 0].T, -units[:, :, 1].T
    m[:n, -2], m[n:, -1] = 1.0, 1.0
    return m


def observable_units(units: np.ndarray, base: np.ndarray, *, tol: float = 1e-9) -> np.ndarray:
    """Which units can be fitted from 2D points: they move x or y, independently.

    A unit is dropped when it moves none of the points in x or y (a z-only unit, or one
    acting where there is no point), or when its column of ``M`` is (numerically) a
    combination of the columns kept before it.

    Parameters
    ----------
    units : (K, P, 3) array_like
    base : (P, 3) array_like

    Returns
    -------
    (K,) ndarray of bool
    """
    units = np.asarray(units, dtype=np.float64)
    m = design_matrix(base, units)
    keep = np.zeros(units.shape[0], dtype=bool)
    columns = [0, m.shape[1] - 2, m.shape[1] - 1]  # scale, t_x, t_y are always fitted
    for k in range(units.shape[0]):
        if np.abs(units[k, :, :2]).max(initial=0.0) <= tol:
            continue
        trial = m[:, columns + [k + 1]]
        singular = np.linalg.svd(trial, compute_uv=False)
        if singular[-1] > tol * max(singular[0], 1.0) * 1e3:
            keep[k] = True
            columns.append(k + 1)
    return keep


@dataclass(frozen=True, eq=False)
class LinearFit:
    """Solution of Eq. 3 on one or many frames.

    Attributes
    ----------
    scale : (n,) ndarray
        ``s``, pixels per model unit.
    coefficients : (n, K) ndarray
        The units' coefficients (``sigma`` or ``alpha``), the scale divided out.
    translation : (n, 2) ndarray
        ``t`` in the upright frame, pixels.
    fitted : (n, P, 2) ndarray
        The model's points, in the upright frame, pixels.
    residual : (n,) ndarray
        RMS distance between fitted and observed points, pixels.
    """

    scale: np.ndarray
    coefficients: np.ndarray
    translation: np.ndarray
    fitted: np.ndarray
    residual: np.ndarray

    def __post_init__(self) -> None:
        for name in ("scale", "coefficients", "translation", "fitted", "residual"):
            object.__setattr__(self, name, readonly(getattr(self, name), np.float64))


def solve_linear(points: np.ndarray, base: np.ndarray, units: np.ndarray) -> LinearFit:
    """Least-squares solution of Eq. 3 for every frame at once (Eq. 4).

    Parameters
    ----------
    points : (n, P, 2) array_like
        Upright image points, pixels (y down); no NaN.
    base : (P, 3) array_like
        Model coordinates of the points with the units at zero.
    units : (K, P, 3) array_like
        Displacements of the units to fit (K may be 0).

    Returns
    -------
    LinearFit
    """
    p = np.asarray(points, dtype=np.float64)
    n, count = p.shape[0], p.shape[1]
    m = design_matrix(base, units)
    b = np.concatenate([p[..., 0], p[..., 1]], axis=1)  # (n, 2P)
    x, *_ = np.linalg.lstsq(m, b.T, rcond=None)  # (K + 3, n)
    x = x.T
    fitted_b = x @ m.T
    fitted = np.stack([fitted_b[:, :count], fitted_b[:, count:]], axis=-1)
    residual = np.sqrt(np.mean(np.sum((fitted - p) ** 2, axis=-1), axis=-1))
    scale = x[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        coefficients = x[:, 1:-2] / scale[:, None]
    return LinearFit(scale, coefficients.reshape(n, -1), x[:, -2:], fitted, residual)
