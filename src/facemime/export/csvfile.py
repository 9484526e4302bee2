"""An OpenFace-style CSV of a performance: one row a frame, for analysis tools.

Columns, in the order and with the names of OpenFace's ``FeatureExtraction`` output
where they apply::

    frame, timestamp, confidence, success,
    pose_Tx, pose_Ty, pose_Tz, pose_Rx, pose_Ry, pose_Rz, <one column per action unit id>

Conventions (also in ``docs/export.md``):

- ``frame``: 1-based, as OpenFace counts (facemime's frame index + 1).
- ``timestamp``: seconds from the start of the source.
- ``confidence``: the fit's confidence in [0, 1] where the performance has one, else
  1 on fitted frames and 0 on the others.
- ``success``: 1 or 0.
- ``pose_Tx, pose_Ty``: the image position of the model origin, pixels, x right and y
  down (OpenFace gives millimetres in camera space; a 2D fit has no metric depth).
  ``pose_Tz``: the pose method's depth, the head's distance from the camera in mm
  (estimated from the fitted scale, see ``docs/performance.md``); empty for the paper
  method, which has none.
- ``pose_Rx, pose_Ry, pose_Rz``: radians, as OpenFace: the head's rotation in camera
  axes (x right, y down, z away from the camera) as ``R = Rx Ry Rz``. So ``pose_Rx`` is
  pitch, ``pose_Ry`` is minus facemime's yaw and ``pose_Rz`` minus its roll when the
  other angles are zero (facemime's model axes have y up and z towards the camera).
- Gaze, where the performance has it (MediaPipe's iris points: facemime's fits of
  videos and photos), between ``success`` and the pose as OpenFace orders them:
  ``gaze_0_x, gaze_0_y, gaze_0_z`` and ``gaze_1_x, ...``, each eye's unit direction in
  camera axes (x right, y down, z away from the camera; eye 0 the one on the image's
  left, the subject's right), and ``gaze_angle_x, gaze_angle_y``, radians, of their
  mean: ``atan2(x, -z)`` and ``atan2(y, -z)``. Looking at the camera gives about 0;
  looking to the subject's left, or down, positive.
- Action units: CANDIDE coefficients as fitted (1 is the unit's full displacement).
- Frames without a face: every fitted value is empty (NaN once loaded), confidence 0.

The header has no spaces after the commas (OpenFace's has), so pandas needs no options.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..io import atomic_output
from ..model.candide import rotation_matrix
from ..performance import Performance

__all__ = ["CSV_POSE_COLUMNS", "CSV_GAZE_COLUMNS", "csv_table", "write_csv", "openface_rotation",
           "openface_gaze", "confidence_of"]

#: The columns before the action units.
CSV_POSE_COLUMNS = ("frame", "timestamp", "confidence", "success", "pose_Tx", "pose_Ty",
                    "pose_Tz", "pose_Rx", "pose_Ry", "pose_Rz")
#: OpenFace's gaze columns, after ``success`` where the performance has a gaze.
CSV_GAZE_COLUMNS = ("gaze_0_x", "gaze_0_y", "gaze_0_z", "gaze_1_x", "gaze_1_y", "gaze_1_z",
                    "gaze_angle_x", "gaze_angle_y")

#: facemime's model axes to OpenFace's camera axes: y and z flip.
_FLIP = np.diag([1.0, -1.0, -1.0])


def openface_rotation(rotation_deg: np.ndarray) -> np.ndarray:
    """OpenFace's ``pose_Rx, pose_Ry, pose_Rz`` from facemime's ``[yaw, pitch, roll]``.

    Parameters
    ----------
    rotation_deg : (n, 3) array_like
        Degrees, ``R = Rz(roll) Ry(yaw) Rx(pitch)`` in model axes (x to the subject's
        left, y up, z towards the camera).

    Returns
    -------
    (n, 3) ndarray
        Radians ``(a, b, c)`` with ``F R F = Rx(a) Ry(b) Rz(c)``, ``F = diag(1, -1, -1)``
        taking model axes to camera axes (x right, y down, z away from the camera).
        NaN where the input is.
    """
    r = np.radians(np.asarray(rotation_deg, dtype=np.float64))
    m = _FLIP @ rotation_matrix(r[:, 0], r[:, 1], r[:, 2]) @ _FLIP
    # R = Rx(a) Ry(b) Rz(c): R[0,2] = sin b, R[1,2] = -sin a cos b, R[2,2] = cos a cos b,
    # R[0,1] = -cos b sin c, R[0,0] = cos b cos c.
    a = np.arctan2(-m[:, 1, 2], m[:, 2, 2])
    b = np.arcsin(np.clip(m[:, 0, 2], -1.0, 1.0))
    c = np.arctan2(-m[:, 0, 1], m[:, 0, 0])
    return np.column_stack([a, b, c])


def confidence_of(performance: Performance) -> np.ndarray:
    """(n,) the performance's ``confidence`` where it has one, else ``success`` as 1/0."""
    ok = np.asarray(performance.success, dtype=bool)
    value = getattr(performance, "confidence", None)
    if value is None:
        return ok.astype(np.float64)
    return np.where(ok, np.nan_to_num(np.asarray(value, dtype=np.float64)), 0.0)


def openface_gaze(gaze_deg: np.ndarray, rotation_deg: np.ndarray) -> np.ndarray:
    """OpenFace's eight gaze columns from facemime's gaze and head rotation.

    Parameters
    ----------
    gaze_deg : (n, 2, 2) array_like
        :attr:`Performance.gaze`: each eye's ``(yaw, pitch)`` relative to the head,
        degrees, eye 0 the subject's left.
    rotation_deg : (n, 3) array_like
        The head's ``[yaw, pitch, roll]``, degrees.

    Returns
    -------
    (n, 8) ndarray
        ``gaze_0_x .. gaze_1_z`` (unit vectors in camera axes, eye 0 the subject's
        right), ``gaze_angle_x, gaze_angle_y`` (radians); NaN where an input is.
    """
    from ..fitting.gaze import directions_from_angles

    r = rotation_matrix(*np.radians(np.asarray(rotation_deg, dtype=np.float64)).T)
    d = directions_from_angles(gaze_deg)  # (n, 2, 3) head axes
    camera = np.einsum("ij,njk,nek->nei", _FLIP, r, d)  # OpenFace's camera axes
    mean = camera.mean(axis=1)
    angles = np.column_stack([np.arctan2(mean[:, 0], -mean[:, 2]),
                              np.arctan2(mean[:, 1], -mean[:, 2])])
    return np.column_stack([camera[:, 1], camera[:, 0], angles])


def csv_table(performance: Performance) -> tuple[list[str], np.ndarray]:
    """The header and the (n, 10 [+ 8] + K) values of the CSV, NaN where a cell is empty."""
    p = performance
    n = p.n_frames
    t = np.asarray(p.translation, dtype=np.float64)
    tz = t[:, 2] if t.shape[1] >= 3 else np.full(n, np.nan)
    ok = np.asarray(p.success, dtype=bool)
    looks = getattr(p, "gaze", None)
    gaze = [] if looks is None else [openface_gaze(looks, p.rotation)]
    table = np.column_stack([
        np.arange(1, n + 1), p.time, confidence_of(p), ok.astype(np.float64), *gaze,
        t[:, 0], t[:, 1], tz, openface_rotation(p.rotation), p.actions,
    ])
    table[~ok, 4:] = np.nan
    table += 0.0  # no '-0' in the file
    names = CSV_POSE_COLUMNS[:4] + (CSV_GAZE_COLUMNS if gaze else ()) + CSV_POSE_COLUMNS[4:]
    return [*names, *p.action_unit_ids], table


def write_csv(path: str | os.PathLike[str], performance: Performance) -> Path:
    """Write the CSV (atomically); see the module's documentation for the columns."""
    header, table = csv_table(performance)
    lines = [",".join(header)]
    # Formatting a whole column at a time is many times faster than per cell.
    columns = [np.char.mod("%d", table[:, 0].astype(np.int64)),
               np.char.mod("%.6f", table[:, 1]),
               np.char.mod("%.4g", table[:, 2]),
               np.char.mod("%d", table[:, 3].astype(np.int64))]
    for j in range(4, table.shape[1]):
        cells = np.char.mod("%.7g", table[:, j])
        cells[~np.isfinite(table[:, j])] = ""
        columns.append(cells)
    rows = columns[0]
    for column in columns[1:]:
        rows = np.char.add(np.char.add(rows, ","), column)
    lines.extend(rows.tolist())
    path = Path(path)
    with atomic_output(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    return path
