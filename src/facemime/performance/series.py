"""A performance's time series as animation and export read them.

Pure functions of a :class:`~.record.Performance` (or of its arrays):

- :func:`relative_actions`, :func:`relative_gaze`: the driver's motion relative to its
  rest (what a target adds to its own face; :func:`rest_gaze` is the gaze at rest), the
  two eyes turned together (:func:`conjugate_gaze`);
- :func:`ease_low_confidence`, :func:`ease_over`: frames the fit doubts replaced by a
  straight line between the good frames around them;
- :func:`fill_missing`: frames without a face held a second, then eased to neutral.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import UsageError
from .record import Performance

__all__ = ["relative_actions", "relative_gaze", "rest_gaze", "conjugate_gaze", "ease_over",
           "ease_low_confidence", "fill_missing", "with_neutral_frame"]


def with_neutral_frame(performance: Performance, frame: int) -> Performance:
    """The performance taken relative to ``frame``: its neutral frame (the rest of the
    head pose in animation) and the neutral reference of every action unit.

    Raises
    ------
    UsageError
        If ``frame`` is out of range or has no face.
    """
    if not 0 <= frame < performance.n_frames:
        raise UsageError(f"neutral frame {frame} is out of range: there are "
                         f"{performance.n_frames} frames")
    if not performance.success[frame]:
        raise UsageError(f"neutral frame {frame} has no face")
    return replace(performance, neutral_frame=int(frame), neutral_frame_chosen="given",
                   neutral_actions=np.nan_to_num(performance.actions[frame]))


def relative_actions(performance: Performance) -> np.ndarray:
    """(n, K) action units minus the driver's neutral reference.

    The reference is :attr:`Performance.reference_actions`: each unit's value at rest,
    taken by the pose method from its region's rest frames (the mouth units from frames
    where the mouth rests, the lids' from frames where the eyes do); for files written
    before it, and the paper method, the neutral frame's action units.
    """
    return performance.actions - performance.reference_actions


def rest_gaze(performance: Performance) -> np.ndarray:
    """(2, 2) the driver's gaze at rest, degrees: the median over its eyes' neutral frames
    (all fitted frames where the fit named none); NaN without gaze."""
    if performance.gaze is None:
        return np.full((2, 2), np.nan)
    region = performance.neutrality.get("eyes")
    frames = [f for f in (region.frames if region is not None else ())
              if 0 <= f < performance.n_frames and performance.success[f]]
    rows = performance.gaze[frames] if frames else performance.gaze[performance.success]
    if not np.isfinite(rows).any():
        return np.full((2, 2), np.nan)
    with np.errstate(all="ignore"):
        return np.nanmedian(rows, axis=0)


def conjugate_gaze(gaze: np.ndarray, rotation: np.ndarray,
                   rest: np.ndarray | None = None) -> np.ndarray:
    """Both eyes turned together: each eye's turn from ``rest`` replaced by the two eyes'
    mean, weighted by how squarely the camera sees each eye.

    Eyes move together (the angle between them changes by under 4 degrees from a thing a
    metre away to the horizon), but the two eyes' tracked turns differ by far more:
    3 to 22 degrees of yaw (95th percentile) on the shared clips, the two eyes' yaw even
    anticorrelated on frontal GRID sentences (r -0.54 and -0.59), from the iris points'
    noise. A target given each eye's own turn looks in two directions at once. The far
    eye of a turned head is seen foreshortened (its corner-to-corner axis at ``f`` of its
    length; MediaPipe's iris points on it are noisier by about ``1 / f``), so each eye
    weighs ``f**2``, the inverse of its variance; an eye without a value takes the other's.

    Parameters
    ----------
    gaze : (n, 2, 2) array_like
        Degrees, ``[eye, (yaw, pitch)]``, eye 0 the subject's left
        (:attr:`Performance.gaze` or relative to a rest).
    rotation : (n, 3) array_like
        The head's yaw, pitch and roll, degrees (:attr:`Performance.rotation`).
    rest : (2, 2) array_like, optional
        Each eye's rest (default 0): the turns are taken from it and the rest kept.

    Returns
    -------
    (n, 2, 2) ndarray
        The two eyes' turns equal (NaN where neither eye has one).
    """
    from ..fitting.gaze import MEAN_CORNER_AXES
    from ..model.candide import rotation_matrix_degrees

    g = np.asarray(gaze, dtype=np.float64)
    base = np.zeros((2, 2)) if rest is None else np.nan_to_num(np.asarray(rest, float))
    turn = g - base
    r = rotation_matrix_degrees(np.nan_to_num(np.asarray(rotation, dtype=np.float64)))
    seen = np.linalg.norm((r @ np.asarray(MEAN_CORNER_AXES).T)[:, :2, :], axis=1)  # (n, 2)
    weight = np.where(np.isfinite(turn).all(axis=2), seen ** 2, 0.0)
    total = weight.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (np.nan_to_num(turn) * weight[..., None]).sum(axis=1) / total[:, None]
    mean[total == 0] = np.nan
    return mean[:, None, :] + base


def relative_gaze(performance: Performance) -> np.ndarray | None:
    """(n, 2, 2) the driver's gaze relative to its rest (:func:`rest_gaze`), degrees, the
    two eyes turned together (:func:`conjugate_gaze`), frames without a face held a
    second and eased back (:func:`fill_missing`); None without gaze."""
    if performance.gaze is None:
        return None
    n = performance.n_frames
    relative = conjugate_gaze(performance.gaze - rest_gaze(performance),
                              performance.rotation).reshape(n, 4)
    ok = performance.success & np.isfinite(relative).all(axis=1)
    return fill_missing(relative, ok, performance.time).reshape(n, 2, 2)


def ease_low_confidence(performance: Performance) -> Performance:
    """The performance with its frames of low confidence eased over.

    Action units, rotation, scale, translation and depth of the frames the fit marks
    (``Performance.low_confidence``) are replaced by straight lines between the good
    frames around them (:func:`ease_over`), so that a bad frame does not jerk a target
    or an exported head; they stay marked. Animation and glTF export use this; the CSV
    export keeps the fitted values, with their confidence, for analysis.
    """
    bad = performance.low_confidence
    if not bad.any():
        return performance
    p = performance
    depth = None if p.depth_mm is None else ease_over(p.depth_mm[:, None], bad)[:, 0]
    return replace(p, actions=ease_over(p.actions, bad), rotation=ease_over(p.rotation, bad),
                   translation=ease_over(p.translation, bad),
                   scale=ease_over(p.scale[:, None], bad)[:, 0], depth_mm=depth)


def ease_over(values: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """Replace the ``bad`` frames by a straight line between the good frames around them.

    Parameters
    ----------
    values : (n, K) array_like
    bad : (n,) array_like of bool
        Frames to ease over. A run of them at the start or the end takes the nearest
        good frame's values; NaN frames (no face) are neither good nor replaced.

    Returns
    -------
    (n, K) ndarray
    """
    v = np.array(values, dtype=np.float64)
    bad = np.asarray(bad, dtype=bool)
    good = ~bad & np.isfinite(v).all(axis=1)
    if not bad.any() or not good.any():
        return v
    frames = np.arange(len(v))
    for k in range(v.shape[1]):
        v[bad, k] = np.interp(frames[bad], frames[good], v[good, k])
    return v


def fill_missing(values: np.ndarray, success: np.ndarray, time: np.ndarray, *,
                 hold_s: float = 1.0, ease_s: float = 0.5) -> np.ndarray:
    """Fill frames without a face: hold the last values, then ease back to zero.

    Parameters
    ----------
    values : (n, K) array_like
        Per-frame values (e.g. relative action units), NaN where missing.
    success : (n,) array_like of bool
    time : (n,) array_like
        Seconds.
    hold_s : float, default 1.0
        How long the last values are held.
    ease_s : float, default 0.5
        How long they then take to ease (smoothly) to zero, the neutral face.

    Returns
    -------
    (n, K) ndarray
        No NaN; frames before the first face are zero.
    """
    v = np.array(values, dtype=np.float64)
    ok = np.asarray(success, dtype=bool) & np.isfinite(v).all(axis=1)
    t = np.asarray(time, dtype=np.float64)
    last = np.zeros(v.shape[1])
    last_time = -np.inf
    for i in range(len(v)):
        if ok[i]:
            last, last_time = v[i], t[i]
            continue
        gap = t[i] - last_time
        if not np.isfinite(gap):
            v[i] = 0.0
            continue
        x = np.clip((gap - hold_s) / max(ease_s, 1e-9), 0.0, 1.0)
        v[i] = last * (1.0 - (3 * x * x - 2 * x ** 3))  # smoothstep down to neutral
    return v
