"""Retargeting: another person's face, driven by a performance.

- :mod:`.target`: the :class:`~.target.Target`, a photo of a face with its own fit;
- :mod:`.contacts`: closures (lids, lips) that carry over as closures;
- :mod:`.driver`: the driver (a ``PERF.json`` read, or a clip fitted) and the targets it
  drives, photos or its own face;
- :mod:`.animate`: the target's meshes frame by frame, rendered (``facemime animate``).
"""

from __future__ import annotations

from .target import Target

__all__ = ["Target"]
