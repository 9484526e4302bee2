"""Running MediaPipe's FaceLandmarker over frames, following one subject.

:func:`track` is the library form of ``facemime track``: frames in (any source
:func:`facemime.tracking.frames.open_frames` reads), one :class:`~facemime.tracking.track.Track`
out. Videos and image sequences run the landmarker in VIDEO mode (it tracks between
frames and runs its face detector only when it must); a single still runs in IMAGE
mode.

Several faces
-------------
The landmarker starts looking for one face, which is fastest. Whenever a subject is
first acquired, the bundle's face detector counts the faces in the frame; if there are
several, or if the one-face landmarker later returns a face that is not the subject
(MediaPipe lost the subject and found someone else), tracking switches for the rest of
the source to ``max_faces`` faces, and :class:`~facemime.tracking.subject.SubjectFollower` picks
the subject among them. The result follows one person and never jumps to another.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import itertools
import logging
import os
import sys
import threading
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._arrays import FrameStack
from .._checks import at_most, finite_number, frame_rate, one_of, positive_int
from ..errors import InputError, ModelError, NoFaceError, OptionError
from ..io.memory import release_free_memory
from ..model.files import resolve_landmarker
from .frames import Frame, FrameReader, open_frames
from .subject import SubjectFollower, face_boxes
from .track import N_BLENDSHAPES, N_LANDMARKS, Track

__all__ = ["Face", "FaceCounter", "Landmarker", "track", "load_or_track", "ProgressCallback",
           "TrackOptions", "TRACKER_MODES"]

log = logging.getLogger(__name__)

#: Called after each frame with (frames done, total or None).
ProgressCallback = Callable[[int, "int | None"], None]

#: The landmarker's running modes: ``auto`` (IMAGE for one still, VIDEO otherwise),
#: ``video`` or ``image`` (every frame on its own).
TRACKER_MODES = ("auto", "video", "image")


#: Most faces the landmarker looks for in a frame (each costs its landmarks' network).
MAX_FACES = 16


#: The most worker processes one video is split over.
MAX_JOBS = 64


@dataclass(frozen=True)
class TrackOptions:
    """How :func:`track` runs the landmarker; checked when made.

    Attributes
    ----------
    mode : {'auto', 'video', 'image'}
        ``auto``: IMAGE mode for a single still, VIDEO mode otherwise. ``image`` treats
        every frame on its own (a folder of unrelated photos) and keeps the largest face.
    max_faces : int, default 4
        Most faces to consider when several are in view.
    min_confidence : float, default 0.5
        MediaPipe's detection, presence and tracking thresholds, in [0, 1].
    fps : float, optional
        Frame rate of an image sequence (default 25).
    jobs : int, default 1
        Worker processes a video is split over (:mod:`.parallel`: segments tracked at
        once, warm at their start, stitched); at most :data:`MAX_JOBS`.

    Raises
    ------
    OptionError
        For an unknown mode, ``max_faces`` below 1, a confidence outside [0, 1] or a
        frame rate that is not a positive number.
    """

    mode: str = "auto"
    max_faces: int = 4
    min_confidence: float = 0.5
    fps: float | None = None
    jobs: int = 1

    def __post_init__(self) -> None:
        one_of(self.mode, TRACKER_MODES, "mode")
        jobs = positive_int(self.jobs, "jobs")
        object.__setattr__(self, "jobs", at_most(jobs, MAX_JOBS, "jobs", "worker processes"))
        faces = positive_int(self.max_faces, "max_faces")
        object.__setattr__(self, "max_faces", at_most(faces, MAX_FACES, "max_faces",
                                                      "faces the landmarker looks for"))
        confidence = finite_number(self.min_confidence, "min_confidence")
        if not 0 <= confidence <= 1:
            raise OptionError("{0} must be in [0, 1], got {value!r}", "min_confidence",
                              value=self.min_confidence)
        object.__setattr__(self, "min_confidence", confidence)
        if self.fps is not None:
            object.__setattr__(self, "fps", frame_rate(self.fps, "fps"))


@dataclass(frozen=True, eq=False)
class Face:
    """One face found by the landmarker in one frame.

    Attributes
    ----------
    landmarks : (478, 3) ndarray of float32
        Pixels; z on the scale of x.
    blendshapes : (52,) ndarray of float32
    transform : (4, 4) ndarray of float32
    """

    landmarks: np.ndarray
    blendshapes: np.ndarray
    transform: np.ndarray


def _import_mediapipe():
    # Quiet MediaPipe's native logging unless the user asked for debug output.
    if not log.isEnabledFor(logging.DEBUG):
        os.environ.setdefault("GLOG_minloglevel", "2")
        os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    if "mediapipe.tasks.python" not in sys.modules:
        _import_apart("mediapipe.tasks.python")
    try:
        import mediapipe as mp
        from mediapipe.tasks.python import BaseOptions, vision
    except ImportError as exc:  # pragma: no cover - a broken install
        raise ModelError(f"mediapipe is not installed properly: {exc}") from exc
    return mp, BaseOptions, vision


def _import_apart(name: str) -> None:
    """Import ``name`` on a thread of its own, once.

    Something in MediaPipe's import keeps a frame of it, and through that frame's callers
    every frame that was running: imported from inside a fit, it would keep that fit's
    track (and everything else its callers hold) for the rest of the process. Imported
    on its own thread, the frames kept are that thread's. An import error surfaces at
    the caller's own import after it.
    """
    worker = threading.Thread(target=_try_import, args=(name,), name="facemime-import")
    worker.start()
    worker.join()


def _try_import(name: str) -> None:
    with contextlib.suppress(ImportError):
        importlib.import_module(name)


@contextlib.contextmanager
def _native_stderr_silenced() -> Iterator[None]:
    """Hide what MediaPipe's C++ code prints to fd 2 while a landmarker starts."""
    if log.isEnabledFor(logging.DEBUG):
        yield
        return
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as devnull:
            os.dup2(devnull.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


class Landmarker:
    """A MediaPipe FaceLandmarker returning arrays in pixels.

    Parameters
    ----------
    model_path : path-like
        The ``face_landmarker.task`` bundle.
    video : bool
        VIDEO running mode (monotonic timestamps, tracking between frames) if True,
        IMAGE mode otherwise.
    num_faces : int
        Most faces to return.
    min_confidence : float, default 0.5
        Face detection, presence and tracking confidence thresholds.
    """

    def __init__(self, model_path: str | os.PathLike[str], *, video: bool, num_faces: int,
                 min_confidence: float = 0.5):
        mp, base_options, vision = _import_mediapipe()
        self._mp = mp
        self.video = video
        self.num_faces = num_faces
        options = vision.FaceLandmarkerOptions(
            base_options=base_options(model_asset_path=str(model_path)),
            running_mode=vision.RunningMode.VIDEO if video else vision.RunningMode.IMAGE,
            num_faces=num_faces,
            min_face_detection_confidence=min_confidence,
            min_face_presence_confidence=min_confidence,
            min_tracking_confidence=min_confidence,
            output_face_blendshapes=True,
            output_facial_transformation_matrixes=True,
        )
        try:
            with _native_stderr_silenced():
                self._landmarker = vision.FaceLandmarker.create_from_options(options)
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"cannot load face landmarker {str(model_path)!r}: {exc}") from exc
        self._last_ms = -1
        self.blendshape_names: tuple[str, ...] | None = None

    def close(self) -> None:
        """Release the landmarker (idempotent)."""
        lm, self._landmarker = getattr(self, "_landmarker", None), None
        if lm is not None:
            lm.close()

    def __enter__(self) -> Landmarker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def detect(self, image: np.ndarray, time_s: float = 0.0) -> list[Face]:
        """Faces in one RGB frame.

        Parameters
        ----------
        image : (H, W, 3) ndarray of uint8
        time_s : float
            Frame time in seconds (VIDEO mode; made strictly increasing in ms).

        Returns
        -------
        list of Face
        """
        if self._landmarker is None:
            raise RuntimeError("the landmarker is closed")
        mp_image = self._mp.Image(image_format=self._mp.ImageFormat.SRGB,
                                  data=np.ascontiguousarray(image))
        if self.video:
            ms = max(int(round(time_s * 1000.0)), self._last_ms + 1)
            self._last_ms = ms
            result = self._landmarker.detect_for_video(mp_image, ms)
        else:
            result = self._landmarker.detect(mp_image)
        height, width = image.shape[:2]
        scale = np.array([width, height, width], dtype=np.float32)
        faces = []
        for i, points in enumerate(result.face_landmarks):
            xyz = np.fromiter(itertools.chain.from_iterable((p.x, p.y, p.z) for p in points),
                              np.float32, count=3 * len(points)).reshape(-1, 3) * scale
            categories = result.face_blendshapes[i] if result.face_blendshapes else []
            scores = np.array([c.score for c in categories], dtype=np.float32)
            if self.blendshape_names is None and categories:
                self.blendshape_names = tuple(c.category_name for c in categories)
            matrices = result.facial_transformation_matrixes
            # A copy: MediaPipe's matrix is a view whose owner would keep the frame's
            # whole result alive for as long as the track keeps the matrix.
            transform = (np.array(matrices[i], dtype=np.float32, copy=True) if matrices
                         else np.full((4, 4), np.nan, np.float32))
            if xyz.shape != (N_LANDMARKS, 3):
                raise ModelError(f"the landmarker returned {xyz.shape[0]} landmarks, "
                                 f"expected {N_LANDMARKS}")
            if scores.shape != (N_BLENDSHAPES,):
                scores = np.full(N_BLENDSHAPES, np.nan, np.float32)
            faces.append(Face(xyz, scores, transform))
        return faces


class FaceCounter:
    """Counts faces with the landmarker bundle's own face detector (a few ms a frame).

    Parameters
    ----------
    model_path : path-like
        The ``face_landmarker.task`` bundle; its ``face_detector.tflite`` is used.
    min_confidence : float, default 0.5
    """

    def __init__(self, model_path: str | os.PathLike[str], *, min_confidence: float = 0.5):
        mp, base_options, vision = _import_mediapipe()
        self._mp = mp
        try:
            with zipfile.ZipFile(model_path) as bundle:
                detector = bundle.read("face_detector.tflite")
        except (KeyError, zipfile.BadZipFile, OSError) as exc:
            raise ModelError(f"{str(model_path)!r} holds no face detector: {exc}") from exc
        options = vision.FaceDetectorOptions(
            base_options=base_options(model_asset_buffer=detector),
            running_mode=vision.RunningMode.IMAGE,
            min_detection_confidence=min_confidence,
        )
        with _native_stderr_silenced():
            self._detector = vision.FaceDetector.create_from_options(options)

    def count(self, image: np.ndarray) -> int:
        """Number of faces in an RGB frame."""
        mp_image = self._mp.Image(image_format=self._mp.ImageFormat.SRGB,
                                  data=np.ascontiguousarray(image))
        return len(self._detector.detect(mp_image).detections)

    def close(self) -> None:
        """Release the detector (idempotent)."""
        detector, self._detector = getattr(self, "_detector", None), None
        if detector is not None:
            detector.close()


class _SubjectTracker:
    """VIDEO-mode landmarking that starts with one face and widens when it must."""

    def __init__(self, model_path: Path, max_faces: int, min_confidence: float):
        self.model_path = model_path
        self.max_faces = max_faces
        self.min_confidence = min_confidence
        self.follower = SubjectFollower()
        self.video = Landmarker(model_path, video=True, num_faces=1,
                                min_confidence=min_confidence)
        self._counter: FaceCounter | None = None
        self.blendshape_names: tuple[str, ...] | None = None

    @property
    def multi(self) -> bool:
        return self.video.num_faces > 1

    def close(self) -> None:
        self.video.close()
        if self._counter is not None:
            self._counter.close()

    def _widen(self, reason: str) -> None:
        if self.multi or self.max_faces <= 1:
            return
        log.info("following one of several faces from here on (%s)", reason)
        self.video.close()
        self.video = Landmarker(self.model_path, video=True, num_faces=self.max_faces,
                                min_confidence=self.min_confidence)

    def _count_faces(self, image: np.ndarray) -> int:
        if self._counter is None:
            self._counter = FaceCounter(self.model_path, min_confidence=self.min_confidence)
        return self._counter.count(image)

    def detect(self, frame: Frame) -> Face | None:
        faces = self.video.detect(frame.image, frame.time)
        self.blendshape_names = self.blendshape_names or self.video.blendshape_names
        if not faces:
            return None
        boxes = _boxes(faces)
        chosen = self.follower.match(boxes, frame.time)
        if not self.multi and self.max_faces > 1:
            if not self.follower.has_subject and self._count_faces(frame.image) > 1:
                reason = "several faces when the subject was first seen"
            elif self.follower.has_subject and chosen is None:
                reason = "the landmarker found a face that is not the subject"
            else:
                reason = ""
            if reason:
                self._widen(reason)
                faces = self.video.detect(frame.image, frame.time)
                if not faces:
                    return None
                boxes = _boxes(faces)
                chosen = self.follower.match(boxes, frame.time)
        if chosen is None:
            return None
        self.follower.update(boxes[chosen], frame.time)
        return faces[chosen]


def _boxes(faces: list[Face]) -> np.ndarray:
    """(M, 4) boxes of the faces."""
    if len(faces) == 1:
        return face_boxes(faces[0].landmarks)[None]
    return face_boxes(np.stack([f.landmarks for f in faces]))


class _StillTracker:
    """IMAGE-mode landmarking of each frame on its own, keeping the largest face."""

    def __init__(self, model_path: Path, max_faces: int, min_confidence: float):
        self.image = Landmarker(model_path, video=False, num_faces=max_faces,
                                min_confidence=min_confidence)

    @property
    def blendshape_names(self) -> tuple[str, ...] | None:
        return self.image.blendshape_names

    def detect(self, frame: Frame) -> Face | None:
        return _largest(self.image.detect(frame.image))

    def close(self) -> None:
        self.image.close()


def _largest(faces: list[Face]) -> Face | None:
    if not faces:
        return None
    boxes = face_boxes(np.stack([f.landmarks for f in faces]))
    return faces[int(np.argmax((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])))]


def track(
    source: str | os.PathLike[str] | FrameReader,
    options: TrackOptions | None = None,
    *,
    landmarker: str | os.PathLike[str] | None = None,
    progress: ProgressCallback | None = None,
    require_face: bool = True,
    **changes: Any,
) -> Track:
    """Track the face landmarks of one subject through a video, photo or sequence.

    Parameters
    ----------
    source : path-like or FrameReader
        Anything :func:`~facemime.tracking.frames.open_frames` reads.
    options : TrackOptions, optional
        Running mode, most faces, confidence, a sequence's frame rate (default
        ``TrackOptions()``).
    landmarker : path-like, optional
        The ``face_landmarker.task`` file; else see
        :func:`~facemime.model.files.resolve_landmarker`.
    progress : callable, optional
        ``progress(done, total)`` after each frame.
    require_face : bool, default True
        Raise :class:`~facemime.errors.NoFaceError` when no frame has a face.
    **changes
        Fields of :class:`TrackOptions` to change from ``options``
        (``track(path, mode="image")``).

    Returns
    -------
    Track

    Raises
    ------
    OptionError
        For options :class:`TrackOptions` refuses.
    InputError
        If the source cannot be read or decodes to no frame.
    NoFaceError
        If ``require_face`` and no frame holds a face.
    """
    options = dataclasses.replace(options or TrackOptions(), **changes)
    if options.jobs > 1 and not isinstance(source, FrameReader):
        from .parallel import track_parallel

        return track_parallel(source, options, landmarker=landmarker, progress=progress)
    mode, max_faces, min_confidence, fps = (options.mode, options.max_faces,
                                            options.min_confidence, options.fps)
    reader = source if isinstance(source, FrameReader) else open_frames(source, fps=fps)
    info = reader.info
    model = resolve_landmarker(landmarker)
    video = mode == "video" or (mode == "auto" and not info.is_still)

    expected = info.n_frames if info.counted else None  # room for them from the start
    landmarks = FrameStack((N_LANDMARKS, 3), np.float32, capacity=expected)
    blendshapes = FrameStack((N_BLENDSHAPES,), np.float32, capacity=expected)
    transforms = FrameStack((4, 4), np.float32, capacity=expected)
    times: list[float] = []
    success: list[bool] = []
    names: tuple[str, ...] | None = None
    missing = (np.full((N_LANDMARKS, 3), np.nan, np.float32),
               np.full(N_BLENDSHAPES, np.nan, np.float32),
               np.full((4, 4), np.nan, np.float32))

    engine = (_SubjectTracker(model.path, max_faces, min_confidence) if video
              else _StillTracker(model.path, max_faces, min_confidence))
    try:
        for frame in reader:
            face = engine.detect(frame)
            names = names or engine.blendshape_names
            times.append(frame.time)
            success.append(face is not None)
            lm, bs, tf = missing if face is None else (face.landmarks, face.blendshapes,
                                                       face.transform)
            landmarks.append(lm)
            blendshapes.append(bs)
            transforms.append(tf)
            if progress is not None:
                progress(len(times), info.n_frames)
    finally:
        engine.close()
        release_free_memory()  # the landmarker's graph, freed: room for the fit that follows

    if not times:
        raise InputError(f"{info.path!r}: no frame could be decoded")
    if require_face and not any(success):
        raise NoFaceError(f"no face found in any of the {len(times)} frames of {info.path!r}")
    return Track(
        landmarks=landmarks.take(),
        success=np.array(success),
        blendshapes=blendshapes.take(),
        blendshape_names=names or tuple(f"blendshape{i}" for i in range(N_BLENDSHAPES)),
        transform=transforms.take(),
        time=np.array(times),
        fps=info.fps,
        width=info.width,
        height=info.height,
        source=info.path,
        mode="video" if video else "image",
        decode_failures=reader.failed,
    )


def load_or_track(
    source: str | os.PathLike[str],
    options: TrackOptions | None = None,
    *,
    landmarker: str | os.PathLike[str] | None = None,
    progress: ProgressCallback | None = None,
) -> Track:
    """The track of ``source``: read from a track ``.npz`` (``facemime track``), or
    tracked now (:func:`track`) from a video, photo, folder or glob.

    Parameters
    ----------
    source : path-like
    options : TrackOptions, optional
        How to track a source that is not a track file.
    landmarker : path-like, optional
    progress : callable, optional
        ``progress(done, total)`` after each frame tracked.

    Returns
    -------
    Track

    Raises
    ------
    InputError
        If the source (or the track file) cannot be read.
    NoFaceError
        If no frame of a source tracked now holds a face.
    """
    if os.fspath(source).lower().endswith(".npz"):
        return Track.load(source)
    return track(source, options, landmarker=landmarker, progress=progress)
