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

All functions are pure and work on arrays; :func:`paper_fits` composes them into a
:class:`~.result.FrameFits`, and :func:`fit_points` into a
:class:`~facemime.performance.Performance`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._arrays import readonly
from ..errors import UsageError
from ..model.candide import CandideModel
from ..model.vertices import LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS
from ..performance import Performance
from .correspondence import Correspondences, load_correspondences
from .result import (
    FrameFits,
    action_indices,
    check_neutral_frames,
    face_frames,
    outer_eye_distance,
    scatter,
    to_performance,
)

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
    "paper_shape_units",
    "paper_fits",
    "fit_points",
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


def _check_observable(model: CandideModel, table: Correspondences, au: list[int]) -> None:
    """Refuse action units that the table's points cannot show in 2D."""
    units = model.action_units[au][:, table.vertices]
    keep = observable_units(units, model.vertices[table.vertices])
    if not keep.all():
        bad = ", ".join(model.action_unit_ids[i] for i, k in zip(au, keep, strict=True) if not k)
        raise UsageError(f"action units {bad} cannot be fitted from the {len(table)} points of "
                         f"{table.name!r}: they move none of them in x or y, or only as "
                         "other units listed do")


def paper_shape_units(model: CandideModel, table: Correspondences) -> np.ndarray:
    """(L,) bool: the shape units the paper method can fit from ``table``'s points.

    Units that move none of the points in x or y cannot be seen in 2D; "Eyes vertical
    difference" cannot be told from the roll taken from the eye line.
    """
    keep = observable_units(model.shape_units[:, table.vertices], model.vertices[table.vertices])
    for unit in ROLL_CONFOUNDED_SHAPE_UNITS:
        if unit in model.shape_unit_ids:
            keep[model.shape_unit_index(unit)] = False
    return keep


def paper_fits(points: np.ndarray, model: CandideModel, table: Correspondences,
               ok: np.ndarray, neutral_frame: int, units: Sequence[str],
               time: np.ndarray) -> FrameFits:
    """The report's two steps on checked input (:func:`fit_points` checks it).

    Parameters
    ----------
    points : (n, P, 2) ndarray
        Image points at ``table``'s rows, pixels.
    model : CandideModel
    table : Correspondences
    ok : (n,) ndarray of bool
        Frames with a face; the neutral frame among them.
    neutral_frame : int
    units : sequence of str
        The action units, observable from the points.
    time : (n,) ndarray
        Seconds.

    Returns
    -------
    FrameFits
        Roll only (``[0, 0, roll]``); no confidence.
    """
    au = [model.action_unit_index(u) for u in units]
    left, right = table.rows_of(LEFT_EYE_CORNERS), table.rows_of(RIGHT_EYE_CORNERS)
    # Eq. 2: rotate every frame upright about the eyes.
    angle, centre = eye_roll(np.where(ok[:, None, None], points, 0.0), left, right)
    upright = rotate_points(points, -angle, centre)

    # Step 1: shape units on the neutral frame, alpha = 0.
    su_keep = paper_shape_units(model, table)
    shape = solve_linear(upright[neutral_frame][None], model.vertices[table.vertices],
                         model.shape_units[su_keep][:, table.vertices])
    sigma = np.zeros(model.n_shape_units)
    sigma[su_keep] = shape.coefficients[0]

    # Step 2: every frame, sigma fixed.
    shaped = model.deform(sigma=sigma)
    frames = solve_linear(upright[ok], shaped[table.vertices],
                          model.action_units[au][:, table.vertices])
    # Back to the image: t = R(angle) (t_upright - c) + c.
    position = rotate_points(frames.translation[:, None, :], angle[ok], centre[ok])[:, 0]
    roll = np.column_stack([np.zeros((ok.sum(), 2)), -np.degrees(angle[ok])])
    return FrameFits(
        method="paper",
        shape_units=sigma,
        shape_units_fitted=tuple(u for u, k in zip(model.shape_unit_ids, su_keep, strict=True)
                                 if k),
        action_unit_ids=tuple(model.action_unit_ids[i] for i in au),
        time=time,
        success=ok,
        scale=scatter(ok, frames.scale),
        rotation=scatter(ok, roll),
        translation=scatter(ok, position),
        actions=scatter(ok, frames.coefficients),
        residual=scatter(ok, frames.residual),
        eye_distance=outer_eye_distance(points, table, ok),
    )


def fit_points(
    points: np.ndarray,
    model: CandideModel,
    *,
    correspondences: Correspondences | None = None,
    success: np.ndarray | None = None,
    neutral_frame: int = 0,
    action_units: Sequence[str] = PAPER_ACTION_UNITS,
    time: np.ndarray | None = None,
    vertices: bool = False,
    source: dict | None = None,
    neutral_frame_chosen: str = "given",
) -> Performance:
    """Fit CANDIDE-3 to 2D points at the correspondences, by the report's method.

    Parameters
    ----------
    points : (n, P, 2) array_like
        Image points in pixels (y down), one row per correspondence; NaN in frames
        without a face.
    model : CandideModel
    correspondences : Correspondences, optional
        Which model vertex each row of ``points`` is (default: the report's 24 points
        on MediaPipe, ``mediapipe_candide_paper``).
    success : (n,) array_like of bool, optional
        Frames with a face (default: frames without NaN).
    neutral_frame : int, default 0
        Frame for the shape units.
    action_units : sequence of str
        Ids of the action units to fit (default: the report's six).
    time : (n,) array_like, optional
        Frame times in seconds (default: the frame index).
    vertices : bool, default False
        Also return every vertex of the fitted mask in the image (``vertices_2d``).
    source : dict, optional
        Recorded as the performance's source.
    neutral_frame_chosen : str
        ``auto`` or ``given``, recorded.

    Returns
    -------
    Performance

    Raises
    ------
    UsageError
        For a neutral frame out of range or without a face, action units the model
        lacks or the points cannot show, or a table without the eye corners.
    """
    table = (correspondences if correspondences is not None
             else load_correspondences("mediapipe_candide_paper"))
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (len(table), 2):
        raise ValueError(f"points must be (n, {len(table)}, 2), got {p.shape}")
    ok = face_frames(p, success)
    (neutral,) = check_neutral_frames([neutral_frame], ok)
    au = action_indices(model, action_units)
    try:
        table.rows_of(LEFT_EYE_CORNERS + RIGHT_EYE_CORNERS)
    except KeyError as exc:
        raise UsageError(f"the paper method needs the eye corners: {exc.args[0]}") from None
    _check_observable(model, table, au)
    t = np.arange(len(p), dtype=float) if time is None else np.asarray(time, dtype=float)
    fits = paper_fits(p, model, table, ok, neutral,
                      [model.action_unit_ids[i] for i in au], t)
    return to_performance(fits, model, neutral_frame=neutral,
                          neutral_frame_chosen=neutral_frame_chosen, source=source,
                          vertices=vertices)
