"""Records for tests, built the one way the library builds them.

:func:`performance` makes a real :class:`~facemime.performance.Performance` (never a
stand-in object): every field a test does not name gets a plain default (a frontal,
still head fitted on every frame), and every field it names is passed through as given.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from facemime.model.candide import CandideModel
from facemime.performance import Performance


def performance(candide: CandideModel, n: int = 10, /, *, units: Sequence[str] = ("AUV0",),
                fps: float = 25.0, **fields) -> Performance:
    """A performance of ``n`` frames with the action units ``units``.

    Parameters
    ----------
    candide : CandideModel
        For the unit ids and names and the model record (``model``, a field, may be
        given too).
    n : int
        Frames.
    units : sequence of str
        Action unit ids.
    fps : float
        Frame rate of the default times and source.
    **fields
        Any :class:`Performance` field, overriding the default (``actions`` (n, K),
        ``success``, ``rotation``, ``translation``, ``depth_mm``, ``method``, ...).
    """
    units = tuple(units)
    defaults = dict(
        source={"path": "synthetic.mp4", "frames": n, "fps": fps, "width": 640, "height": 480},
        model={"name": "CANDIDE-3", "version": candide.version, "sha256": candide.sha256},
        method="paper", neutral_frame=0, neutral_frame_chosen="given",
        shape_unit_ids=candide.shape_unit_ids, shape_unit_names=candide.shape_unit_names,
        shape_units=np.zeros(candide.n_shape_units), shape_units_fitted=(),
        action_unit_ids=units,
        action_unit_names=tuple(candide.action_unit_names[candide.action_unit_index(u)]
                                for u in units),
        time=np.arange(n) / fps, success=np.ones(n, bool), scale=np.full(n, 100.0),
        rotation=np.zeros((n, 3)), translation=np.zeros((n, 2)),
        actions=np.zeros((n, len(units))), residual=np.zeros(n), eye_distance=np.ones(n))
    return Performance(**{**defaults, **fields})
