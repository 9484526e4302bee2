"""A performance as CSV, one row a frame, in one of two layouts (:data:`CSV_LAYOUTS`).

``openface`` (``facemime export``, the default): OpenFace 2.2's ``FeatureExtraction``
table, so that the tools that read OpenFace (py-feat's ``read_openface``, R's and
pandas' readers of OpenFace output) read action units, gaze and head pose from it. Its
columns, in OpenFace's order, with OpenFace's separator ``", "`` (comma and space)
between cells and in the header::

    frame, face_id, timestamp, confidence, success,
    [gaze_0_x, gaze_0_y, gaze_0_z, gaze_1_x, gaze_1_y, gaze_1_z, gaze_angle_x, gaze_angle_y,]
    pose_Tx, pose_Ty, pose_Tz, pose_Rx, pose_Ry, pose_Rz,
    AU01_r, ..., AU45_r, AU01_c, ..., AU45_c

Conventions (also in ``docs/export.md``):

- ``frame``: 1-based, as OpenFace counts (facemime's frame index + 1); ``face_id``: 0
  (one face); ``timestamp``: seconds from the start of the source.
- ``confidence``: the fit's confidence in [0, 1] where the performance has one, else
  1 on fitted frames; ``success``: 1 or 0.
- Gaze, where the performance has it (:func:`openface_gaze`): each eye's unit direction
  in camera axes (x right, y down, z away from the camera; eye 0 the one on the
  image's left, the subject's right), and ``gaze_angle_x, gaze_angle_y``, radians, of
  their mean: ``atan2(x, -z)`` and ``atan2(y, -z)``.
- ``pose_Tx, pose_Ty, pose_Tz``: millimetres, the model origin (between the eyes and the
  nose tip) in OpenFace's camera frame (x right, y down, z away from the camera), its
  image position ``(u, v)`` back-projected through the fit's camera at the head's
  depth ``Z`` (:func:`openface_translation`): ``X = (u - cx) Z / f``, ``Y = (v - cy)
  Z / f``, the principal point ``(cx, cy)`` at the image centre as OpenFace assumes
  without intrinsics. ``Z`` is the pose method's ``depth_mm``; the paper method records
  none, so for it ``Z`` is estimated the same way from its fitted scale, with the pose
  method's camera (``FOCAL_PER_WIDTH`` times the width, ``MM_PER_UNIT``). Without the
  source's size, 0.
- ``pose_Rx, pose_Ry, pose_Rz``: radians, as OpenFace (:func:`openface_rotation`).
- ``AUnn_r``: intensities 0-5, ``AUnn_c``: presence 0 or 1, of the action units that
  ``data/openface_aus.toml`` maps to the performance's units
  (:mod:`facemime.export.openface_aus`), relative to the performance's neutral. The
  others (AU06, AU07, AU14, and any whose units the performance lacks) are not in the
  file.
- Frames without a face: 0 in every column after ``success`` (and ``confidence`` 0), as
  OpenFace writes them; so is a value the fit lacks on a fitted frame.

pandas reads it with ``pandas.read_csv(path, skipinitialspace=True)`` (without the
option the names after the first begin with a space).

``facemime`` (``facemime fit --csv``): the performance's own channels as
``docs/performance.md`` defines them, comma-separated::

    frame, timestamp, success, confidence, residual, scale, yaw, pitch, roll, tx, ty,
    [depth_mm,] <one column per action unit id>

with ``frame`` 0-based, angles in degrees, ``tx, ty`` pixels, and the fitted values
empty on frames without a face.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..io import atomic_output
from ..model.candide import rotation_matrix
from ..performance import Performance
from ..performance.series import relative_actions
from .openface_aus import au_intensities, load_au_mapping

__all__ = ["CSV_LAYOUTS", "OPENFACE_FRAME_COLUMNS", "CSV_GAZE_COLUMNS",
           "OPENFACE_POSE_COLUMNS", "OPENFACE_SEPARATOR", "FACEMIME_COLUMNS", "csv_table",
           "write_csv", "openface_rotation", "openface_gaze", "openface_translation",
           "openface_action_units", "confidence_of"]

#: OpenFace's first columns.
OPENFACE_FRAME_COLUMNS = ("frame", "face_id", "timestamp", "confidence", "success")
#: OpenFace's gaze columns, after ``success`` where the performance has a gaze.
CSV_GAZE_COLUMNS = ("gaze_0_x", "gaze_0_y", "gaze_0_z", "gaze_1_x", "gaze_1_y", "gaze_1_z",
                    "gaze_angle_x", "gaze_angle_y")
#: OpenFace's head pose columns, before the action units.
OPENFACE_POSE_COLUMNS = ("pose_Tx", "pose_Ty", "pose_Tz", "pose_Rx", "pose_Ry", "pose_Rz")
#: What OpenFace writes between two cells, and between two names of the header.
OPENFACE_SEPARATOR = ", "

#: The columns of the ``facemime`` layout before the action units (and ``depth_mm``).
FACEMIME_COLUMNS = ("frame", "timestamp", "success", "confidence", "residual", "scale", "yaw",
                    "pitch", "roll", "tx", "ty")

#: facemime's model axes to OpenFace's camera axes: y and z flip.
_FLIP = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True, eq=False)
class _Table:
    """A layout's cells: names, (n, C) values, a printf format per column, separator."""

    header: list[str]
    values: np.ndarray
    formats: list[str]
    separator: str = ","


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


def openface_translation(translation_px: np.ndarray, depth_mm: np.ndarray, focal_px: float,
                         centre_px: tuple[float, float]) -> np.ndarray:
    """OpenFace's ``pose_Tx, pose_Ty, pose_Tz``: the image position back-projected.

    Parameters
    ----------
    translation_px : (n, 2) array_like
        Image position ``(u, v)`` of the model origin, pixels from the top-left
        corner, y down.
    depth_mm : (n,) array_like
        Its distance from the camera ``Z``, millimetres.
    focal_px : float
        The camera's focal length ``f``, pixels.
    centre_px : (float, float)
        The principal point ``(cx, cy)``, pixels.

    Returns
    -------
    (n, 3) ndarray
        Millimetres in camera axes (x right, y down, z away from the camera):
        ``((u - cx) Z / f, (v - cy) Z / f, Z)``; NaN where an input is.
    """
    uv = np.asarray(translation_px, dtype=np.float64)
    z = np.asarray(depth_mm, dtype=np.float64)
    xy = (uv - np.asarray(centre_px, dtype=np.float64)) * (z / focal_px)[:, None]
    return np.column_stack([xy, z])


def _metric_translation(p: Performance) -> np.ndarray:
    """(n, 3) ``pose_T*`` of ``p``, mm, through its camera (default: the pose method's)
    at its depth (default: estimated from the scale, as the pose method does)."""
    from ..fitting.pose_method import FOCAL_PER_WIDTH, MM_PER_UNIT

    width = float(p.source.get("width") or np.nan)
    height = float(p.source.get("height") or np.nan)
    focal = p.camera.focal_px if p.camera is not None else FOCAL_PER_WIDTH * width
    # The paper method has no depth: its scale through the pose method's camera.
    depth = p.depth_mm if p.depth_mm is not None else focal * MM_PER_UNIT / np.asarray(p.scale)
    return openface_translation(p.translation, depth, focal, (width / 2, height / 2))


def openface_action_units(performance: Performance) -> tuple[list[str], np.ndarray]:
    """OpenFace's ``AUnn_r`` and ``AUnn_c`` columns of a performance.

    Returns
    -------
    names : list of str
        ``AUnn_r`` of the graded action units that the performance's units carry, then
        ``AUnn_c`` of all that they carry, each in OpenFace's order.
    values : (n, len(names)) ndarray
        Intensities 0-5 relative to the performance's neutral
        (:func:`~facemime.export.openface_aus.au_intensities`), then presence 0 or 1
        (intensity above the mapping's ``presence_threshold``); NaN where the actions
        are.
    """
    mapping = load_au_mapping()
    aus, intensity = au_intensities(relative_actions(performance),
                                    performance.action_unit_ids, mapping)
    graded = [i for i, au in enumerate(aus) if mapping.graded[mapping.aus.index(au)]]
    with np.errstate(invalid="ignore"):
        presence = np.where(np.isnan(intensity), np.nan,
                            intensity > mapping.presence_threshold)
    names = [f"{aus[i]}_r" for i in graded] + [f"{au}_c" for au in aus]
    return names, np.column_stack([intensity[:, graded], presence])


def _openface_table(p: Performance) -> _Table:
    n = p.n_frames
    gaze = [] if p.gaze is None else [openface_gaze(p.gaze, p.rotation)]
    au_names, aus = openface_action_units(p)
    values = np.column_stack([
        np.arange(1, n + 1), np.zeros(n), p.time, confidence_of(p),
        p.success.astype(np.float64), *gaze, _metric_translation(p),
        openface_rotation(p.rotation), aus,
    ])
    head = len(OPENFACE_FRAME_COLUMNS)
    values[~p.success, head:] = 0.0  # OpenFace's zeros where no face
    values[:, head:] = np.where(np.isfinite(values[:, head:]), values[:, head:], 0.0)
    n_graded = sum(name.endswith("_r") for name in au_names)
    formats = (["%d", "%d", "%.6f", "%.4f", "%d"] + ["%.6f"] * (8 if gaze else 0)
               + ["%.3f"] * 3 + ["%.6f"] * 3 + ["%.4f"] * n_graded
               + ["%d"] * (len(au_names) - n_graded))
    header = [*OPENFACE_FRAME_COLUMNS, *(CSV_GAZE_COLUMNS if gaze else ()),
              *OPENFACE_POSE_COLUMNS, *au_names]
    return _Table(header, values, formats, OPENFACE_SEPARATOR)


def _facemime_table(p: Performance) -> _Table:
    depth = [] if p.depth_mm is None else [p.depth_mm]
    table = np.column_stack([
        np.arange(p.n_frames), p.time, p.success.astype(np.float64), np.asarray(p.confidence),
        p.residual,
        p.scale, p.rotation, p.translation, *depth, p.actions,
    ])
    names = [*FACEMIME_COLUMNS, *(["depth_mm"] if depth else []), *p.action_unit_ids]
    return _Table(names, table, ["%d", "%.6f", "%d"] + ["%.6g"] * (table.shape[1] - 3))


_LAYOUTS: dict[str, Callable[[Performance], _Table]] = {
    "openface": _openface_table, "facemime": _facemime_table}
#: The CSV layouts, the default first.
CSV_LAYOUTS = tuple(_LAYOUTS)


def _layout(name: str) -> Callable[[Performance], _Table]:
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
        ``openface``: 11 (+ 8 with gaze) + the action units' columns, never NaN;
        ``facemime``: 11 (+ 1 with depth) + K.
    """
    table = _layout(layout)(performance)
    return table.header, table.values + 0.0


def _cells(values: np.ndarray, fmt: str) -> np.ndarray:
    """(n,) one column's cells in ``fmt``: ``%d``, ``%.Nf`` (rounded first, so that no
    cell reads ``-0.000``) or ``%.Ng``; empty where a value is not finite."""
    if fmt == "%d":
        return np.char.mod(fmt, values.astype(np.int64))
    if fmt.endswith("f"):
        values = np.round(values, int(fmt[2:-1]))
    cells = np.char.mod(fmt, values + 0.0)  # + 0.0: no '-0' in the file
    cells[~np.isfinite(values)] = ""
    return cells


def write_csv(path: str | os.PathLike[str], performance: Performance, *,
              layout: str = "openface") -> Path:
    """Write the CSV in ``layout`` (atomically); see the module's documentation.

    Raises
    ------
    UsageError
        For an unknown layout.
    """
    table = _layout(layout)(performance)
    # Formatting a whole column at a time is many times faster than per cell.
    rows = _cells(table.values[:, 0], table.formats[0])
    for j in range(1, len(table.formats)):
        rows = np.char.add(np.char.add(rows, table.separator),
                           _cells(table.values[:, j], table.formats[j]))
    path = Path(path)
    with atomic_output(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        f.write("\n".join([table.separator.join(table.header), *rows.tolist()]) + "\n")
    return path
