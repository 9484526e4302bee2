"""facemime: performance-driven face animation with the CANDIDE-3 face mask.

The pipeline, one module a stage:

- :mod:`facemime.frames`: frames in, from videos, photos and image sequences;
- :mod:`facemime.tracker`: MediaPipe FaceLandmarker over the frames, following one
  subject, giving a :class:`~facemime.landmarks.Track`;
- :mod:`facemime.candide` and :mod:`facemime.wfm`: the CANDIDE-3 model and its files;
- :mod:`facemime.models`: finding and checking the model files;
- :mod:`facemime.correspondence`: landmark-to-vertex tables (data files);
- :mod:`facemime.fitting`: CANDIDE-3 fitted to a track, giving a
  :class:`~facemime.performance.Performance`;
- :mod:`facemime.draw`, :mod:`facemime.overlay`, :mod:`facemime.video_out`: pictures
  and videos to check the work.

Examples
--------
>>> import facemime                                           # doctest: +SKIP
>>> model = facemime.load_candide()                           # doctest: +SKIP
>>> model.summary()                                           # doctest: +SKIP
'113 vertices, 184 triangles, 65 animation units, 14 shape units'
>>> track = facemime.track("talk.mp4")                        # doctest: +SKIP
>>> track.landmarks.shape                                     # doctest: +SKIP
(288, 478, 3)
"""

from __future__ import annotations

__version__ = "0.1.0"

import logging

from .candide import CandideModel, deform, model_to_image, oriented_triangles, rotation_matrix
from .correspondence import Correspondences, load_correspondences
from .errors import (
    FacemimeError,
    InputError,
    ModelError,
    ModelNotFoundError,
    NoFaceError,
    OutputError,
    UsageError,
    WfmFormatError,
)
from .fitting import fit, fit_points
from .frames import Frame, FrameReader, SourceInfo, open_frames
from .landmarks import Track
from .models import load_candide, resolve_candide, resolve_landmarker
from .performance import Performance
from .tracker import track
from .wfm import read_wfm, write_wfm

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = [
    "__version__",
    "CandideModel",
    "Correspondences",
    "Performance",
    "fit",
    "fit_points",
    "load_correspondences",
    "Frame",
    "FrameReader",
    "SourceInfo",
    "Track",
    "deform",
    "load_candide",
    "open_frames",
    "oriented_triangles",
    "model_to_image",
    "read_wfm",
    "resolve_candide",
    "resolve_landmarker",
    "rotation_matrix",
    "track",
    "write_wfm",
    "FacemimeError",
    "InputError",
    "ModelError",
    "ModelNotFoundError",
    "NoFaceError",
    "OutputError",
    "UsageError",
    "WfmFormatError",
]
