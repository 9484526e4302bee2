"""The CANDIDE-3 face model: the linear model and its maths (:mod:`.candide`), its
``.wfm`` file format (:mod:`.wfm`), finding and checking the model files facemime
needs at run time, CANDIDE-3 and MediaPipe's landmarker (:mod:`.files`), and the mask's
named vertices (eye corners, inner lips, nose tip, ...: :mod:`.vertices`)."""

from __future__ import annotations

from .candide import CandideModel
from .files import load_candide, resolve_candide, resolve_landmarker

__all__ = ["CandideModel", "load_candide", "resolve_candide", "resolve_landmarker"]
