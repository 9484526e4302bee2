"""Fitting CANDIDE-3 to tracked landmarks: a :class:`~facemime.performance.Performance`.

:func:`fit` takes a :class:`~facemime.tracking.track.Track` and :class:`FitOptions`
(checked when made), whose method is one of :data:`METHODS`:

``pose`` (the default, :func:`fit_pose_points`)
    3D head pose, scale and translation with every action unit of
    ``data/pose_units.txt`` (bounded, lightly penalised), by Gauss-Newton on the
    reprojection error of the dense correspondence table (:mod:`.pose`); the shape units
    jointly over several automatic neutral frames (:mod:`.identity`), and each action
    unit's neutral reference from the rest frames of its region of the face
    (:mod:`.neutral`), or both from a separate neutral recording; a per-frame
    confidence (:mod:`.confidence`) and zero-lag smoothing (:mod:`facemime.fitting.smoothing`).
``paper`` (:func:`fit_points`)
    The report's method, exactly: on the neutral frame the observable shape units with
    ``alpha = 0``, then on every frame, with ``sigma`` fixed, scale, translation and the
    report's six action units by linear least squares in 2D (:mod:`.paper`).

:func:`fit_points` and :func:`fit_pose_points` take the points at the correspondences
directly (synthetic data, other detectors).
:func:`fit_source` tracks (or loads) a video, photo or track file and fits it.
"""

from __future__ import annotations

import dataclasses
import logging
import numbers
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._checks import one_of
from ..errors import InputError, NoFaceError, OptionError, UsageError
from ..model.candide import (
    CandideModel,
    mean_rotation,
    model_to_image,
    rotation_from_vector,
    rotation_matrix_degrees,
    rotation_vector,
)
from ..performance import Performance, RegionNeutrality
from ..tracking.track import Track
from ..tracking.tracker import ProgressCallback, TrackOptions
from .confidence import LOW_CONFIDENCE, frame_confidence, inside_fraction
from .correspondence import Correspondences, load_correspondences
from .dense import row_weights
from .gaze import corner_axes, gaze_angles
from .identity import fit_identity, visible_shape_units
from .neutral import (
    NeutralEstimate,
    choose_neutral_frame,
    estimate_neutral,
    given_neutral,
    neutrality_problems,
    occluded_frames,
    reference_actions,
)
from .paper import (
    LEFT_EYE_CORNERS,
    PAPER_ACTION_UNITS,
    RIGHT_EYE_CORNERS,
    ROLL_CONFOUNDED_SHAPE_UNITS,
    eye_roll,
    observable_units,
    rotate_points,
    solve_linear,
)
from .pose import (
    PoseProblem,
    UnitSet,
    euler_degrees,
    load_unit_set,
    reprojection_residual,
    solve_pose,
)
from .smoothing import MODES as SMOOTHING_MODES
from .smoothing import channel_parameters, jitter, smooth

__all__ = ["fit", "fit_source", "FitOptions", "fit_points", "fit_pose_points", "METHODS", "AUTO",
           "PAPER_ACTION_UNITS", "paper_shape_units", "pose_observations", "mediapipe_rotation",
           "neutral_recording"]

METHODS = ("pose", "paper")

log = logging.getLogger(__name__)


def _action_indices(model: CandideModel, units: Sequence[str]) -> list[int]:
    indices = []
    for unit in units:
        try:
            indices.append(model.action_unit_index(unit))
        except KeyError as exc:
            raise UsageError(exc.args[0]) from None
    if len(set(indices)) != len(indices):
        raise UsageError(f"action units listed twice: {', '.join(units)}")
    return indices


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
    """
    table = (correspondences if correspondences is not None
             else load_correspondences("mediapipe_candide_paper"))
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (len(table), 2):
        raise ValueError(f"points must be (n, {len(table)}, 2), got {p.shape}")
    n = p.shape[0]
    ok = np.isfinite(p).all(axis=(1, 2)) if success is None else np.asarray(success, bool).copy()
    ok &= np.isfinite(p).all(axis=(1, 2))
    if not 0 <= neutral_frame < n:
        raise UsageError(f"neutral frame {neutral_frame} is out of range: there are {n} frames")
    if not ok[neutral_frame]:
        raise UsageError(f"neutral frame {neutral_frame} has no face")
    au = _action_indices(model, action_units)
    try:
        left, right = table.rows_of(LEFT_EYE_CORNERS), table.rows_of(RIGHT_EYE_CORNERS)
    except KeyError as exc:
        raise UsageError(f"the paper method needs the eye corners: {exc.args[0]}") from None
    _check_observable(model, table, au)

    # Eq. 2: rotate every frame upright about the eyes.
    angle, centre = eye_roll(np.where(ok[:, None, None], p, 0.0), left, right)
    upright = rotate_points(p, -angle, centre)

    # Step 1: shape units on the neutral frame, alpha = 0.
    g0 = model.vertices[table.vertices]
    su_keep = paper_shape_units(model, table)
    shape = solve_linear(upright[neutral_frame][None], g0,
                         model.shape_units[su_keep][:, table.vertices])
    sigma = np.zeros(model.n_shape_units)
    sigma[su_keep] = shape.coefficients[0]

    # Step 2: every frame, sigma fixed.
    shaped = model.deform(sigma=sigma)
    units = model.action_units[au][:, table.vertices]
    frames = solve_linear(upright[ok], shaped[table.vertices], units)

    scale = np.full(n, np.nan)
    actions = np.full((n, len(au)), np.nan)
    translation = np.full((n, 2), np.nan)
    rotation = np.full((n, 3), np.nan)
    residual = np.full(n, np.nan)
    scale[ok] = frames.scale
    actions[ok] = frames.coefficients
    residual[ok] = frames.residual
    # Back to the image: t = R(angle) (t_upright - c) + c.
    translation[ok] = rotate_points(frames.translation[:, None, :], angle[ok], centre[ok])[:, 0]
    rotation[ok] = np.stack([np.zeros(ok.sum()), np.zeros(ok.sum()), -np.degrees(angle[ok])],
                            axis=1)
    outer = table.rows_of((LEFT_EYE_CORNERS[0], RIGHT_EYE_CORNERS[0]))
    eye_distance = np.linalg.norm(p[:, outer[0]] - p[:, outer[1]], axis=-1)
    eye_distance[~ok] = np.nan

    vertices_2d = None
    if vertices:
        vertices_2d = np.full((n, model.n_vertices, 2), np.nan)
        g = model.deform(sigma=sigma, alpha=model.full_alpha(
            [model.action_unit_ids[i] for i in au], actions[ok]))
        image = np.stack([g[..., 0], -g[..., 1]], axis=-1) * scale[ok, None, None]
        vertices_2d[ok] = rotate_points(image, angle[ok], np.zeros((ok.sum(), 2))) \
            + translation[ok, None, :]

    return Performance(
        source=source or {"path": "", "frames": n, "fps": 0.0, "width": 0, "height": 0},
        model={"name": "CANDIDE-3", "version": model.version, "sha256": model.sha256},
        method="paper",
        neutral_frame=int(neutral_frame),
        neutral_frame_chosen=neutral_frame_chosen,
        shape_unit_ids=model.shape_unit_ids,
        shape_unit_names=model.shape_unit_names,
        shape_units=sigma,
        shape_units_fitted=tuple(u for u, k in zip(model.shape_unit_ids, su_keep, strict=True)
                                 if k),
        action_unit_ids=tuple(model.action_unit_ids[i] for i in au),
        action_unit_names=tuple(model.action_unit_names[i] for i in au),
        time=np.arange(n, dtype=float) if time is None else time,
        success=ok,
        scale=scale,
        rotation=rotation,
        translation=translation,
        actions=actions,
        residual=residual,
        eye_distance=eye_distance,
        vertices_2d=vertices_2d,
    )



#: Focal length of the assumed camera, as a multiple of the frame width (a 500 px lens
#: for 640 px frames, the usual guess for an uncalibrated webcam).
FOCAL_PER_WIDTH = 500.0 / 640.0
#: Millimetres per CANDIDE-3 model unit: the mean shape's outer eye corners (0.94 units
#: apart) taken as an adult's 90 mm.
MM_PER_UNIT = 90.0 / 0.94
_OUTER_EYE_CORNERS = (LEFT_EYE_CORNERS[0], RIGHT_EYE_CORNERS[0])


def pose_observations(landmarks: np.ndarray, table: Correspondences) -> np.ndarray:
    """(n, P, 3) points for the pose method from a track's (n, 478, 3) landmarks.

    ``x, y`` pixels as tracked; depth ``-z`` (MediaPipe's z grows away from the camera).
    """
    points = np.asarray(landmarks, dtype=np.float64)[:, table.landmarks]
    return points * np.array([1.0, 1.0, -1.0])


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


def _finite_or_none(values: np.ndarray) -> list[float | None]:
    """JSON-ready floats: None where NaN (no two consecutive fitted frames)."""
    return [float(x) if np.isfinite(x) else None for x in values]


def _smooth_pose(rotation, translation, scale, actions, time, ok, unit_size, mode,
                 channels):
    """Smooth the fitted channels in comparable units (see :mod:`facemime.fitting.smoothing`).

    Rotations are smoothed on the rotation group: as axis-angle vectors (degrees) about
    their mean rotation, so a roll through 180 degrees (where the angles jump by 360)
    smooths as the small turn it is.
    """
    face = float(np.median(scale[ok]))
    mean = mean_rotation(rotation_matrix_degrees(rotation[ok]))
    turned = np.full_like(rotation, np.nan)
    turned[ok] = np.degrees(rotation_vector(mean.T @ rotation_matrix_degrees(rotation[ok])))
    table = np.column_stack([turned, translation / face, scale / face,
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
        Action units with bounds and penalties (default: ``data/pose_units.txt``).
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
        Region name (``mouth``, ``eyes``, ``brows``: ``data/neutral_regions.txt``) to its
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
        ``method`` ``pose``; ``translation`` ``[x, y, depth]`` (pixels, pixels, mm);
        ``neutral_actions`` the neutral reference.

    Raises
    ------
    UsageError
        For neutral frames out of range or without a face, an unknown smoothing mode, or
        action units the model lacks or the table's points cannot show.
    """
    table = (correspondences if correspondences is not None
             else load_correspondences("mediapipe_candide_dense"))
    obs = np.asarray(observed, dtype=np.float64)
    if obs.ndim != 3 or obs.shape[1:] != (len(table), 3):
        raise ValueError(f"observed must be (n, {len(table)}, 3), got {obs.shape}")
    n = len(obs)
    finite = np.isfinite(obs).all(axis=(1, 2))
    ok = finite if success is None else np.asarray(success, bool) & finite
    if smoothing is None:
        smoothing = "none" if time is None else "offline"
    if smoothing not in SMOOTHING_MODES:
        raise UsageError(f"unknown smoothing {smoothing!r}; expected one of "
                         f"{', '.join(SMOOTHING_MODES)}")
    neutral = [int(f) for f in neutral_frames]
    for f in neutral:
        if not 0 <= f < n:
            raise UsageError(f"neutral frame {f} is out of range: there are {n} frames")
        if not ok[f]:
            raise UsageError(f"neutral frame {f} has no face")
    if not neutral:
        raise UsageError("no neutral frame to fit the shape units on")
    units = load_unit_set() if units is None else units
    for unit in units.ids:
        if unit not in model.action_unit_ids:
            raise UsageError(f"the model has no action unit {unit!r}")
    rot0 = (np.broadcast_to(np.eye(3), (n, 3, 3)) if rotation is None
            else np.asarray(rotation, dtype=np.float64))
    t = np.arange(n, dtype=float) if time is None else np.asarray(time, dtype=float)

    weight = row_weights(table)
    if shape_units is None:
        sigma, _ = fit_identity(obs[neutral], model, table.vertices, rot0[neutral],
                                point_weight=weight)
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
    result = solve_pose(obs[ok], problem, rot0[ok], point_weight=weight)

    rotation_deg = np.full((n, 3), np.nan)
    position = np.full((n, 3), np.nan)  # x, y pixels and the depth offset, pixels
    scale = np.full(n, np.nan)
    actions = np.full((n, len(units.ids)), np.nan)
    residual = np.full(n, np.nan)
    rotation_deg[ok] = euler_degrees(result.rotation)
    position[ok] = result.translation
    scale[ok] = result.scale
    actions[ok] = result.actions
    residual[ok] = result.residual
    outer = table.rows_of(_OUTER_EYE_CORNERS)
    eye_distance = np.linalg.norm(obs[:, outer[0], :2] - obs[:, outer[1], :2], axis=-1)
    eye_distance[~ok] = np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        confidence = frame_confidence(residual / eye_distance,
                                      inside_fraction(obs[..., :2], *frame_size))
    confidence[~ok] = 0.0

    jitter_info = {}
    if smoothing != "none" and ok.sum() > 1:
        channels = ("yaw", "pitch", "roll", "tx", "ty", "tz", "scale", *units.ids)
        (rotation_deg, position, scale, actions, before, after) = _smooth_pose(
            rotation_deg, position, scale, actions, t, ok, problem.size, smoothing, channels)
        jitter_info = {"channels": list(channels), "raw": _finite_or_none(before),
                       "smoothed": _finite_or_none(after)}
        # The residual of the mask as stored: the smoothed one.
        residual[ok] = reprojection_residual(
            obs[ok], problem, rotation_matrix_degrees(rotation_deg[ok]), scale[ok], position[ok],
            actions[ok], point_weight=weight)

    width = frame_size[0]
    focal = FOCAL_PER_WIDTH * width if width > 0 else np.nan
    translation = np.column_stack([position[:, :2], focal * MM_PER_UNIT / scale])

    vertices_2d = None
    if vertices:
        vertices_2d = np.full((n, model.n_vertices, 2), np.nan)
        g = model.deform(sigma=sigma, alpha=model.full_alpha(units.ids, actions[ok]))
        vertices_2d[ok] = model_to_image(g, scale[ok], rotation_deg[ok], position[ok])[..., :2]

    rest = {r: [int(f) for f in frames] for r, frames in (rest_frames or {}).items()}
    reference = reference_actions(actions, units.ids, rest, neutral)
    if neutral_actions is not None:
        given = np.asarray(neutral_actions, dtype=np.float64)
        reference = np.where(np.isfinite(given), given, reference)
    extra = {
        "neutral_frames": neutral if shape_units is None else [],
        "low_confidence_threshold": LOW_CONFIDENCE,
        "camera": {"model": "weak perspective", "focal_px": None if not np.isfinite(focal)
                   else float(focal), "mm_per_model_unit": MM_PER_UNIT},
        "smoothing": {"mode": smoothing, **({"jitter": jitter_info} if jitter_info else {})},
    }
    return Performance(
        source=source or {"path": "", "frames": n, "fps": 0.0, "width": frame_size[0],
                          "height": frame_size[1]},
        model={"name": "CANDIDE-3", "version": model.version, "sha256": model.sha256},
        method="pose",
        neutral_frame=neutral[0],
        neutral_frame_chosen=neutral_frame_chosen,
        shape_unit_ids=model.shape_unit_ids,
        shape_unit_names=model.shape_unit_names,
        shape_units=sigma,
        shape_units_fitted=tuple(u for u, k in zip(
            model.shape_unit_ids, visible_shape_units(model, table.vertices), strict=True)
            if k),
        action_unit_ids=units.ids,
        action_unit_names=tuple(model.action_unit_names[model.action_unit_index(u)]
                                for u in units.ids),
        time=t,
        success=ok,
        scale=scale,
        rotation=rotation_deg,
        translation=translation,
        actions=actions,
        residual=residual,
        eye_distance=eye_distance,
        vertices_2d=vertices_2d,
        extra=extra,
        confidence=confidence,
        neutral_actions=reference,
        neutrality=dict(neutrality or {}),
    )


NeutralSource = Performance | Track | str | os.PathLike
"""What ``fit(neutral=...)`` takes: a performance, a track, or a file (photo, video, .npz,
PERF.json)."""


def _existing_recording(path: str | os.PathLike) -> Path:
    """``path`` of a neutral recording, if it is a file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"neutral recording {str(path)!r} does not exist")
    return path


def neutral_recording(
    source: NeutralSource,
    model: CandideModel,
    *,
    action_units: Sequence[str] | None = None,
    landmarker: str | os.PathLike[str] | None = None,
) -> Performance:
    """The fit of a separate neutral recording, to calibrate a clip with.

    As live trackers calibrate on a neutral face: its shape units become the clip's
    identity and its neutral reference the clip's (``fit(..., neutral=...)``).

    Parameters
    ----------
    source : Performance, Track, or path-like
        A performance (returned as it is), a ``PERF.json`` (read), a track or a track
        ``.npz``, or a photo or video (tracked: a single photo in IMAGE mode), fitted
        by the pose method with its own neutral frames.
    model : CandideModel
    action_units : sequence of str, optional
        Units to fit a recording with (the clip's).
    landmarker : path-like, optional
        The face landmarker, for a photo or video.

    Returns
    -------
    Performance

    Raises
    ------
    InputError
        If the file is missing or unreadable, or shows no face.
    """
    if isinstance(source, Performance):
        return source
    if isinstance(source, Track):
        tracked = source
    else:
        path = _existing_recording(source)
        if path.suffix.lower() == ".json":
            return Performance.load(path)
        if path.suffix.lower() == ".npz":
            tracked = Track.load(path)
        else:
            from ..tracking.tracker import track

            try:
                tracked = track(path, landmarker=landmarker)
            except NoFaceError:
                raise InputError(f"neutral recording {str(path)!r} shows no face") from None
    if not tracked.success.any():
        raise InputError(f"neutral recording {tracked.source!r} shows no face")
    return fit(tracked, model, action_units=action_units)


def _calibration(neutral: NeutralSource, model: CandideModel, unit_ids: tuple[str, ...]
                 ) -> tuple[np.ndarray, np.ndarray, str]:
    """Shape units, the neutral reference on ``unit_ids`` (NaN: not there) and a label."""
    if isinstance(neutral, Performance):
        label = str(neutral.source.get("path") or "a performance")
    elif isinstance(neutral, Track):
        label = str(neutral.source)
    else:
        label = str(neutral)
    perf = neutral_recording(neutral, model, action_units=unit_ids)
    if perf.method != "pose":
        raise InputError(f"the neutral recording {label!r} was fitted by the {perf.method} "
                         "method; calibrate from a pose-method PERF.json or a photo")
    if tuple(perf.shape_unit_ids) != tuple(model.shape_unit_ids):
        raise InputError(f"the neutral recording {label!r} has shape units "
                         f"{', '.join(perf.shape_unit_ids)}; the model has "
                         f"{', '.join(model.shape_unit_ids)}")
    if perf.model.get("sha256") and perf.model.get("sha256") != model.sha256:
        log.warning("the neutral recording %s was fitted with another CANDIDE-3 file "
                    "(sha256 %.12s, this one %.12s)", label, perf.model["sha256"], model.sha256)
    ref = perf.reference_actions
    index = {u: k for k, u in enumerate(perf.action_unit_ids)}
    reference = np.array([ref[index[u]] if u in index else np.nan for u in unit_ids])
    missing = [u for u in unit_ids if u not in index]
    if missing:
        log.warning("the neutral recording %s has no %s: their neutral reference comes "
                    "from this clip's rest frames", label, ", ".join(missing))
    return perf.shape_units, reference, label


def _fit_pose_track(track: Track, model: CandideModel, table: Correspondences,
                    units: UnitSet | None, given: list[int], neutral: NeutralSource | None,
                    neutral_count: int, **options) -> Performance:
    """The pose method on a track: neutral frames, identity, reference, then the fit.

    The rest frames come from the blendshapes and landmarks first
    (:func:`~.neutral.estimate_neutral`); frames the fit then finds occluded
    (:func:`~.neutral.occluded_frames`) are left out and, if any was chosen, the
    choice and the fit are made again.
    """
    names, n = track.blendshape_names, track.n_frames
    for f in given:
        if not 0 <= f < n:
            raise UsageError(f"neutral frame {f} is out of range: there are {n} frames")
    gap = max(1, int(round(0.5 * track.fps))) if track.fps > 0 else 1
    unit_ids = (units or load_unit_set()).ids
    sigma = reference = None
    how = "given" if given else "auto"
    if neutral is not None:
        sigma, reference, label = _calibration(neutral, model, unit_ids)
        how = f"from:{label}"
    observed = pose_observations(track.landmarks, table)

    def choose(exclude: np.ndarray | None = None) -> NeutralEstimate:
        if given:
            return given_neutral(given, n, track.blendshapes, names, track.landmarks)
        return estimate_neutral(track.success, track.blendshapes, names, track.landmarks,
                                track.transform, count=neutral_count, min_gap=gap,
                                exclude=exclude)

    def run(estimate: NeutralEstimate) -> Performance:
        return fit_pose_points(observed, model, correspondences=table, units=units,
                               neutral_frames=estimate.identity.tolist(),
                               rest_frames=estimate.rest, shape_units=sigma,
                               neutral_actions=reference, neutrality=estimate.report,
                               neutral_frame_chosen=how, **options)

    estimate = choose()
    performance = run(estimate)
    if not given:
        occluded = occluded_frames(performance.normalised_residual(), performance.confidence)
        used = np.concatenate([estimate.identity, *estimate.rest.values()])
        if occluded[used].any():
            estimate = choose(exclude=occluded)
            performance = run(estimate)
        if neutral is None:
            for line in neutrality_problems(estimate.report):
                log.warning("%s: %s", Path(track.source).name or "track", line)
    return performance


#: ``neutral_frame="auto"``: the method chooses the neutral frames itself.
AUTO = "auto"


def _neutral_frame_option(value: object) -> int | str:
    """``neutral_frame`` as ``"auto"`` or a frame number; text is read as either."""
    given = value
    if isinstance(value, str):
        text = value.strip().lower()
        if text == AUTO:
            return AUTO
        try:
            value = int(text)
        except ValueError:
            raise OptionError("{0} must be a frame number or 'auto', got {value!r}",
                              "neutral_frame", value=given) from None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise OptionError("{0} must be a frame number or 'auto', got {value!r}",
                          "neutral_frame", value=given)
    if value < 0:
        raise OptionError("{0} must be >= 0, got {value}", "neutral_frame", value=int(value))
    return int(value)


@dataclass(frozen=True)
class FitOptions:
    """How :func:`fit` fits a track; checked when made, before any work.

    Attributes
    ----------
    method : {'pose', 'paper'}
        ``pose``: full 3D head pose and every unit of ``data/pose_units.txt`` (default);
        ``paper``: the report's frontal 2D linear method, unchanged.
    neutral_frame : int or 'auto', default 'auto'
        ``auto``: the pose method judges each region of the face on its own
        (:func:`~.neutral.estimate_neutral`): the shape units are fitted on up to
        ``neutral_count`` frontal frames at rest in every region (or, where none is, the
        most neutral, with a warning), at least half a second apart, and each action
        unit's neutral reference is its median over its region's rest frames; a region
        without a rest frame is named in a warning. The paper method takes the frame with
        the least expression (:func:`~.neutral.choose_neutral_frame`). A number: that
        frame alone, for everything. Text (``"7"``, ``" Auto "``) is read as either.
    action_units : sequence of str or UnitSet, optional
        Action unit ids (default: the method's set; for ``pose`` the listed units keep
        their bounds from the default set, others get loose ones), or for ``pose`` a
        :class:`~.pose.UnitSet` with bounds and penalties of its own. Kept as a tuple.
    vertices : bool, default False
        Keep every fitted vertex in the image (``Performance.vertices_2d``).
    smoothing : {'offline', 'causal', 'none'}, optional
        Pose method only. Default ``offline`` for videos, ``none`` for a still.
    neutral_count : int, default 5
        Most neutral frames for the pose method's shape units (and per region).
    neutral : Performance, Track or path-like, optional
        Pose method only: a separate neutral recording to calibrate from
        (:func:`neutral_recording`: a photo, video, track or ``PERF.json``). Its shape
        units are the identity (no identity fit on the clip) and its neutral reference
        the clip's; ``neutral_frame_chosen`` records ``from:<file>``, and
        ``neutral_frame`` is the clip's most neutral frame.

    Raises
    ------
    OptionError
        For an unknown method or smoothing, a neutral frame that is neither a frame
        number nor ``auto``, ``neutral_count`` below 1, no action unit, smoothing, a
        neutral recording or a ``UnitSet`` with the paper method, or both a neutral frame
        and a neutral recording.
    InputError
        If ``neutral`` names a file that does not exist.
    """

    method: str = "pose"
    neutral_frame: int | str = AUTO
    action_units: Sequence[str] | UnitSet | None = None
    vertices: bool = False
    smoothing: str | None = None
    neutral_count: int = 5
    neutral: NeutralSource | None = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise OptionError("unknown fitting {0} {value!r}; expected one of {choices}",
                              "method", value=self.method, choices=", ".join(METHODS))
        object.__setattr__(self, "neutral_frame", _neutral_frame_option(self.neutral_frame))
        if isinstance(self.action_units, UnitSet) and self.method != "pose":
            raise OptionError("bounds and penalties of {0} are the pose method's; the paper "
                              "method takes unit ids", "action_units")
        if self.action_units is not None and not isinstance(self.action_units, UnitSet):
            units = tuple(self.action_units)
            if not units:
                raise OptionError("{0} lists no action unit", "action_units")
            object.__setattr__(self, "action_units", units)
        if self.smoothing is not None:
            one_of(self.smoothing, SMOOTHING_MODES, "smoothing")
            if self.method != "pose":
                raise OptionError("{0} is for the pose method; the paper method has no smoothing",
                                  "smoothing")
        if (isinstance(self.neutral_count, bool) or not isinstance(self.neutral_count,
                                                                   numbers.Integral)
                or self.neutral_count < 1):
            raise OptionError("{0} must be >= 1, got {value}", "neutral_count",
                              value=self.neutral_count)
        if self.neutral is not None:
            self._check_neutral()

    def _check_neutral(self) -> None:
        if self.method != "pose":
            raise OptionError("{0} calibrates the pose method; the paper method fits its "
                              "own neutral frame", "neutral")
        if self.neutral_frame != AUTO:
            raise OptionError("give either {0} or {1}, not both", "neutral_frame", "neutral")
        if isinstance(self.neutral, str | os.PathLike):
            _existing_recording(self.neutral)


def fit(track: Track, model: CandideModel, options: FitOptions | None = None,
        **changes: object) -> Performance:
    """Fit CANDIDE-3 to a track: shape units once, pose and action units every frame.

    Parameters
    ----------
    track : Track
    model : CandideModel
    options : FitOptions, optional
        Method, neutral frames, action units, smoothing, calibration (default
        ``FitOptions()``: the pose method, its neutral frames chosen).
    **changes
        Fields of :class:`FitOptions` to change from ``options``
        (``fit(track, model, method="paper", neutral_frame=5)``).

    Returns
    -------
    Performance

    Raises
    ------
    OptionError
        For options :class:`FitOptions` refuses.
    NoFaceError
        If no frame of the track has a face.
    UsageError
        For an unknown action unit, or a neutral frame out of range or without a face.
    InputError
        If the neutral recording is missing, unreadable or shows no face.
    """
    options = dataclasses.replace(options or FitOptions(), **changes)
    method, action_units, vertices = options.method, options.action_units, options.vertices
    if not track.success.any():
        raise NoFaceError(f"no face in any of the {track.n_frames} frames of {track.source!r}")
    if options.neutral_frame == AUTO:
        how = AUTO
        chosen = [] if method == "pose" else [
            choose_neutral_frame(track.success, track.blendshapes, track.blendshape_names,
                                 track.transform)]
    else:
        chosen = [int(options.neutral_frame)]
        how = "given"
    source = {"path": track.source, "frames": track.n_frames, "fps": track.fps,
              "width": track.width, "height": track.height}
    if method == "pose":
        table = load_correspondences("mediapipe_candide_dense")
        units = action_units if isinstance(action_units, UnitSet) else None
        if action_units is not None and units is None:
            for unit in action_units:
                _action_indices(model, [unit])
            units = load_unit_set().subset(
                tuple(model.action_unit_ids[model.action_unit_index(u)] for u in action_units))
        still = track.n_frames == 1 or track.fps <= 0
        mode = options.smoothing or ("none" if still else "offline")
        return _with_gaze(track, model, mode, _fit_pose_track(
            track, model, table, units, chosen, options.neutral, options.neutral_count,
            success=track.success,
            rotation=mediapipe_rotation(track.transform),
            smoothing=mode,
            time=track.time,
            frame_size=(track.width, track.height),
            vertices=vertices,
            source=source,
        ))
    table = load_correspondences("mediapipe_candide_paper")
    return _with_gaze(track, model, "none", fit_points(
        track.landmarks[:, table.landmarks, :2],
        model,
        correspondences=table,
        success=track.success,
        neutral_frame=chosen[0],
        action_units=PAPER_ACTION_UNITS if action_units is None else tuple(action_units),
        time=track.time,
        vertices=vertices,
        source=source,
        neutral_frame_chosen=how,
    ))



def fit_source(
    source: str | os.PathLike[str],
    model: CandideModel,
    options: FitOptions | None = None,
    *,
    tracking: TrackOptions | None = None,
    landmarker: str | os.PathLike[str] | None = None,
    progress: ProgressCallback | None = None,
) -> tuple[Track, Performance]:
    """Track (or load) a video, photo, folder, glob or track ``.npz``, and fit it.

    A neutral recording that ``options.neutral`` names as a photo, video or track file
    is fitted first (:func:`neutral_recording`, with ``landmarker``), so that a
    recording without a face is known before the clip is tracked; a ``PERF.json`` is
    read by :func:`fit`, which records its name.

    Parameters
    ----------
    source : path-like
        Anything :func:`~facemime.tracking.tracker.load_or_track` reads.
    model : CandideModel
    options : FitOptions, optional
    tracking : TrackOptions, optional
        How to track a source that is not a track file.
    landmarker : path-like, optional
        The face landmarker (:func:`~facemime.model.files.resolve_landmarker`).
    progress : callable, optional
        ``progress(done, total)`` after each frame tracked.

    Returns
    -------
    Track, Performance
        The track and its fit.

    Raises
    ------
    InputError, NoFaceError, UsageError
        As :func:`~facemime.tracking.tracker.load_or_track`, :func:`neutral_recording`
        and :func:`fit`.
    """
    from ..tracking.tracker import load_or_track

    options = options or FitOptions()
    neutral = options.neutral
    if isinstance(neutral, str | os.PathLike) and not os.fspath(neutral).lower().endswith(
            ".json"):
        options = dataclasses.replace(options, neutral=neutral_recording(
            neutral, model, action_units=options.action_units, landmarker=landmarker))
    tracked = load_or_track(source, tracking, landmarker=landmarker, progress=progress)
    return tracked, fit(tracked, model, options)


#: The gaze's channels, as data/smoothing.txt names them.
GAZE_CHANNELS = ("gaze_yaw_left", "gaze_pitch_left", "gaze_yaw_right", "gaze_pitch_right")


def _with_gaze(track: Track, model: CandideModel, smoothing: str,
               performance: Performance) -> Performance:
    """The performance with each eye's gaze (:mod:`.gaze`), smoothed as its other channels.

    Tracks without MediaPipe's iris points (fewer than 478 landmarks) get none.
    """
    if track.landmarks.shape[1] < 478:
        return performance
    axes = corner_axes(model.deform(sigma=performance.shape_units))
    angles = gaze_angles(track.landmarks, performance.rotation, axes)
    angles[~performance.success] = np.nan
    if smoothing != "none" and performance.success.sum() > 1:
        flat = angles.reshape(len(angles), 4)
        done = smooth(flat, performance.time, channel_parameters(GAZE_CHANNELS), smoothing)
        angles = done.reshape(angles.shape)
    return dataclasses.replace(performance, gaze=angles)
