"""The driver of an animation, and the targets it drives (``facemime animate``).

:func:`load_driver` reads a ``PERF.json`` or fits a video, photo or track; a
:class:`Driver` keeps the fit with where its frames are. :func:`make_targets` turns
target names, photos or :data:`SELF` (the driver's own face), into
:class:`~facemime.retarget.target.Target` faces.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import OptionError
from ..fitting import AUTO, FitOptions, fit_source
from ..io.memory import release_free_memory
from ..model.candide import CandideModel
from ..performance import Performance, find_source, names_a_video
from ..performance.series import with_neutral_frame
from ..tracking.tracker import ProgressCallback, TrackOptions
from .target import Target, self_frame, target_photo

__all__ = ["Driver", "load_driver", "make_targets", "check_targets", "SELF"]

log = logging.getLogger(__name__)

#: The target name that animates the driver's own face, from one of its frames.
SELF = "self"


@dataclass(frozen=True, eq=False)
class Driver:
    """A driver's performance and where its frames are.

    Attributes
    ----------
    performance : Performance
    frames : str or None
        The driver's video (or frames), where it is; None for a ``PERF.json`` whose
        source is not there.
    self_landmarks : (478, 3) ndarray or None
        MediaPipe's landmarks in the frame ``--target self`` takes
        (:func:`~.target.self_frame`), where the driver was tracked (not read from a
        ``PERF.json``); the track itself is not kept, so that a long video's landmarks
        do not stay in memory while it is animated.
    """

    performance: Performance
    frames: str | None = None
    self_landmarks: np.ndarray | None = None


def _is_performance(source: str | os.PathLike[str]) -> bool:
    return os.fspath(source).lower().endswith(".json")


def load_driver(
    source: str | os.PathLike[str],
    model: CandideModel,
    options: FitOptions | None = None,
    *,
    tracking: TrackOptions | None = None,
    landmarker: str | os.PathLike[str] | None = None,
    progress: ProgressCallback | None = None,
) -> Driver:
    """The driver of an animation: a ``PERF.json`` read, or a video, photo or track fitted.

    Parameters
    ----------
    source : path-like
        A ``PERF.json`` from ``facemime fit`` (its source video is looked for as written
        and beside it), or anything :func:`~facemime.fitting.fit_source` takes.
    model : CandideModel
    options : FitOptions, optional
        How to fit a driver that is not a ``PERF.json``.
    tracking : TrackOptions, optional
    landmarker : path-like, optional
    progress : callable, optional
        ``progress(done, total)`` after each frame tracked.

    Returns
    -------
    Driver

    Raises
    ------
    OptionError
        For a ``PERF.json`` with a neutral recording to calibrate from: it is fitted.
    InputError, NoFaceError, UsageError
        As :meth:`Performance.load <facemime.performance.Performance.load>` and
        :func:`~facemime.fitting.fit_source`.
    """
    options = options or FitOptions()
    if _is_performance(source):
        if options.neutral is not None:
            raise OptionError("{0} calibrates a fit: give the driver video or track, not a "
                              "PERF.json (or fit it with {0} first)", "neutral")
        performance = Performance.load(source)
        if options.neutral_frame != AUTO:
            performance = with_neutral_frame(performance, int(options.neutral_frame))
        found = find_source(performance.source, beside=source)
        if found is None and names_a_video(performance.source):
            log.warning("the driver video %s is not there (nor beside %s): showing the "
                        "targets only", performance.source["path"], os.fspath(source))
        return Driver(performance, None if found is None else str(found))
    tracked, performance = fit_source(source, model, options, tracking=tracking,
                                      landmarker=landmarker, progress=progress)
    driver = Driver(performance, tracked.source,
                    np.array(tracked.landmarks[self_frame(performance)], copy=True))
    del tracked
    release_free_memory()  # the track, now let go, before the animation
    return driver


def check_targets(names: Sequence[str]) -> tuple[str, ...]:
    """Target names checked before any work: photos that exist, or :data:`SELF`.

    Raises
    ------
    OptionError
        If no target is named.
    InputError
        If a photo does not exist.
    """
    names = tuple(names)
    if not names:
        raise OptionError("{0} names no face to animate", "target")
    for name in names:
        if name != SELF:
            target_photo(name)
    return names


def _self_target(driver: Driver, model: CandideModel) -> Target:
    from ..tracking.frames import open_frames

    performance = driver.performance
    if driver.frames is None:
        raise OptionError("{0} self needs the driver's frames", "target")
    k = self_frame(performance)
    image = next(f.image for f in open_frames(driver.frames) if f.index == k)
    return Target.from_performance(
        performance, image, k, SELF, model, driver_frame=True,
        landmarks=driver.self_landmarks)


def make_targets(names: Sequence[str], driver: Driver, model: CandideModel, *,
                 landmarker: str | os.PathLike[str] | None = None) -> list[Target]:
    """The faces to animate: each photo fitted (:meth:`Target.from_photo`), and
    :data:`SELF` from the driver's own frame (:func:`~.target.self_frame`).

    Raises
    ------
    OptionError
        For :data:`SELF` without the driver's frames or fitted vertices.
    InputError
        If a photo is missing, unreadable or shows no face.
    """
    return [_self_target(driver, model) if name == SELF
            else Target.from_photo(name, model, landmarker=landmarker) for name in names]
