"""MediaPipe's face landmark model on every core, tracking between MediaPipe's acquisitions.

MediaPipe's FaceLandmarker runs its models on one CPU thread, and its landmark model is
most of a live frame's time. Between two frames of a face it does little else: it crops
the new frame around the last frame's landmarks, turned so that the eyes are level,
and runs the bundle's ``face_landmarks_detector.tflite`` on the crop. :class:`LiteTracker`
does the same with LiteRT (``ai-edge-litert``, the ``live`` extra) on several threads,
and leaves to MediaPipe's own landmarker what needs more: finding a face (the first
frame, and after the model's face score falls below the threshold), with that frame's
blendshape scores and head matrix. Tracked frames have neither (NaN): their channels come
from the fit. The model is read from the same ``face_landmarker.task`` bundle, in place.

The crop is the landmarks' bounding box (in the image's axes) grown
:data:`CROP_SCALE` times about its centre, made square on its longer side and turned by
the eye line (landmark 33 to 263): the landmarks then come back from the crop's
pixels to the image's by the same transform. On the OpenFace clip the landmarks so
tracked are within half a pixel of MediaPipe's own in VIDEO mode (mean over the 478
points; MediaPipe also smooths its landmarks between frames, facemime's fit smooths
afterwards).
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from ..errors import ModelError, UsageError
from .track import N_BLENDSHAPES, N_LANDMARKS
from .tracker import Face, Landmarker, _native_stderr_silenced

__all__ = ["LiteTracker", "crop_box", "crop_matrix", "crop_image", "crop_to_image",
           "lite_available", "CROP_SCALE", "EYE_LINE", "LANDMARK_MODEL", "MIN_LITERT"]

#: The crop is the landmarks' bounding box grown this many times.
CROP_SCALE = 1.5
#: The landmarks whose line is level in the crop: the right eye's outer corner, then the
#: left eye's (MediaPipe's numbering; the subject's right is the image's left).
EYE_LINE = (33, 263)
#: The landmark model's member in the ``face_landmarker.task`` bundle.
LANDMARK_MODEL = "face_landmarks_detector.tflite"
#: A tracked face's scores and head matrix: MediaPipe's alone (shared, read-only).
_NO_SCORES = np.full(N_BLENDSHAPES, np.nan, np.float32)
_NO_MATRIX = np.full((4, 4), np.nan, np.float32)
_NO_SCORES.setflags(write=False)
_NO_MATRIX.setflags(write=False)


#: The oldest LiteRT tracked with: 1.4's threads make the model slower, not faster (12-13
#: ms a frame on two threads, 5.5-6.5 ms on one, here; 2.4.1: 3.5-4.7 ms on two).
MIN_LITERT = (2, 4)


def lite_available() -> bool:
    """Whether LiteRT of :data:`MIN_LITERT` or later (``pip install 'facemime[live]'``)
    is installed."""
    import importlib.metadata

    try:
        version = importlib.metadata.version("ai-edge-litert")
    except importlib.metadata.PackageNotFoundError:
        return False
    parts = [int(p) if p.isdigit() else 0 for p in version.split(".")[:2]]
    return tuple(parts) >= MIN_LITERT


def crop_box(landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Where the next frame is cropped, from this frame's landmarks.

    Parameters
    ----------
    landmarks : (478, 2+) array_like
        Pixels.

    Returns
    -------
    centre : (2,) ndarray
        The crop's centre, pixels.
    axes : (2, 2) ndarray
        Rows: the crop's x axis (along the eye line, towards the subject's left eye) and
        its y axis (down the face), unit vectors in the image.
    side : float
        The crop's side, pixels.
    """
    xy = np.asarray(landmarks, dtype=np.float64)[:, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    line = xy[EYE_LINE[1]] - xy[EYE_LINE[0]]
    norm = float(np.hypot(*line))
    ex = line / norm if norm > 0 else np.array([1.0, 0.0])
    axes = np.array([ex, [-ex[1], ex[0]]])
    return (lo + hi) / 2, axes, CROP_SCALE * float(np.max(hi - lo))


def crop_matrix(centre: np.ndarray, axes: np.ndarray, side: float, size: int) -> np.ndarray:
    """(2, 3) affine map from the crop's pixel coordinates to the image's.

    A point ``(u, v)`` of a ``size`` x ``size`` crop (continuous coordinates: pixel
    ``i`` spans ``[i, i + 1)``) is ``centre + (u - size/2) s ex + (v - size/2) s ey`` in
    the image, ``s = side / size``.
    """
    s = side / size
    ex, ey = np.asarray(axes, dtype=np.float64) * s
    origin = np.asarray(centre, dtype=np.float64) - size / 2 * (ex + ey)
    return np.array([[ex[0], ey[0], origin[0]], [ex[1], ey[1], origin[1]]])


def crop_image(image: np.ndarray, matrix: np.ndarray, size: int) -> np.ndarray:
    """(size, size, 3) float32 in [0, 1]: ``image`` (H, W, 3) uint8 resampled (bilinear)
    at the crop's pixels (:func:`crop_matrix`); black outside the image.

    With OpenCV (which MediaPipe installs) in 0.1 ms; else with Pillow, in 2 ms.
    """
    m = np.asarray(matrix, dtype=np.float64)
    try:
        import cv2
    except ImportError:
        from PIL import Image

        picture = Image.fromarray(np.ascontiguousarray(image))
        warped = np.asarray(picture.transform((size, size), Image.Transform.AFFINE,
                                              tuple(m.ravel()),
                                              resample=Image.Resampling.BILINEAR))
    else:
        # OpenCV's pixel i is centred on i, not on i + 1/2.
        shifted = np.column_stack([m[:, :2], m[:, 2] + m[:, :2].sum(axis=1) / 2 - 0.5])
        warped = cv2.warpAffine(np.ascontiguousarray(image), shifted, (size, size),
                                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return np.asarray(warped, dtype=np.float32) * np.float32(1.0 / 255.0)


def crop_to_image(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(N, 3) points from the crop's pixels to the image's: x and y by ``matrix``
    (:func:`crop_matrix`), z by its scale (so z stays on the scale of x)."""
    p = np.asarray(points, dtype=np.float64)
    m = np.asarray(matrix, dtype=np.float64)
    xy = p[:, :2] @ m[:, :2].T + m[:, 2]
    return np.column_stack([xy, p[:, 2] * float(np.hypot(m[0, 0], m[1, 0]))])


def _cores() -> int:
    """The cores this process may run on (its affinity where the system says, as in a
    container limited to some)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # macOS, Windows
        return os.cpu_count() or 1


class LiteTracker:
    """Faces tracked by the landmark model on LiteRT, acquired by MediaPipe's landmarker.

    Parameters
    ----------
    model_path : path-like
        The ``face_landmarker.task`` bundle.
    acquire : Landmarker
        MediaPipe's landmarker (VIDEO mode), for the frames where no face is tracked.
    threads : int, optional
        LiteRT's threads (default: the cores the process may use, at most 4).
    min_confidence : float, default 0.5
        The face score (the model's) below which the face is lost.

    Raises
    ------
    UsageError
        If LiteRT is not installed.
    ModelError
        If the bundle has no landmark model LiteRT can run.
    """

    def __init__(self, model_path: str | os.PathLike[str], acquire: Landmarker, *,
                 threads: int | None = None, min_confidence: float = 0.5) -> None:
        if not lite_available():
            raise UsageError("the LiteRT tracker needs ai-edge-litert "
                             f"{'.'.join(map(str, MIN_LITERT))} or later: pip install "
                             "'facemime[live]' (or use --tracker mediapipe)")
        from ai_edge_litert.interpreter import Interpreter

        self.acquire = acquire
        self.min_confidence = float(min_confidence)
        # The face score is sigmoid(logit): at least min_confidence where the logit is
        # at least this.
        p = min(max(self.min_confidence, 1e-12), 1.0 - 1e-12)
        self._min_logit = float(np.log(p / (1.0 - p)))
        self.threads = int(threads or max(1, min(4, _cores())))
        try:
            with zipfile.ZipFile(Path(model_path)) as bundle:
                content = bundle.read(LANDMARK_MODEL)
            with _native_stderr_silenced():
                self._net = Interpreter(model_content=content, num_threads=self.threads)
                self._net.allocate_tensors()
                (entry,) = self._net.get_input_details()
                # Once now: LiteRT sets itself up (and says so) on its first run.
                self._net.set_tensor(entry["index"], np.zeros(entry["shape"], np.float32))
                self._net.invoke()
        except (OSError, KeyError, ValueError, RuntimeError, zipfile.BadZipFile) as exc:
            raise ModelError(f"cannot load {LANDMARK_MODEL} from {str(model_path)!r}: "
                             f"{exc}") from exc
        self._input = entry["index"]
        self.size = int(entry["shape"][1])
        # The landmarks (1, 1, 1, 1434) and the face score's logit (1, 1, 1, 1); a third
        # output (1, 1) is not used.
        outputs = {tuple(d["shape"]): d["index"] for d in self._net.get_output_details()}
        points, score = (1, 1, 1, 3 * N_LANDMARKS), (1, 1, 1, 1)
        if points not in outputs or score not in outputs:
            raise ModelError(f"{LANDMARK_MODEL}: unexpected outputs {sorted(outputs)}")
        self._points, self._score = outputs[points], outputs[score]
        self._last: np.ndarray | None = None
        #: Frames tracked by LiteRT and frames acquired by MediaPipe, so far.
        self.tracked = self.acquired = 0

    @property
    def blendshape_names(self) -> tuple[str, ...] | None:
        """MediaPipe's score names (known once it has acquired a face)."""
        return self.acquire.blendshape_names

    def close(self) -> None:
        """Release the model (the acquiring landmarker is its owner's to close)."""
        self._net = None  # type: ignore[assignment]

    def __enter__(self) -> LiteTracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def detect(self, image: np.ndarray, time_s: float = 0.0) -> list[Face]:
        """The face in one RGB frame (at most one), as :meth:`Landmarker.detect`.

        A tracked face's ``blendshapes`` and ``transform`` are NaN.
        """
        if self._last is not None:
            face = self._track(image)
            if face is not None:
                self._last = face.landmarks
                self.tracked += 1
                return [face]
        faces = self.acquire.detect(image, time_s)[:1]
        self._last = faces[0].landmarks if faces else None
        self.acquired += bool(faces)
        return faces

    def _track(self, image: np.ndarray) -> Face | None:
        """The face in the crop about the last landmarks, or None where it was lost."""
        if self._net is None:
            raise RuntimeError("the tracker is closed")
        assert self._last is not None
        matrix = crop_matrix(*crop_box(self._last), self.size)
        self._net.set_tensor(self._input, crop_image(image, matrix, self.size)[None])
        self._net.invoke()
        if not float(self._net.get_tensor(self._score).ravel()[0]) >= self._min_logit:
            return None
        points = self._net.get_tensor(self._points).reshape(N_LANDMARKS, 3)
        return Face(crop_to_image(points, matrix).astype(np.float32), _NO_SCORES, _NO_MATRIX)
