"""Identity from several frames: shape units fitted jointly over neutral, frontal frames.

The shape units ``sigma`` say who the person is. The pose method fits them on several
automatically chosen neutral frames at once, not one, so that no single frame's blink,
half-smile or tracking error becomes the person's face: frontal frames at rest in every
region of the face (:func:`~.neutral.estimate_neutral`, which also gives each region's
rest frames for the action units' neutral reference). With ``alpha = 0`` on those frames
it alternates

1. each frame's pose, scale and translation with ``sigma`` fixed
   (:func:`~facemime.fitting.pose.solve_pose` with no action units), and
2. ``sigma`` with the poses fixed, a linear least-squares problem over all the frames
   together (:func:`shape_step`: ``F R_f s_f S sigma`` against what the mean shape
   leaves, each frame's translation eliminated), with a small ridge that keeps units
   the points cannot see at zero.
"""

from __future__ import annotations

import numpy as np

from ..model.candide import CandideModel
from .pose import IMAGE_FLIP, PoseFit, PoseProblem, solve_pose, visibility_weights

__all__ = ["SHAPE_PENALTY", "fit_identity", "shape_step", "visible_shape_units"]

#: Ridge weight of each shape unit's squared largest displacement in pixels, per frame.
SHAPE_PENALTY = 0.5


def visible_shape_units(model: CandideModel, vertices: np.ndarray) -> np.ndarray:
    """(L,) bool: shape units that move at least one of ``vertices``."""
    return np.abs(model.shape_units[:, vertices]).sum(axis=(1, 2)) > 0


def shape_step(
    observed: np.ndarray,
    fit: PoseFit,
    g0: np.ndarray,
    shapes: np.ndarray,
    weight: np.ndarray,
    penalty: np.ndarray,
) -> np.ndarray:
    """Shape units for fixed poses: weighted linear least squares over all frames.

    Parameters
    ----------
    observed : (m, P, 3) ndarray
        Points of the neutral frames (x, y pixels; depth towards the camera).
    fit : PoseFit
        Their poses (``actions`` unused).
    g0 : (P, 3) ndarray
        Mean shape at the points.
    shapes : (L, P, 3) ndarray
        Shape units at the points.
    weight : (m, P, 3) ndarray
        Weight of each coordinate.
    penalty : (L,) ndarray
        Ridge weight of each unit (already scaled to pixels squared, summed over frames).

    Returns
    -------
    (L,) ndarray
    """
    m, n_points = observed.shape[:2]
    n_units = len(shapes)
    rt = fit.rotation.transpose(0, 2, 1)
    scale = fit.scale[:, None, None]
    target = observed - (scale * (g0 @ rt)) * IMAGE_FLIP  # what the mean shape leaves, + t
    design = (scale[:, None] * (shapes[None] @ rt[:, None])) * IMAGE_FLIP  # (m, L, P, 3)
    # Eliminate each frame's translation: centre every coordinate on its weighted mean.
    total = weight.sum(axis=1, keepdims=True)
    target = target - (weight * target).sum(axis=1, keepdims=True) / total
    design = design - (weight[:, None] * design).sum(axis=2, keepdims=True) / total[:, None]
    root = np.sqrt(weight).reshape(m, 1, -1)
    a = (design.reshape(m, n_units, -1) * root).transpose(0, 2, 1).reshape(-1, n_units)
    y = (target.reshape(m, 1, -1) * root).reshape(-1)
    normal = a.T @ a + np.diag(penalty)
    return np.linalg.solve(normal, a.T @ y)


def fit_identity(
    observed: np.ndarray,
    model: CandideModel,
    vertices: np.ndarray,
    rotation: np.ndarray,
    *,
    units: np.ndarray | None = None,
    rounds: int = 4,
    z_weight: float | None = None,
    point_weight: np.ndarray | None = None,
) -> tuple[np.ndarray, PoseFit]:
    """Shape units from several neutral frames, with the frames' poses.

    Parameters
    ----------
    observed : (m, P, 3) array_like
        The neutral frames' points at the model ``vertices``.
    model : CandideModel
    vertices : (P,) array_like of int
    rotation : (m, 3, 3) array_like
        Starting head rotations.
    units : (L,) array_like of bool, optional
        Shape units to fit (default: every unit that moves one of the points).
    rounds : int, default 4
        Alternations of pose and shape.
    z_weight : float, optional
        Weight of the depth error (default :data:`~.pose.Z_WEIGHT`).
    point_weight : (P,) array_like, optional
        Extra weight of each point (default 1).

    Returns
    -------
    sigma : (L,) ndarray
        Fitted shape units (0 for units not fitted).
    fit : PoseFit
        The neutral frames' poses for that ``sigma``.
    """
    obs = np.asarray(observed, dtype=np.float64)
    vertices = np.asarray(vertices)
    keep = visible_shape_units(model, vertices) if units is None else np.asarray(units, bool)
    sigma = np.zeros(model.n_shape_units)
    extra = {} if z_weight is None else {"z_weight": z_weight}
    rot = np.asarray(rotation, dtype=np.float64)
    pw = np.ones(len(vertices)) if point_weight is None else np.asarray(point_weight, float)
    shapes = model.shape_units[keep][:, vertices]
    size = np.linalg.norm(model.shape_units[keep], axis=2).max(axis=1)
    for _ in range(rounds):
        problem = PoseProblem.build(model, vertices, sigma, None, **extra)
        fit = solve_pose(obs, problem, rot, point_weight=pw)
        rot = fit.rotation
        w = (visibility_weights(rot, problem.normals) * pw)[..., None] * np.array(
            [1.0, 1.0, problem.z_weight])
        penalty = SHAPE_PENALTY * len(obs) * (size * np.median(fit.scale)) ** 2
        sigma = np.zeros(model.n_shape_units)
        sigma[keep] = shape_step(obs, fit, model.vertices[vertices], shapes, w, penalty)
    problem = PoseProblem.build(model, vertices, sigma, None, **extra)
    return sigma, solve_pose(obs, problem, rot, point_weight=pw)
