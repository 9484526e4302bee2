"""Landmarks out: the :class:`Track` of one face over the frames of a source.

A track holds, for every frame, MediaPipe FaceLandmarker's 478 3D landmarks in
pixels, its 52 blendshape scores and its 4x4 facial transformation matrix, with the
frame's time. Frames on the leading axis; failed frames (no face, or not the followed
subject) hold NaN and ``success[i] == False``.

Files
-----
:meth:`Track.save` writes a ``.npz`` with the arrays ``landmarks (n, 478, 3)``,
``success (n,)``, ``blendshapes (n, 52)``, ``blendshape_names (52,)``,
``transform (n, 4, 4)``, ``time (n,)`` and the scalars ``fps``, ``width``,
``height``, ``source``, ``mode``, ``decode_failures`` and ``format``.
:meth:`Track.load` reads it back.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._arrays import readonly
from ..errors import InputError
from ..io import atomic_output, write_npz

__all__ = ["Track", "N_LANDMARKS", "N_BLENDSHAPES", "TRACK_FORMAT", "LEFT_LIDS", "RIGHT_LIDS",
           "MOUTH_OPENING"]

N_LANDMARKS = 478
N_BLENDSHAPES = 52
TRACK_FORMAT = "facemime.track/1"
#: MediaPipe's lid landmarks, (upper, lower) pairs over the middle, inner and outer
#: thirds of each eye; left and right are the subject's own (the right eye on the
#: image's left).
RIGHT_LIDS = ((159, 145), (158, 153), (160, 144))
LEFT_LIDS = ((386, 374), (385, 380), (387, 373))
#: MediaPipe's inner-lip contour, around the mouth's opening: the upper lip from the
#: subject's right corner (78) to the left (308), then the lower lip back.
MOUTH_OPENING = (78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308, 324, 318, 402, 317, 14, 87,
                 178, 88, 95)


@dataclass(frozen=True, eq=False)
class Track:
    """MediaPipe face landmarks of one subject over the frames of a source.

    Attributes
    ----------
    landmarks : (n_frames, 478, 3) ndarray of float32
        x, y in pixels from the top-left corner of the frame; z in pixels on the same
        scale as x (MediaPipe's normalised z times the frame width), relative to the
        face's centre, smaller towards the camera. NaN where ``success`` is False.
    success : (n_frames,) ndarray of bool
        Whether the subject's face was found in the frame.
    blendshapes : (n_frames, 52) ndarray of float32
        Blendshape scores in [0, 1]; NaN where ``success`` is False.
    blendshape_names : tuple of str, length 52
        ``_neutral``, ``browDownLeft``, ... in MediaPipe's order.
    transform : (n_frames, 4, 4) ndarray of float32
        MediaPipe's facial transformation matrix: canonical face model (cm) to camera
        space; NaN where ``success`` is False.
    time : (n_frames,) ndarray of float64
        Frame times, seconds from the start of the source.
    fps : float
        Frames per second of the source (0 for a still image).
    width, height : int
        Frame size in pixels.
    source : str
        The input as given.
    mode : str
        ``video`` or ``image``: the running mode of the landmarker.
    decode_failures : int
        Frames of the source that could not be decoded (not in the arrays).
    """

    landmarks: np.ndarray
    success: np.ndarray
    blendshapes: np.ndarray
    blendshape_names: tuple[str, ...]
    transform: np.ndarray
    time: np.ndarray
    fps: float
    width: int
    height: int
    source: str
    mode: str = "video"
    decode_failures: int = 0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "landmarks", readonly(self.landmarks, np.float32))
        set_(self, "success", readonly(self.success, bool))
        set_(self, "blendshapes", readonly(self.blendshapes, np.float32))
        set_(self, "transform", readonly(self.transform, np.float32))
        set_(self, "time", readonly(self.time, np.float64))
        set_(self, "blendshape_names", tuple(str(n) for n in self.blendshape_names))
        n = self.success.shape[0]
        shapes = {
            "landmarks": (self.landmarks.shape, (n, N_LANDMARKS, 3)),
            "blendshapes": (self.blendshapes.shape, (n, len(self.blendshape_names))),
            "transform": (self.transform.shape, (n, 4, 4)),
            "time": (self.time.shape, (n,)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise ValueError(f"{name} must have shape {want}, got {got}")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.success.shape[0])

    @property
    def n_found(self) -> int:
        """Number of frames with the subject's face."""
        return int(self.success.sum())

    def points_2d(self) -> np.ndarray:
        """(n_frames, 478, 2) landmark x, y in pixels."""
        return self.landmarks[..., :2]

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the track as ``.npz`` (atomically); see the module notes for the keys."""
        path = Path(path)
        with atomic_output(path) as tmp, open(tmp, "wb") as f:
            write_npz(f, dict(
                format=np.array(TRACK_FORMAT),
                landmarks=self.landmarks,
                success=self.success,
                blendshapes=self.blendshapes,
                blendshape_names=np.array(self.blendshape_names, dtype=str),
                transform=self.transform,
                time=self.time,
                fps=np.float64(self.fps),
                width=np.int64(self.width),
                height=np.int64(self.height),
                source=np.array(self.source),
                mode=np.array(self.mode),
                decode_failures=np.int64(self.decode_failures),
            ))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Track:
        """Read a track written by :meth:`save`.

        Raises
        ------
        InputError
            If the file is missing or is not a facemime track.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                fmt = str(data["format"]) if "format" in data else ""
                if fmt != TRACK_FORMAT:
                    raise InputError(
                        f"{str(path)!r} is not a facemime track (format {fmt or 'missing'!r}, "
                        f"expected {TRACK_FORMAT!r})"
                    )
                return cls(
                    landmarks=data["landmarks"],
                    success=data["success"],
                    blendshapes=data["blendshapes"],
                    blendshape_names=tuple(data["blendshape_names"].tolist()),
                    transform=data["transform"],
                    time=data["time"],
                    fps=float(data["fps"]),
                    width=int(data["width"]),
                    height=int(data["height"]),
                    source=str(data["source"]),
                    mode=str(data["mode"]),
                    decode_failures=int(data["decode_failures"]),
                )
        except InputError:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"cannot read track {str(path)!r}: {exc}") from exc
