"""Fitting a track: the neutral frames, the identity, one of the two methods, the gaze.

:func:`fit` is the library form of ``facemime fit``. For the pose method it chooses the
rest frames of each region of the face from the blendshapes and landmarks
(:func:`~.neutral.estimate_neutral`), or takes them from a separate neutral recording
(:func:`neutral_recording`), runs :func:`~.pose_method.fit_pose_points`, and chooses
again without the frames the fit finds occluded; for the paper method it takes the
frame with the least expression and runs :func:`~.paper.fit_points`. Both then get each
eye's gaze from the iris points (:mod:`.gaze`).
"""

from __future__ import annotations

import dataclasses
import logging
import numbers
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import one_of
from ..errors import InputError, NoFaceError, OptionError, UsageError
from ..io import existing_file
from ..io.memory import release_free_memory
from ..model.candide import CandideModel
from ..performance import Performance
from ..tracking.track import Track
from ..tracking.tracker import ProgressCallback, TrackOptions
from .correspondence import Correspondences, load_correspondences
from .gaze import corner_axes, gaze_angles
from .neutral import (
    NeutralEstimate,
    choose_neutral_frame,
    estimate_neutral,
    given_neutral,
    neutrality_problems,
    occluded_frames,
)
from .paper import PAPER_ACTION_UNITS, fit_points
from .pose import UnitSet, load_unit_set
from .pose_method import fit_pose_points, mediapipe_rotation, pose_observations
from .result import action_indices
from .smoothing import MODES as SMOOTHING_MODES
from .smoothing import channel_parameters, smooth

__all__ = ["fit", "fit_source", "FitOptions", "AUTO", "neutral_recording", "NeutralSource",
           "METHODS", "GAZE_CHANNELS"]

#: The fitting methods, the default first.
METHODS = ("pose", "paper")

log = logging.getLogger(__name__)


NeutralSource = Performance | Track | str | os.PathLike
"""What ``fit(neutral=...)`` takes: a performance, a track, or a file (photo, video, .npz,
PERF.json)."""


def _existing_recording(path: str | os.PathLike) -> Path:
    """``path`` of a neutral recording, if it is a file."""
    return existing_file(path, "neutral recording")


def neutral_recording(
    source: NeutralSource,
    model: CandideModel,
    *,
    action_units: Sequence[str] | UnitSet | None = None,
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
        occluded = occluded_frames(performance.normalised_residual(),
                                   np.asarray(performance.confidence))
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
        ``pose``: full 3D head pose and every unit of ``data/pose_units.toml`` (default);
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
        **changes: Any) -> Performance:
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
        units = None
        if isinstance(action_units, UnitSet):
            units = action_units
        elif action_units is not None:
            listed = [model.action_unit_ids[i] for i in action_indices(model, action_units)]
            units = load_unit_set().subset(tuple(listed))
        still = track.n_frames == 1 or track.fps <= 0
        mode = options.smoothing or ("none" if still else "offline")
        return _with_scores(track, _with_gaze(track, model, mode, _fit_pose_track(
            track, model, table, units, chosen, options.neutral, options.neutral_count,
            success=track.success,
            rotation=mediapipe_rotation(track.transform),
            smoothing=mode,
            time=track.time,
            frame_size=(track.width, track.height),
            vertices=vertices,
            source=source,
        )))
    table = load_correspondences("mediapipe_candide_paper")
    return _with_scores(track, _with_gaze(track, model, "none", fit_points(
        track.landmarks[:, table.landmarks, :2],
        model,
        correspondences=table,
        success=track.success,
        neutral_frame=chosen[0],
        action_units=PAPER_ACTION_UNITS if action_units is None or isinstance(action_units, UnitSet)
        else tuple(action_units),
        time=track.time,
        vertices=vertices,
        source=source,
        neutral_frame_chosen=how,
    )))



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
    performance = fit(tracked, model, options)
    release_free_memory()  # the fit's chunks, freed, before what comes next
    return tracked, performance


#: Decimals kept of MediaPipe's scores in the performance (they are in [0, 1]).
SCORE_DECIMALS = 5


def _with_scores(track: Track, performance: Performance) -> Performance:
    """The performance with the track's blendshape scores (for :mod:`facemime.channels`)."""
    scores = np.round(np.asarray(track.blendshapes, dtype=np.float64), SCORE_DECIMALS)
    scores[~track.success] = np.nan
    return dataclasses.replace(performance, blendshapes=scores,
                               blendshape_names=track.blendshape_names)


#: The gaze's channels, as data/smoothing.toml names them.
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
