"""A performance as CSV, one row a frame, in one of two layouts (:data:`CSV_LAYOUTS`).

``openface`` (``facemime export``), for analysis tools that read OpenFace: columns, in
the order and with the names of OpenFace's ``FeatureExtraction`` output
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

``facemime`` (``facemime fit --csv``): the performance's own channels as
``docs/performance.md`` defines them::

    frame, timestamp, success, confidence, residual, scale, yaw, pitch, roll, tx, ty,
    [depth_mm,] <one column per action unit id>

with ``frame`` 0-based, angles in degrees, ``tx, ty`` pixels, and the fitted values
empty on frames without a face.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..io import atomic_output
from ..model.candide import rotation_matrix
from ..performance import Performance

__all__ = ["CSV_LAYOUTS", "CSV_POSE_COLUMNS", "CSV_GAZE_COLUMNS", "FACEMIME_COLUMNS",
           "csv_table", "write_csv", "openface_rotation", "openface_gaze", "confidence_of"]

#: The columns before the action units.
CSV_POSE_COLUMNS = ("frame", "timestamp", "confidence", "success", "pose_Tx", "pose_Ty",
                    "pose_Tz", "pose_Rx", "pose_Ry", "pose_Rz")
#: OpenFace's gaze columns, after ``success`` where the performance has a gaze.
CSV_GAZE_COLUMNS = ("gaze_0_x", "gaze_0_y", "gaze_0_z", "gaze_1_x", "gaze_1_y", "gaze_1_z",
                    "gaze_angle_x", "gaze_angle_y")

#: The columns of the ``facemime`` layout before the action units (and ``depth_mm``).
FACEMIME_COLUMNS = ("frame", "timestamp", "success", "confidence", "residual", "scale", "yaw",
                    "pitch", "roll", "tx", "ty")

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
    """(n,) the performance's ``confidence`` on fitted frames, 0 on the others."""
    return np.where(performance.success, np.nan_to_num(np.asarray(performance.confidence)), 0.0)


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


def _openface_table(p: Performance) -> tuple[list[str], np.ndarray, list[str]]:
    n = p.n_frames
    tz = p.depth_mm if p.depth_mm is not None else np.full(n, np.nan)
    gaze = [] if p.gaze is None else [openface_gaze(p.gaze, p.rotation)]
    table = np.column_stack([
        np.arange(1, n + 1), p.time, confidence_of(p), p.success.astype(np.float64), *gaze,
        p.translation, tz, openface_rotation(p.rotation), p.actions,
    ])
    table[~p.success, 4:] = np.nan
    names = CSV_POSE_COLUMNS[:4] + (CSV_GAZE_COLUMNS if gaze else ()) + CSV_POSE_COLUMNS[4:]
    formats = ["%d", "%.6f", "%.4g", "%d"] + ["%.7g"] * (table.shape[1] - 4)
    return [*names, *p.action_unit_ids], table, formats


def _facemime_table(p: Performance) -> tuple[list[str], np.ndarray, list[str]]:
    depth = [] if p.depth_mm is None else [p.depth_mm]
    table = np.column_stack([
        np.arange(p.n_frames), p.time, p.success.astype(np.float64), np.asarray(p.confidence),
        p.residual,
        p.scale, p.rotation, p.translation, *depth, p.actions,
    ])
    names = [*FACEMIME_COLUMNS, *(["depth_mm"] if depth else []), *p.action_unit_ids]
    return names, table, ["%d", "%.6f", "%d"] + ["%.6g"] * (table.shape[1] - 3)


_LAYOUTS: dict[str, Callable[[Performance], tuple[list[str], np.ndarray, list[str]]]] = {
    "openface": _openface_table, "facemime": _facemime_table}
#: The CSV layouts, the default first.
CSV_LAYOUTS = tuple(_LAYOUTS)


def _layout(name: str) -> Callable[[Performance], tuple[list[str], np.ndarray, list[str]]]:
    try:
        return _LAYOUTS[name]
    except KeyError:
        raise UsageError(f"unknown CSV layout {name!r}; expected one of "
                         f"{', '.join(CSV_LAYOUTS)}") from None


def csv_table(performance: Performance, layout: str = "openface"
              ) -> tuple[list[str], np.ndarray]:
    """The header and the values of the CSV in ``layout``, NaN where a cell is empty.

    Returns
    -------
    header : list of str
    table : (n, C) ndarray
        ``openface``: 10 (+ 8 with gaze) + K columns; ``facemime``: 11 (+ 1 with depth)
        + K.
    """
    header, table, _ = _layout(layout)(performance)
    return header, table + 0.0  # no '-0' in the file


def write_csv(path: str | os.PathLike[str], performance: Performance, *,
              layout: str = "openface") -> Path:
    """Write the CSV in ``layout`` (atomically); see the module's documentation.

    Raises
    ------
    UsageError
        For an unknown layout.
    """
    header, table, formats = _layout(layout)(performance)
    table = table + 0.0  # no '-0' in the file
    # Formatting a whole column at a time is many times faster than per cell.
    columns = []
    for j, fmt in enumerate(formats):
        if fmt == "%d":
            columns.append(np.char.mod(fmt, table[:, j].astype(np.int64)))
            continue
        cells = np.char.mod(fmt, table[:, j])
        cells[~np.isfinite(table[:, j])] = ""
        columns.append(cells)
    rows = columns[0]
    for column in columns[1:]:
        rows = np.char.add(np.char.add(rows, ","), column)
    path = Path(path)
    with atomic_output(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        f.write("\n".join([",".join(header), *rows.tolist()]) + "\n")
    return path
