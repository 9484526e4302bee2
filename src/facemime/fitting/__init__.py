"""Fitting CANDIDE-3 to tracked landmarks: a :class:`~facemime.performance.Performance`.

:func:`fit` (:mod:`.pipeline`) takes a :class:`~facemime.tracking.track.Track` and
:class:`FitOptions` (checked when made), whose method is one of :data:`METHODS`:

``pose`` (the default, :mod:`.pose_method`)
    3D head pose, scale and translation with every action unit of ``data/pose_units.toml``
    (bounded, lightly penalised), by Gauss-Newton on the reprojection error of the dense
    correspondence table (:mod:`.pose`); the shape units jointly over several automatic
    neutral frames (:mod:`.identity`), and each action unit's neutral reference from the
    rest frames of its region of the face (:mod:`.neutral`), or both from a separate
    neutral recording; a per-frame confidence (:mod:`.confidence`) and zero-lag
    smoothing (:mod:`.smoothing`).
``paper`` (:mod:`.paper`)
    The report's method, exactly: on the neutral frame the observable shape units with
    ``alpha = 0``, then on every frame, with ``sigma`` fixed, scale, translation and the
    report's six action units by linear least squares in 2D.

Each method returns a :class:`~.result.FrameFits`, which
:func:`~.result.to_performance` turns into the record. :func:`fit_points` and
:func:`fit_pose_points` take the points at the correspondences directly (synthetic
data, other detectors). :func:`fit_source` tracks (or loads) a video, photo or track file
and fits it.
"""

from __future__ import annotations

from .paper import PAPER_ACTION_UNITS, fit_points, paper_shape_units
from .pipeline import (
    AUTO,
    GAZE_CHANNELS,
    METHODS,
    FitOptions,
    NeutralSource,
    fit,
    fit_source,
    neutral_recording,
)
from .pose_method import fit_pose_points, mediapipe_rotation, pose_observations
from .result import FrameFits, to_performance

__all__ = ["fit", "fit_source", "FitOptions", "AUTO", "fit_points", "fit_pose_points", "METHODS",
           "PAPER_ACTION_UNITS", "paper_shape_units", "pose_observations", "mediapipe_rotation",
           "neutral_recording", "NeutralSource", "GAZE_CHANNELS", "FrameFits", "to_performance"]
