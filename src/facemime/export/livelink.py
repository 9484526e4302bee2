"""A performance as a Live Link Face CSV: ARKit's 52 channels, the head and the eyes.

Epic's Live Link Face app records takes as CSV, and Unreal's LiveLinkFaceImporter and
the Blender importers of that format read them. One row a frame::

    Timecode, BlendShapeCount, EyeBlinkLeft .. TongueOut (52), HeadYaw, HeadPitch,
    HeadRoll, LeftEyeYaw, LeftEyePitch, LeftEyeRoll, RightEyeYaw, RightEyePitch,
    RightEyeRoll

Conventions (also in ``docs/export.md``):

- The 52 names are ARKit's with a capital first letter, in the app's CSV order, which is
  Apple's except that ``JawRight`` comes before ``JawLeft`` and ``MouthRight`` before
  ``MouthLeft`` (the app's UDP packets keep Apple's order: mind the difference when
  reading one as the other).
- ``Timecode``: ``HH:MM:SS:FF.fff``, the frame ``FF`` within the second at the
  performance's frame rate and ``.fff`` the thousandths of a frame, from the start of the
  source (as the app writes its takes).
- ``BlendShapeCount``: 61 (the 52 and the nine angles), as the app writes.
- Weights in [0, 1] (:mod:`facemime.channels`, from the source ``--channels`` chooses).
- Head angles, radians: facemime's yaw (turning to the subject's left), pitch (nodding
  up) and roll; eye angles, radians, each eye's gaze relative to the head (yaw to the
  subject's left, pitch up; no roll: 0).
- Frames without a face hold the last face a second and ease to rest
  (:meth:`~facemime.channels.Channels.filled`), as animation does; so does the head.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..channels import ARKIT_NAMES, arkit_channels
from ..io import atomic_output
from ..performance import Performance
from ..performance.series import conjugate_gaze, fill_missing, rest_gaze

__all__ = ["LIVELINK_NAMES", "LIVELINK_ANGLES", "livelink_table", "write_livelink",
           "livelink_timecode"]


def _app_order() -> tuple[str, ...]:
    """ARKit's names as the app's CSV header has them: capitalised, jaw and mouth
    right before left."""
    names = list(ARKIT_NAMES)
    for left, right in (("jawLeft", "jawRight"), ("mouthLeft", "mouthRight")):
        i, j = names.index(left), names.index(right)
        names[i], names[j] = names[j], names[i]
    return tuple(n[0].upper() + n[1:] for n in names)


#: The 52 channel columns, in the app's CSV order.
LIVELINK_NAMES = _app_order()
#: The nine angle columns after them.
LIVELINK_ANGLES = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch",
                   "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll")


def livelink_timecode(time: np.ndarray, fps: float) -> list[str]:
    """``HH:MM:SS:FF.fff`` of each time (seconds) at ``fps`` frames a second."""
    rate = max(1, int(round(fps)))
    frames = np.round(np.asarray(time, dtype=np.float64) * rate * 1000.0).astype(np.int64)
    out = []
    for thousandths in frames.tolist():
        whole, part = divmod(thousandths, 1000)
        seconds, frame = divmod(whole, rate)
        minutes, second = divmod(seconds, 60)
        hours, minute = divmod(minutes, 60)
        out.append(f"{hours:02d}:{minute:02d}:{second:02d}:{frame:02d}.{part:03d}")
    return out


def _angles(performance: Performance) -> np.ndarray:
    """(n, 9) head and eye angles, radians, held over frames without a face; the eyes
    turned together from their rests (:func:`~facemime.performance.series.conjugate_gaze`)."""
    p = performance
    n = p.n_frames
    gaze = (np.zeros((n, 2, 2)) if p.gaze is None
            else conjugate_gaze(p.gaze, p.rotation, rest=rest_gaze(p)))
    table = np.column_stack([p.rotation, gaze[:, 0, 0], gaze[:, 0, 1], np.zeros(n),
                             gaze[:, 1, 0], gaze[:, 1, 1], np.zeros(n)])
    ok = p.success & np.isfinite(table).all(axis=1)
    if not ok.any():
        return np.zeros((n, 9))
    return np.radians(fill_missing(table, ok, p.time))


def livelink_table(performance: Performance, source: str = "fit"
                   ) -> tuple[list[str], list[str], np.ndarray]:
    """The header, the timecodes and the (n, 61) values of the Live Link Face CSV.

    Parameters
    ----------
    performance : Performance
    source : {'fit', 'mediapipe', 'blend'}
        Where the 52 channels come from (:func:`~facemime.channels.arkit_channels`).
    """
    channels = arkit_channels(performance, source)
    weights = channels.filled()
    order = [ARKIT_NAMES.index(n[0].lower() + n[1:]) for n in LIVELINK_NAMES]
    values = np.column_stack([weights[:, order], _angles(performance)])
    fps = float(performance.source.get("fps") or 0) or _frame_rate(performance.time)
    header = ["Timecode", "BlendShapeCount", *LIVELINK_NAMES, *LIVELINK_ANGLES]
    return header, livelink_timecode(performance.time, fps), values


def _frame_rate(time: np.ndarray) -> float:
    steps = np.diff(np.asarray(time, dtype=np.float64))
    steps = steps[steps > 0]
    return float(1.0 / np.median(steps)) if len(steps) else 30.0


def write_livelink(path: str | os.PathLike[str], performance: Performance, *,
                   source: str = "fit") -> Path:
    """Write the Live Link Face CSV (atomically); see the module's documentation."""
    header, timecodes, values = livelink_table(performance, source)
    count = str(values.shape[1])
    cells = np.char.mod("%.6f", values + 0.0)
    rows = [",".join([code, count, *row]) for code, row in zip(timecodes, cells.tolist(),
                                                                strict=True)]
    path = Path(path)
    with atomic_output(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        f.write("\n".join([",".join(header), *rows]) + "\n")
    return path
