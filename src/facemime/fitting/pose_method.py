"""The pose method: CANDIDE-3 with full 3D head pose fitted to every frame.

Per frame, by Gauss-Newton on the reprojection error of the dense correspondence table
(:mod:`.pose`): head rotation, scale, image position and every action unit of
``data/pose_units.toml`` (bounded, lightly penalised); the shape units jointly over several
neutral frames (:mod:`.identity`), or given; a per-frame confidence
(:mod:`.confidence`); zero-lag smoothing of every channel (:mod:`.smoothing`), with the
rotations smoothed on the rotation group.

The camera is weak perspective with an assumed focal length (:data:`FOCAL_PER_WIDTH`):
the head's distance shows only as the fitted scale, which :data:`MM_PER_UNIT` turns into
an estimate in millimetres (``depth_mm``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import UsageError
from ..model.candide import (
    CandideModel,
    euler_degrees,
    mean_rotation,
    rotation_from_vector,
    rotation_matrix_degrees,
    rotation_vector,
)
from ..performance import Camera, Performance, RegionNeutrality, SmoothingReport
from .confidence import LOW_CONFIDENCE, frame_confidence, inside_fraction
from .correspondence import Correspondences, load_correspondences
from .dense import row_weights
from .identity import fit_identity, visible_shape_units
from .neutral import reference_actions
from .pose import PoseProblem, UnitSet, load_unit_set, reprojection_residual, solve_pose
from .result import (
    FrameFits,
    blank_source,
    check_neutral_frames,
    face_frames,
    outer_eye_distance,
    scatter,
    to_performance,
)
from .smoothing import MODES as SMOOTHING_MODES
from .smoothing import channel_parameters, jitter, smooth

__all__ = ["fit_pose_points", "pose_fits", "pose_observations", "mediapipe_rotation",
           "FOCAL_PER_WIDTH", "MM_PER_UNIT", "POSE_CHANNELS"]

#: Focal length of the assumed camera, as a multiple of the frame width (a 500 px lens
#: for 640 px frames, the usual guess for an uncalibrated webcam).
FOCAL_PER_WIDTH = 500.0 / 640.0
#: Millimetres per CANDIDE-3 model unit: the mean shape's outer eye corners (0.94 units
#: apart) taken as an adult's 90 mm.
MM_PER_UNIT = 90.0 / 0.94
#: The smoothed channels before the action units, as ``data/smoothing.toml`` names them.
POSE_CHANNELS = ("yaw", "pitch", "roll", "tx", "ty", "tz", "scale")


def pose_observations(landmarks: np.ndarray, table: Correspondences) -> np.ndarray:
    """(n, P, 3) points for the pose method from a track's (n, 478, 3) landmarks.

    ``x, y`` pixels as tracked; depth ``-z`` (MediaPipe's z grows away from the camera).
    """
    points = np.asarray(landmarks)[:, table.landmarks]
    if not np.issubdtype(points.dtype, np.floating):
        points = points.astype(np.float64)
    # In the track's own precision (float32): the fit reads it as float64 a chunk at a
    # time, and the values are the same (the conversion, like the sign, is exact).
    return points * np.array([1.0, 1.0, -1.0], dtype=points.dtype)


def mediapipe_rotation(transform: np.ndarray) -> np.ndarray:
    """(n, 3, 3) head rotations from MediaPipe's matrices, to start the pose method.

    The rotation part of each matrix, made orthonormal (nearest rotation by SVD); a frame
    without a matrix takes the nearest frame's that has one, and the identity when none
    has. MediaPipe's canonical face and CANDIDE-3's mean shape share their axes to within
    about 2 degrees (:func:`~.dense.similarity_fit`).
    """
    m = np.asarray(transform, dtype=np.float64)[..., :3, :3]
    out = np.broadcast_to(np.eye(3), m.shape).copy()
    good = np.isfinite(m).all(axis=(1, 2))
    if good.any():
        u, _, vt = np.linalg.svd(m[good])
        d = np.sign(np.linalg.det(u @ vt))
        u[:, :, 2] *= d[:, None]
        out[good] = u @ vt
        # A frame without a matrix starts from the nearest frame that has one.
        have = np.flatnonzero(good)
        missing = np.flatnonzero(~good)
        if len(missing):
            right = np.clip(np.searchsorted(have, missing), 0, len(have) - 1)
            left = np.clip(right - 1, 0, len(have) - 1)
            nearer = np.where(np.abs(have[left] - missing) <= np.abs(have[right] - missing),
                              have[left], have[right])
            out[missing] = out[nearer]
    return out


def _smooth_pose(rotation: np.ndarray, position: np.ndarray, scale: np.ndarray,
                 actions: np.ndarray, time: np.ndarray, ok: np.ndarray,
                 unit_size: np.ndarray, mode: str, channels: tuple[str, ...]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                            np.ndarray]:
    """Smooth the fitted channels in comparable units (see :mod:`.smoothing`).

    Rotations are smoothed on the rotation group: as axis-angle vectors (degrees) about
    their mean rotation, so a roll through 180 degrees (where the angles jump by 360)
    smooths as the small turn it is.

    Returns
    -------
    rotation, position, scale, actions : ndarray
        Smoothed, NaN on frames without a face.
    before, after : (C,) ndarray
        Each channel's jitter before and after.
    """
    face = float(np.median(scale[ok]))
    mean = mean_rotation(rotation_matrix_degrees(rotation[ok]))
    turned = np.full_like(rotation, np.nan)
    turned[ok] = np.degrees(rotation_vector(mean.T @ rotation_matrix_degrees(rotation[ok])))
    table = np.column_stack([turned, position / face, scale / face,
                             actions * unit_size])
    table[~ok] = np.nan
    params = channel_parameters(channels)
    before = jitter(table, ok)
    out = smooth(table, time, params, mode)
    after = jitter(out, ok)
    out[~ok] = np.nan
    rotation = np.full_like(rotation, np.nan)
    rotation[ok] = euler_degrees(mean @ rotation_from_vector(np.radians(out[ok, :3])))
    return (rotation, out[:, 3:6] * face, out[:, 6] * face,
            out[:, 7:] / np.where(unit_size > 0, unit_size, 1.0), before, after)


def pose_fits(obs: np.ndarray, model: CandideModel, table: Correspondences, ok: np.ndarray,
              problem: PoseProblem, unit_ids: tuple[str, ...], sigma: np.ndarray,
              rotation: np.ndarray, time: np.ndarray, smoothing: str,
              frame_size: tuple[int, int]) -> FrameFits:
    """The pose method on checked input (:func:`fit_pose_points` checks it).

    Parameters
    ----------
    obs : (n, P, 3) ndarray
        Points at ``table``'s rows (:func:`pose_observations`).
    model : CandideModel
    table : Correspondences
    ok : (n,) ndarray of bool
        Frames with a face.
    problem : PoseProblem
        The shaped model at the table's vertices, with its action units.
    unit_ids : tuple of str
        The action units of ``problem``.
    sigma : (L,) ndarray
        The shape units ``problem`` was built with.
    rotation : (n, 3, 3) ndarray
        Each frame's starting rotation.
    time : (n,) ndarray
        Seconds.
    smoothing : {'offline', 'causal', 'none'}
    frame_size : (int, int)
        Width and height, pixels (0: unknown).

    Returns
    -------
    FrameFits
        With confidence, ``depth_mm``, the smoothing report and the camera.
    """
    weight = row_weights(table)
    result = solve_pose(obs[ok], problem, rotation[ok], point_weight=weight)
    rotation_deg = scatter(ok, euler_degrees(result.rotation))
    position = scatter(ok, result.translation)  # x, y pixels and the depth offset, pixels
    scale = scatter(ok, result.scale)
    actions = scatter(ok, result.actions)
    residual = scatter(ok, result.residual)
    eye_distance = outer_eye_distance(obs, table, ok)
    with np.errstate(invalid="ignore", divide="ignore"):
        confidence = frame_confidence(residual / eye_distance,
                                      inside_fraction(obs[..., :2], *frame_size))
    confidence[~ok] = 0.0

    report = SmoothingReport(mode=smoothing)
    if smoothing != "none" and ok.sum() > 1:
        channels = (*POSE_CHANNELS, *unit_ids)
        (rotation_deg, position, scale, actions, before, after) = _smooth_pose(
            rotation_deg, position, scale, actions, time, ok, problem.size, smoothing, channels)
        report = SmoothingReport(mode=smoothing, channels=channels, raw=before, smoothed=after)
        # The residual of the mask as stored: the smoothed one.
        residual[ok] = reprojection_residual(
            obs[ok], problem, rotation_matrix_degrees(rotation_deg[ok]), scale[ok], position[ok],
            actions[ok], point_weight=weight)

    width = frame_size[0]
    focal = FOCAL_PER_WIDTH * width if width > 0 else np.nan
    return FrameFits(
        method="pose",
        shape_units=sigma,
        shape_units_fitted=tuple(u for u, k in zip(
            model.shape_unit_ids, visible_shape_units(model, table.vertices), strict=True)
            if k),
        action_unit_ids=unit_ids,
        time=time,
        success=ok,
        scale=scale,
        rotation=rotation_deg,
        translation=position[:, :2],
        actions=actions,
        residual=residual,
        eye_distance=eye_distance,
        confidence=confidence,
        depth_mm=focal * MM_PER_UNIT / scale,
        smoothing=report,
        camera=Camera(model="weak perspective", focal_px=focal, mm_per_model_unit=MM_PER_UNIT),
        low_confidence_threshold=LOW_CONFIDENCE,
    )


def fit_pose_points(
    observed: np.ndarray,
    model: CandideModel,
    *,
    correspondences: Correspondences | None = None,
    success: np.ndarray | None = None,
    neutral_frames: Sequence[int] = (0,),
    rotation: np.ndarray | None = None,
    units: UnitSet | None = None,
    smoothing: str | None = None,
    time: np.ndarray | None = None,
    frame_size: tuple[int, int] = (0, 0),
    vertices: bool = False,
    source: dict | None = None,
    neutral_frame_chosen: str = "given",
    rest_frames: Mapping[str, Sequence[int]] | None = None,
    shape_units: np.ndarray | None = None,
    neutral_actions: np.ndarray | None = None,
    neutrality: Mapping[str, RegionNeutrality] | None = None,
) -> Performance:
    """Fit CANDIDE-3 with full head pose to 3D points at the correspondences.

    Parameters
    ----------
    observed : (n, P, 3) array_like
        ``x, y`` image pixels (y down) and depth towards the camera (pixels, any
        offset) at each correspondence; NaN in frames without a face.
    model : CandideModel
    correspondences : Correspondences, optional
        Default: the dense table ``mediapipe_candide_dense``.
    success : (n,) array_like of bool, optional
        Frames with a face (default: frames without NaN).
    neutral_frames : sequence of int
        Frames to fit the shape units on together (``alpha = 0`` there), most neutral
        first; with ``shape_units`` given, only the first counts: the performance's
        ``neutral_frame``, the rest of the head pose in animation.
    rotation : (n, 3, 3) array_like, optional
        Starting head rotation of each frame (default: frontal).
    units : UnitSet, optional
        Action units with bounds and penalties (default: ``data/pose_units.toml``).
    smoothing : {'offline', 'causal', 'none'}, optional
        Temporal smoothing of the fitted channels (default: ``offline`` when ``time`` is
        given, else ``none``: the filters' cutoffs are in Hz).
    time : (n,) array_like, optional
        Seconds, increasing (default: the frame index).
    frame_size : (int, int)
        Width and height of the frames, for the camera's focal length and the
        confidence (0: unknown).
    vertices : bool, default False
        Keep every fitted vertex in the image (``vertices_2d``).
    source : dict, optional
        Recorded as the performance's source.
    neutral_frame_chosen : str
        ``auto``, ``given`` or ``from:<file>``, recorded.
    rest_frames : mapping, optional
        Region name (``mouth``, ``eyes``, ``brows``: ``data/neutral_regions.toml``) to its
        rest frames, whose median action units are the neutral reference of the region's
        units (:func:`~.neutral.reference_actions`). Default: ``neutral_frames`` for
        every region.
    shape_units : (L,) array_like, optional
        The identity, fitted elsewhere (a neutral photo): no identity fit here.
    neutral_actions : (K,) array_like, optional
        The neutral reference of the action units, given (NaN: from ``rest_frames``).
    neutrality : mapping, optional
        Region name to :class:`~facemime.performance.RegionNeutrality`, recorded.

    Returns
    -------
    Performance
        ``method`` ``pose``, with ``depth_mm``, ``neutral_actions`` the neutral
        reference, and the smoothing report.

    Raises
    ------
    UsageError
        For neutral frames out of range or without a face, an unknown smoothing mode, or
        action units the model lacks or the table's points cannot show.
    """
    table = (correspondences if correspondences is not None
             else load_correspondences("mediapipe_candide_dense"))
    obs = np.asarray(observed)
    if not np.issubdtype(obs.dtype, np.floating):
        obs = obs.astype(np.float64)
    if obs.ndim != 3 or obs.shape[1:] != (len(table), 3):
        raise ValueError(f"observed must be (n, {len(table)}, 3), got {obs.shape}")
    n = len(obs)
    ok = face_frames(obs, success)
    if smoothing is None:
        smoothing = "none" if time is None else "offline"
    if smoothing not in SMOOTHING_MODES:
        raise UsageError(f"unknown smoothing {smoothing!r}; expected one of "
                         f"{', '.join(SMOOTHING_MODES)}")
    neutral = check_neutral_frames(neutral_frames, ok)
    units = load_unit_set() if units is None else units
    for unit in units.ids:
        if unit not in model.action_unit_ids:
            raise UsageError(f"the model has no action unit {unit!r}")
    rot0 = (np.broadcast_to(np.eye(3), (n, 3, 3)) if rotation is None
            else np.asarray(rotation, dtype=np.float64))
    t = np.arange(n, dtype=float) if time is None else np.asarray(time, dtype=float)

    if shape_units is None:
        sigma, _ = fit_identity(obs[neutral], model, table.vertices, rot0[neutral],
                                point_weight=row_weights(table))
    else:
        sigma = np.asarray(shape_units, dtype=np.float64)
        if sigma.shape != (model.n_shape_units,):
            raise ValueError(f"shape_units must be ({model.n_shape_units},), got {sigma.shape}")
    problem = PoseProblem.build(model, table.vertices, sigma, units)
    unseen = [u for u, moved in zip(units.ids, np.abs(problem.units).sum(axis=(1, 2)) > 0,
                                    strict=True) if not moved]
    if unseen:
        raise UsageError(f"action units {', '.join(unseen)} move none of the "
                         f"{len(table)} points of {table.name!r}")
    fits = pose_fits(obs, model, table, ok, problem, units.ids, sigma, rot0, t, smoothing,
                     frame_size)

    rest = {r: [int(f) for f in frames] for r, frames in (rest_frames or {}).items()}
    reference = reference_actions(fits.actions, units.ids, rest, neutral)
    if neutral_actions is not None:
        given = np.asarray(neutral_actions, dtype=np.float64)
        reference = np.where(np.isfinite(given), given, reference)
    return to_performance(
        fits, model, neutral_frame=neutral[0],
        neutral_frames=neutral if shape_units is None else (),
        neutral_frame_chosen=neutral_frame_chosen,
        source=source if source is not None else blank_source(n, *frame_size),
        neutral_actions=reference, neutrality=neutrality, vertices=vertices)
