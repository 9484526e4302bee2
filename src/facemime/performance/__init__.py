"""The performance: the record that fitting makes and everything after it reads.

- :mod:`.record`: :class:`Performance` (``PERF.json``) and :class:`RegionNeutrality`;
- :mod:`.series`: its time series as animation reads them (relative to the neutral,
  eased over doubtful frames, gaps filled).
"""

from __future__ import annotations

from .record import (
    PERFORMANCE_FORMAT,
    SCRIPTED,
    Camera,
    Performance,
    RegionNeutrality,
    SmoothingReport,
    find_source,
    names_a_video,
    portable_source,
)

__all__ = ["Performance", "PERFORMANCE_FORMAT", "RegionNeutrality", "SmoothingReport",
           "Camera", "portable_source", "find_source", "names_a_video", "SCRIPTED"]
