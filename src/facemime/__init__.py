"""facemime: performance-driven face animation with the CANDIDE-3 face mask.

The pipeline, one package a stage (the folders are the stages, in order):

- :mod:`facemime.model`: CANDIDE-3, its ``.wfm`` files, and finding the model files;
- :mod:`facemime.tracking`: frames in (videos, photos, image sequences), MediaPipe's
  FaceLandmarker over them following one subject, giving a
  :class:`~facemime.tracking.track.Track`;
- :mod:`facemime.fitting`: CANDIDE-3 fitted to a track (the report's method and the pose
  method, neutral frames, confidence, smoothing), giving a
  :class:`~facemime.performance.Performance` (:mod:`facemime.performance`: the record and
  its time series);
- :mod:`facemime.retarget`: another face driven by the performance, frame by frame;
- :mod:`facemime.render`: the textured mask drawn (GL or CPU), composited into the photo,
  and pictures to check the work (landmark overlays);
- :mod:`facemime.export`: glTF and CSV for other tools; :mod:`facemime.viewer`: the web
  viewer; :mod:`facemime.judge`: an independent observer of an animation;
- :mod:`facemime.io`: writing outputs safely, and H.264 video out;
  :mod:`facemime.cli`: the command line.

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
from .fitting.correspondence import Correspondences, load_correspondences
from .model.candide import CandideModel, deform, model_to_image, oriented_triangles, rotation_matrix
from .model.files import load_candide, resolve_candide, resolve_landmarker
from .model.wfm import read_wfm, write_wfm
from .performance import Performance
from .tracking.frames import Frame, FrameReader, SourceInfo, open_frames
from .tracking.track import Track
from .tracking.tracker import track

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
