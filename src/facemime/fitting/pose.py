"""The pose method: CANDIDE-3 fitted in 3D with its full head pose, by Gauss-Newton.

Camera
------
Scaled orthographic (weak perspective). A model point ``m`` (model units) of a frame
with rotation ``R``, scale ``s`` (pixels per model unit) and translation ``t`` lands at

    p = F R s m + t,     F = diag(1, -1, 1),

``p = (x, y, z)``: ``x, y`` image pixels from the top-left corner (y down), ``z`` depth in
pixels towards the camera, up to an offset. MediaPipe's landmarks are compared with
``(x, y, -z_mediapipe)`` (its z grows away from the camera); their depth is relative and
noisy, so its squared error weighs :data:`Z_WEIGHT` times that of x and y.

Unknowns
--------
Each frame: a rotation, ``s``, ``t`` and the action units ``alpha``. With ``b = s alpha``
the prediction ``F R (s m0 + A b) + t`` is linear in ``(s, b, t)`` for a fixed ``R``, so
Gauss-Newton on ``(omega, s, b, t)`` (``omega`` a small rotation applied on the left,
``R <- exp([omega]x) R``) converges in a few steps from MediaPipe's head pose.

Cost
----
``sum_points w |p - observed|^2 + sum_k penalty_k (size_k b_k)^2``: ``w`` is the point's
visibility (:func:`visibility_weights`: points on surfaces turning away from the camera
count less as the head turns) times the z weight for depth, ``size_k`` the largest vertex
displacement of unit k, so each penalty acts on the unit's largest motion in pixels,
independent of the face's size. Bounds ``lower <= alpha <= upper`` are kept by
projection, each step accepted only if it lowers the cost (Levenberg-Marquardt).
The frames are solved together, 64 at a time in a pool that a frame leaves when it
stops and the next frame enters.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

from .._arrays import readonly
from ..data import as_number, as_table, as_text, check_keys, load_data
from ..model.candide import CandideModel, euler_degrees, rotation_from_vector, vertex_normals

__all__ = [
    "IMAGE_FLIP",
    "Z_WEIGHT",
    "PoseFit",
    "PoseProblem",
    "UnitSet",
    "euler_degrees",
    "load_unit_set",
    "unit_set_from_data",
    "reprojection_residual",
    "rotate_small",
    "solve_pose",
    "visibility_weights",
]

#: Weight of the squared depth error against that of x and y.
Z_WEIGHT = 0.1
#: A point's visibility weight rises from :data:`MIN_VISIBILITY` to 1 as the z component
#: of its surface normal, turned with the head, rises from 0 to this value.
VISIBILITY_RAMP = 0.35
MIN_VISIBILITY = 0.05
_CHUNK = 64
#: Frames stepped together by :func:`solve_pose` (a pool refilled as frames stop).
_POOL = 64
#: ``F`` of the camera: model axes (y up) to image axes (y down), depth kept.
IMAGE_FLIP = np.array([1.0, -1.0, 1.0])
_UNIT_KEYS = ("lower", "upper", "penalty", "why")


@dataclass(frozen=True, eq=False)
class UnitSet:
    """Action units to fit, with bounds and penalties (``data/pose_units.toml``).

    Attributes
    ----------
    ids : tuple of str, length K
    lower, upper : (K,) ndarray
        Bounds of each coefficient, CANDIDE's units.
    penalty : (K,) ndarray
        Weight of each unit's squared largest displacement in pixels.
    reasons : tuple of str, optional
        Why each unit is in the set (empty strings if not given).
    """

    ids: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    penalty: np.ndarray
    reasons: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "penalty"):
            object.__setattr__(self, name, readonly(getattr(self, name), np.float64))
        k = len(self.ids)
        if not (self.lower.shape == self.upper.shape == self.penalty.shape == (k,)):
            raise ValueError("lower, upper and penalty must have one value per unit")
        if np.any(self.lower > self.upper) or np.any(self.penalty < 0):
            raise ValueError("bounds must have lower <= upper and penalties must be >= 0")
        object.__setattr__(self, "reasons", tuple(self.reasons) or ("",) * k)
        if len(self.reasons) != k:
            raise ValueError("reasons must have one entry per unit, or none")

    def subset(self, ids: tuple[str, ...] | list[str]) -> UnitSet:
        """The listed units; units not in this set get loose bounds and a small penalty."""
        where = {u: i for i, u in enumerate(self.ids)}
        rows = [where.get(u) for u in ids]

        def pick(values: np.ndarray, default: float) -> np.ndarray:
            return np.array([default if i is None else values[i] for i in rows])

        reasons = tuple("asked for" if i is None else self.reasons[i] for i in rows)
        return UnitSet(tuple(ids), pick(self.lower, -2.0), pick(self.upper, 2.0),
                       pick(self.penalty, 0.05), reasons)


@cache
def load_unit_set(name: str = "pose_units") -> UnitSet:
    """Read a unit set shipped in ``facemime/data`` (default: the pose method's)."""
    return unit_set_from_data(load_data(name), f"{name}.toml")


def unit_set_from_data(data: Mapping[str, Any], file: str = "<units>") -> UnitSet:
    """A unit set from the tables of a file like ``data/pose_units.toml``.

    Parameters
    ----------
    data : mapping
        With a table ``units``: ``ID = { lower, upper, penalty, why }`` a unit, in order.
    file : str
        The file's name, for the error message.

    Raises
    ------
    DataError
        Naming the key that is missing, unknown or of the wrong type.
    ValueError
        If a unit's bounds are reversed or its penalty negative (:class:`UnitSet`).
    """
    check_keys(data, file, "", required=("units",))
    units = as_table(data["units"], file, "units")
    bounds = np.zeros((len(units), 3))  # lower, upper, penalty
    reasons = []
    for row, (uid, unit) in enumerate(units.items()):
        key = f"units.{uid}"
        check_keys(as_table(unit, file, key), file, key, required=_UNIT_KEYS)
        bounds[row] = [as_number(unit[k], file, f"{key}.{k}") for k in _UNIT_KEYS[:3]]
        reasons.append(as_text(unit["why"], file, f"{key}.why"))
    return UnitSet(tuple(units), bounds[:, 0], bounds[:, 1], bounds[:, 2], tuple(reasons))


def visibility_weights(rotation: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(n, P) weight of each point by how much its surface faces the camera.

    Parameters
    ----------
    rotation : (n, 3, 3) array_like
    normals : (P, 3) array_like
        Model-space unit normals at the points.
    """
    nz = np.einsum("nj,pj->np", np.asarray(rotation)[:, 2, :], normals)
    return np.clip(nz / VISIBILITY_RAMP, MIN_VISIBILITY, 1.0)


def rotate_small(omega: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``exp([omega]x) R`` for (n, 3) rotation vectors (radians) and (n, 3, 3) ``R``."""
    return rotation_from_vector(omega) @ rotation


@dataclass(frozen=True, eq=False)
class PoseProblem:
    """The constants of a fit: the shaped mask and the action units at the points.

    Attributes
    ----------
    base : (P, 3) ndarray
        The shaped mean ``g0 + S sigma`` at the points, model units.
    units : (K, P, 3) ndarray
        The action units at the points.
    size : (K,) ndarray
        Largest displacement of each unit over the whole mask, model units.
    lower, upper, penalty : (K,) ndarray
        From the :class:`UnitSet`.
    normals : (P, 3) ndarray
        Outward unit normals of the shaped mask at the points.
    z_weight : float

    Derived on construction, for the sparse normal equations: ``nz_unit``, ``nz_point``
    (nnz,) and ``nz_disp`` (nnz, 3), the nonzero (unit, point) displacements sorted by
    unit, with ``unit_starts`` and ``unit_rows`` (their runs and Hessian rows);
    ``pair_a``, ``pair_b`` (the nonzeros sharing a point), ``pair_starts`` and
    ``pair_cells`` (their runs per (unit, unit) cell), ``pair_point`` (their point) and
    ``pair_dot`` (their displacements' dot product); ``nz_dot_base`` (nnz,) each
    displacement's dot product with the mask's point.
    """

    base: np.ndarray
    units: np.ndarray
    size: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    penalty: np.ndarray
    normals: np.ndarray
    z_weight: float = Z_WEIGHT
    # Derived in __post_init__ (the sparse structure of the normal equations).
    nz_unit: np.ndarray = field(init=False, repr=False)
    nz_point: np.ndarray = field(init=False, repr=False)
    nz_disp: np.ndarray = field(init=False, repr=False)
    unit_rows: np.ndarray = field(init=False, repr=False)
    unit_starts: np.ndarray = field(init=False, repr=False)
    pair_a: np.ndarray = field(init=False, repr=False)
    pair_b: np.ndarray = field(init=False, repr=False)
    pair_starts: np.ndarray = field(init=False, repr=False)
    pair_cells: np.ndarray = field(init=False, repr=False)
    pair_point: np.ndarray = field(init=False, repr=False)
    pair_dot: np.ndarray = field(init=False, repr=False)
    nz_dot_base: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """The nonzero (unit, point) pairs, sorted by unit, and their same-point pairs."""
        moved = np.linalg.norm(self.units, axis=2) > 0  # (K, P)
        unit, point = np.nonzero(moved)
        sparse = {
            "nz_unit": unit,
            "nz_point": point,
            "nz_disp": self.units[unit, point],
            "unit_rows": 7 + np.unique(unit),
            "unit_starts": np.flatnonzero(np.r_[True, unit[1:] != unit[:-1]]) if len(unit)
            else np.zeros(0, dtype=np.int64),
        }
        a, b = np.nonzero(point[:, None] == point[None, :])
        order = np.lexsort((unit[b], unit[a]))
        a, b = a[order], b[order]
        cell = unit[a] * self.n_units + unit[b]
        starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]]) if len(cell) \
            else np.zeros(0, dtype=np.int64)
        disp = self.units[unit, point]
        sparse.update(pair_a=a, pair_b=b, pair_starts=starts, pair_cells=cell[starts],
                      pair_point=point[a], pair_dot=(disp[a] * disp[b]).sum(axis=1),
                      nz_dot_base=(disp * self.base[point]).sum(axis=1))
        for name, value in sparse.items():
            object.__setattr__(self, name, value)

    @classmethod
    def build(cls, model: CandideModel, vertices: np.ndarray, sigma: np.ndarray,
              units: UnitSet | None, *, z_weight: float = Z_WEIGHT) -> PoseProblem:
        """The problem for ``model`` at mask ``vertices`` with shape units ``sigma``.

        ``units`` None fits the pose alone (no action units).
        """
        shaped = model.deform(sigma=sigma)
        normals = vertex_normals(shaped, model.oriented_triangles())[vertices]
        if units is None or not units.ids:
            empty = np.zeros(0)
            return cls(shaped[vertices], np.zeros((0, len(vertices), 3)), empty, empty, empty,
                       empty, normals, z_weight)
        index = [model.action_unit_index(u) for u in units.ids]
        full = model.action_units[index]
        size = np.linalg.norm(full, axis=2).max(axis=1)
        return cls(shaped[vertices], full[:, vertices], size, units.lower, units.upper,
                   units.penalty, normals, z_weight)

    @property
    def n_units(self) -> int:
        return int(self.units.shape[0])


@dataclass(frozen=True, eq=False)
class PoseFit:
    """The fitted pose and action units of each frame.

    Attributes
    ----------
    rotation : (n, 3, 3) ndarray
    scale : (n,) ndarray
        Pixels per model unit.
    translation : (n, 3) ndarray
        Image position (pixels, y down) of the model origin and its depth offset.
    actions : (n, K) ndarray
        Action unit coefficients, CANDIDE's units.
    residual : (n,) ndarray
        RMS image distance (pixels) of the fitted points from the observed ones,
        weighted by visibility and the points' own weights.
    iterations : (n,) ndarray of int
        Accepted steps.
    """

    rotation: np.ndarray
    scale: np.ndarray
    translation: np.ndarray
    actions: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray


class _State:
    """Parameters of a batch of frames, with their prediction.

    ``v = R (s m0 + A b)`` (n, P, 3) and ``pred``, the image points (n, P, 3).
    """

    def __init__(self, problem: PoseProblem, rotation, scale, b, t) -> None:
        self.rotation, self.scale, self.b, self.t = rotation, scale, b, t
        n, n_points = len(rotation), len(problem.base)
        rt = rotation.transpose(0, 2, 1)
        u = (scale[:, None] * problem.base.reshape(-1)
             + b @ problem.units.reshape(problem.n_units, 3 * n_points))
        self.v = u.reshape(n, n_points, 3) @ rt
        self.pred = self.v * IMAGE_FLIP + t[:, None, :]

    def subset(self, where: np.ndarray) -> _State:
        out = _State.__new__(_State)
        for name in _STATE_ARRAYS:
            setattr(out, name, getattr(self, name)[where])
        return out

    def put(self, where: np.ndarray, other: _State, mask: np.ndarray | None = None) -> None:
        """Write ``other``'s frames (those of ``mask``) into this state's frames ``where``."""
        for name in _STATE_ARRAYS:
            value = getattr(other, name)
            if mask is None:
                getattr(self, name)[where] = value
            else:
                getattr(self, name)[where[mask]] = value[mask]


_STATE_ARRAYS = ("rotation", "scale", "b", "t", "v", "pred")


def _cost(problem: PoseProblem, residual: np.ndarray, weight: np.ndarray,
          b: np.ndarray) -> np.ndarray:
    data = np.einsum("npi,npi->n", residual * residual, weight)
    return data + (problem.penalty * (problem.size * b) ** 2).sum(axis=1)


def _weights(problem: PoseProblem, rotation: np.ndarray, point_weight: np.ndarray
             ) -> np.ndarray:
    w = visibility_weights(rotation, problem.normals) * point_weight
    return w[:, :, None] * np.array([1.0, 1.0, problem.z_weight])


def _initial_scale(problem: PoseProblem, observed: np.ndarray, rotation: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Scale and translation from the 2D spread of the points about their centroid."""
    rotated = problem.base @ rotation.transpose(0, 2, 1)
    model_2d = (rotated * IMAGE_FLIP)[..., :2]
    obs_2d = observed[..., :2]
    mc = model_2d - model_2d.mean(axis=1, keepdims=True)
    oc = obs_2d - obs_2d.mean(axis=1, keepdims=True)
    scale = np.sqrt((oc ** 2).sum(axis=(1, 2)) / np.maximum((mc ** 2).sum(axis=(1, 2)), 1e-12))
    t = np.zeros((len(observed), 3))
    t[:, :2] = obs_2d.mean(axis=1) - scale[:, None] * model_2d.mean(axis=1)
    t[:, 2] = (observed[..., 2] - scale[:, None] * rotated[..., 2]).mean(axis=1)
    return scale, t


def _dense_jacobian_t(v: np.ndarray, rm0: np.ndarray) -> np.ndarray:
    """(n, 7, P, 3) transposed Jacobian of the prediction in (omega, s, t), from the
    state's ``v`` and the rotated mask ``R m0`` (both (n, P, 3))."""
    jt = np.zeros((len(v), 7) + v.shape[1:])
    # d(F exp([w]x) v)/dw at w = 0 is F (-[v]x); one row of jt per component of w.
    jt[:, 0, :, 1], jt[:, 0, :, 2] = v[..., 2], v[..., 1]
    jt[:, 1, :, 0], jt[:, 1, :, 2] = v[..., 2], -v[..., 0]
    jt[:, 2, :, 0], jt[:, 2, :, 1] = -v[..., 1], -v[..., 0]
    jt[:, 3] = rm0 * IMAGE_FLIP
    for axis in range(3):
        jt[:, 4 + axis, :, axis] = 1.0
    return jt


def _normal_equations(problem: PoseProblem, state: _State, observed: np.ndarray,
                      weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton ``J'WJ`` (n, p, p) and ``J'W e`` (n, p), p = 7 + K, ordered
    ``(omega, s, t, b)``.

    The action-unit columns are sparse (a unit moves a few of the points), so their
    blocks are summed over the nonzero (unit, point) pairs only. ``weight`` (n, P, 3)
    must be as :func:`_weights` makes it: a point's weight times ``(1, 1, z_weight)``.
    """
    n, k = len(observed), problem.n_units
    rt = state.rotation.transpose(0, 2, 1)
    rm0 = problem.base @ rt
    jt = _dense_jacobian_t(state.v, rm0)
    dense = jt * weight[:, None]  # W-weighted
    residual = observed - state.pred
    hessian = np.zeros((n, 7 + k, 7 + k))
    gradient = np.zeros((n, 7 + k))
    flat_w = dense.reshape(n, 7, -1)
    hessian[:, :7, :7] = flat_w @ jt.reshape(n, 7, -1).transpose(0, 2, 1)
    gradient[:, :7] = (flat_w @ residual.reshape(n, -1, 1))[..., 0]
    if k:
        # Each point's weight is c (1, 1, z_weight) (see _weights), so with z the depth of
        # a rotated displacement R a, (F R a)' W (F R a') = c (a.a' - (1 - zw) z z'): the
        # dot products a.a' are the problem's constants, and only scalars are gathered.
        zw = problem.z_weight
        c = weight[..., 0]
        rd = problem.nz_disp @ rt  # (n, nnz, 3): R a of each nonzero (unit, point)
        z = rd[..., 2]
        cq = c[:, problem.nz_point]
        cz = cq * z
        # b-b blocks: pairs of nonzeros on the same point, summed per (unit, unit).
        products = (c[:, problem.pair_point] * problem.pair_dot
                    - (1.0 - zw) * cz[:, problem.pair_a] * z[:, problem.pair_b])
        sums = np.add.reduceat(products, problem.pair_starts, axis=1)
        block = np.zeros((n, k * k))
        block[:, problem.pair_cells] = sums
        hessian[:, 7:, 7:] = block.reshape(n, k, k) + np.diag(
            problem.penalty * problem.size ** 2)
        # b-pose blocks and the b gradient, summed per unit: c (F R a)' D (column of the
        # pose's Jacobian), D = diag(1, 1, zw), written out.
        v = state.v[:, problem.nz_point]
        x, y = cq * rd[..., 0], cq * rd[..., 1]
        zz = zw * cz
        cross = np.empty(rd.shape[:2] + (7,))
        cross[..., 0] = zz * v[..., 1] - y * v[..., 2]
        cross[..., 1] = x * v[..., 2] - zz * v[..., 0]
        cross[..., 2] = y * v[..., 0] - x * v[..., 1]
        cross[..., 3] = (cq * problem.nz_dot_base
                         - (1.0 - zw) * cz * rm0[:, problem.nz_point, 2])
        cross[..., 4], cross[..., 5], cross[..., 6] = x, -y, zz
        grad_b = np.einsum("nqi,nqi->nq", cross[..., 4:], residual[:, problem.nz_point])
        cross = np.add.reduceat(cross, problem.unit_starts, axis=1)  # (n, K', 7)
        hessian[:, problem.unit_rows, :7] = cross
        hessian[:, :7, problem.unit_rows] = cross.transpose(0, 2, 1)
        gradient[:, problem.unit_rows] = np.add.reduceat(grad_b, problem.unit_starts, axis=1)
        gradient[:, 7:] -= problem.penalty * problem.size ** 2 * state.b
    return hessian, gradient


def _hold_bound_units(hessian: np.ndarray, gradient: np.ndarray, state: _State,
                      problem: PoseProblem) -> None:
    """Take the units held at a bound out of the step (in place): an active set.

    A unit at its lower bound whose descent direction points further down (or at its
    upper bound, up) keeps its value this step: its row and column of ``J'WJ`` become
    those of the identity and its gradient zero. Clipping the full step instead leaves
    the other units' steps computed for a move that did not happen, so every step is
    rejected and the solver stalls with the units beside a pinned one unfitted (a smile
    with the corner depressor at its bound left the outer corners' raise at -0.01
    where 0.01 costs less).
    """
    k = problem.n_units
    if not k:
        return
    alpha = state.b / state.scale[:, None]
    span = np.maximum(problem.upper - problem.lower, 1e-12) * 1e-6
    g = gradient[:, 7:]
    held = (((alpha <= problem.lower + span) & (g < 0))
            | ((alpha >= problem.upper - span) & (g > 0)))
    if not held.any():
        return
    rows = np.nonzero(held)
    hessian[rows[0], 7 + rows[1], :] = 0.0
    hessian[rows[0], :, 7 + rows[1]] = 0.0
    hessian[rows[0], 7 + rows[1], 7 + rows[1]] = 1.0
    gradient[rows[0], 7 + rows[1]] = 0.0


def _start(problem: PoseProblem, observed: np.ndarray, rotation: np.ndarray,
           warm: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> _State:
    """The starting state of frames: scale and translation from the points' spread and
    no action, or the warm start's."""
    if warm is None:
        scale, t = _initial_scale(problem, observed, rotation)
        b = np.zeros((len(observed), problem.n_units))
    else:
        scale, t, actions = warm
        b = actions * scale[:, None]
    return _State(problem, rotation.copy(), scale, b, t)


def _solve_frames(problem: PoseProblem, observed: np.ndarray, rotation: np.ndarray,
                  point_weight: np.ndarray, iterations: int, tolerance: float,
                  warm: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                  out: list[np.ndarray]) -> None:
    """Levenberg-Marquardt on every frame, ``_POOL`` frames at a time, into ``out``.

    Each frame is solved alone (its own damping and stopping), so the frames are batched
    only for speed: a pool of slots steps together, and a frame that stops hands its
    slot to the next frame of the clip, so every step but the last few is a full batch.
    ``observed`` is read (as float64) only as its frames enter the pool.
    """
    n, p = len(observed), 7 + problem.n_units
    # a cold start weighs the points by the pose after two steps, a warm start after one
    settle = 2 if warm is None else 1
    size = min(_POOL, n)

    def load(first: int, count: int):
        rows = slice(first, first + count)
        obs = np.array(observed[rows], dtype=np.float64)
        start = None if warm is None else (
            np.array(warm[0][rows], dtype=np.float64), np.array(warm[1][rows], dtype=np.float64),
            np.array(warm[2][rows], dtype=np.float64))
        return (obs, _start(problem, obs, rotation[rows], start),
                np.array(point_weight[rows], dtype=np.float64))

    obs, state, pw = load(0, size)
    frame = np.arange(size)
    weight = _weights(problem, state.rotation, pw)
    cost = _cost(problem, obs - state.pred, weight, state.b)
    damping = np.full(size, 1e-3)
    steps = np.zeros(size, dtype=np.int64)
    age = np.zeros(size, dtype=np.int64)
    following = size  # the next frame to enter the pool
    diagonal = np.arange(p)
    while True:
        active = np.flatnonzero(frame >= 0)
        if not len(active):
            break
        settling = active[age[active] == settle]
        if len(settling):  # the head's pose is known now: weigh the points by it
            sub = state.subset(settling)
            weight[settling] = _weights(problem, sub.rotation, pw[settling])
            cost[settling] = _cost(problem, obs[settling] - sub.pred, weight[settling], sub.b)
        everyone = len(active) == size  # (a full pool, or a live frame: no copies)
        sub, o, w = ((state, obs, weight) if everyone
                     else (state.subset(active), obs[active], weight[active]))
        hessian, gradient = _normal_equations(problem, sub, o, w)
        _hold_bound_units(hessian, gradient, sub, problem)
        hessian[:, diagonal, diagonal] *= 1.0 + damping[active, None]
        hessian[:, diagonal, diagonal] += 1e-9
        delta = np.linalg.solve(hessian, gradient[..., None])[..., 0]
        new_s = np.maximum(sub.scale + delta[:, 3], 1e-9)
        new_b = np.clip(sub.b + delta[:, 7:], new_s[:, None] * problem.lower,
                        new_s[:, None] * problem.upper)
        trial = _State(problem, rotate_small(delta[:, :3], sub.rotation), new_s, new_b,
                       sub.t + delta[:, 4:7])
        new_cost = _cost(problem, o - trial.pred, w, new_b)
        old_cost = cost[active]
        better = new_cost <= old_cost
        gain = np.where(better, (old_cost - new_cost) / np.maximum(old_cost, 1e-300), 0.0)
        if everyone and better.all():
            state = trial
        else:
            state.put(active, trial, better)
        cost[active] = np.where(better, new_cost, old_cost)
        steps[active] += better
        damping[active] = np.where(better, np.maximum(damping[active] / 3.0, 1e-7),
                                   damping[active] * 4.0)
        done = ((better & (gain < tolerance)) | (damping[active] > 1e6)) \
            & (age[active] >= settle)
        age[active] += 1
        finished = active[done | (age[active] >= iterations)]
        if not len(finished):
            continue
        rows = frame[finished]
        for array, value in zip(out, (
                state.rotation[finished], state.scale[finished], state.t[finished],
                state.b[finished] / state.scale[finished, None],
                _rms(obs[finished] - state.pred[finished], weight[finished]),
                steps[finished]), strict=True):
            array[rows] = value
        frame[finished] = -1
        count = min(len(finished), n - following)
        if count:  # the next frames take the freed slots
            slots = finished[:count]
            o_new, s_new, pw_new = load(following, count)
            obs[slots], pw[slots] = o_new, pw_new
            state.put(slots, s_new)
            weight[slots] = _weights(problem, s_new.rotation, pw_new)
            cost[slots] = _cost(problem, o_new - s_new.pred, weight[slots], s_new.b)
            damping[slots], steps[slots], age[slots] = 1e-3, 0, 0
            frame[slots] = np.arange(following, following + count)
            following += count


def _rms(residual: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(n,) weighted RMS image distance of (n, P, 3) residuals, weights (n, P, 3)."""
    w = weight[..., 0]
    return np.sqrt(((residual[..., :2] ** 2).sum(axis=2) * w).sum(axis=1) / w.sum(axis=1))


def reprojection_residual(observed: np.ndarray, problem: PoseProblem, rotation: np.ndarray,
                          scale: np.ndarray, translation: np.ndarray, actions: np.ndarray,
                          *, point_weight: np.ndarray | None = None) -> np.ndarray:
    """(n,) the residual :func:`solve_pose` reports, for given parameters (e.g. smoothed).

    Parameters as :class:`PoseFit`'s; ``observed`` and ``point_weight`` as
    :func:`solve_pose`'s.
    """
    obs = np.asarray(observed)  # read as float64 a chunk at a time
    rotation = np.asarray(rotation, dtype=np.float64)
    scale = np.asarray(scale, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    pw = np.ones(obs.shape[1]) if point_weight is None else np.asarray(point_weight, float)
    out = np.empty(len(obs))
    for start in range(0, len(obs), _CHUNK):  # in chunks: memory flat in the clip's length
        c = slice(start, start + _CHUNK)
        weight = pw[c] if pw.ndim == 2 else pw
        state = _State(problem, rotation[c], scale[c], actions[c] * scale[c, None],
                       translation[c])
        out[c] = _rms(np.asarray(obs[c], dtype=np.float64) - state.pred,
                      _weights(problem, rotation[c], weight))
    return out


def solve_pose(
    observed: np.ndarray,
    problem: PoseProblem,
    rotation: np.ndarray,
    *,
    point_weight: np.ndarray | None = None,
    iterations: int = 10,
    tolerance: float = 1e-4,
    warm: PoseFit | None = None,
) -> PoseFit:
    """Fit pose, scale, translation and action units to every frame.

    Parameters
    ----------
    observed : (n, P, 3) array_like
        ``x, y`` pixels (y down) and depth towards the camera (``-z`` of MediaPipe, in
        pixels) of each point; every value finite.
    problem : PoseProblem
    rotation : (n, 3, 3) array_like
        Starting head rotation of each frame (MediaPipe's, or the previous frame's).
    point_weight : (P,) or (n, P) array_like, optional
        Extra weight of each point (default 1).
    iterations : int, default 10
        Most Levenberg-Marquardt steps tried.
    tolerance : float, default 1e-4
        A frame stops when a step lowers its cost by less than this fraction.
    warm : PoseFit, optional
        A fit of the same n frames to start from (its scale, translation and units;
        ``rotation`` is still the starting rotation): the live loop's last frame. The
        points are weighed by the pose after the first step, and a frame may stop after
        its second, where a cold start takes at least three.

    Returns
    -------
    PoseFit

    Raises
    ------
    ValueError
        If the shapes disagree, or a point or a starting rotation is not finite.
    """
    obs = np.asarray(observed)  # read as float64 as frames enter the pool
    rot = np.asarray(rotation, dtype=np.float64)
    n_points = len(problem.base)
    n = len(obs)
    if obs.shape != (n, n_points, 3) or rot.shape != (n, 3, 3):
        raise ValueError(f"observed must be (n, {n_points}, 3) and rotation "
                         f"(n, 3, 3), got {obs.shape} and {rot.shape}")
    if not (np.isfinite(obs).all() and np.isfinite(rot).all()):
        raise ValueError("observed points and starting rotations must be finite")
    if warm is not None:
        parts = (warm.scale, warm.translation, warm.actions)
        if (np.shape(warm.scale) != (n,) or np.shape(warm.translation) != (n, 3)
                or np.shape(warm.actions) != (n, problem.n_units)):
            raise ValueError(f"warm must be a fit of the same {n} frames and "
                             f"{problem.n_units} units")
        if not all(np.isfinite(a).all() for a in parts):
            raise ValueError("a warm start must be finite")
    pw = np.broadcast_to(np.ones(n_points) if point_weight is None
                         else np.asarray(point_weight, dtype=np.float64), (n, n_points))
    out = [np.empty((n, 3, 3)), np.empty(n), np.empty((n, 3)), np.empty((n, problem.n_units)),
           np.empty(n), np.empty(n, dtype=np.int64)]
    _solve_frames(problem, obs, rot, pw, iterations, tolerance,
                  None if warm is None else parts, out)
    return PoseFit(*out)
