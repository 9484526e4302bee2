"""Gaze: where each eye looks, from MediaPipe's iris landmarks, its eye corners and the head.

The model. Each eyeball turns about a centre ``B w`` behind the midpoint ``m`` of its
corners, and its iris centre lies ``A w`` from that centre, ``w`` the eye's width (corner
to corner, in the head's own axes: x to the subject's left, y up, z out of the face)::

    iris = m + w (A d - B z),   d = (sin(yaw) cos(pitch), sin(pitch), cos(yaw) cos(pitch))

so that yaw > 0 turns the eye towards the subject's left, pitch > 0 up. The fits are
orthographic: the head's rotation ``R`` and a scale ``s`` (pixels per model unit) take
head axes to the image, ``P = [[1, 0, 0], [0, -1, 0]]`` dropping depth with y down::

    iris_img - m_img = s w P R (A d - B z)                                  (1)

The corners give ``s w``: ``corner_img = s w P R k`` for the unit direction ``k`` of
CANDIDE-3's corner to corner (its eyes turn back towards the temples), so
``s w = |corner_img| / |P R k|``. Then (1) is ``M d = b`` with ``M = P R`` (2 x 3) and
``b = ((iris_img - m_img) / (s w) + B M z) / A``: a line of directions ``d0 + t n``
(``d0 = M^+ b``, ``n`` spanning M's null space, the camera's axis in head coordinates)
that meets the unit sphere where ``|d0|^2 + t^2 = 1``; the root that faces out of the
face is the gaze (:func:`eye_directions`). With the head turned, the eyeball's centre is
no longer behind the corners' midpoint in the image, and (1) accounts for it; an iris
seen further out than the sphere allows is taken at its rim.

``A`` and ``B`` are anatomical: an eye is about 29 mm corner to corner, its centre of
rotation about 13 mm behind the cornea and 10 mm behind the iris, and the corners about
7 mm behind the cornea's apex (Atchison and Smith, Optics of the Human Eye, 2000):
``A = 10 / 29``, ``B = (13 - 7) / 29``. They scale the angles (and the animation's
iris moves with the same model, :mod:`facemime.render.eyes`), so a tracked turn of the
iris by a tenth of the eye's width is about 17 degrees.

Angles are stored per eye in degrees (:attr:`facemime.performance.Performance.gaze`),
relative to the head; animation takes them relative to the driver's own rest (the
median over its neutral eye frames: a person at rest mostly looks at the camera, and
MediaPipe's corner points sit a little off the eyeball's axis).
"""

from __future__ import annotations

import numpy as np

from ..model.candide import rotation_matrix_degrees
from ..model.vertices import LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS

__all__ = ["IRIS_ARM", "CENTRE_BEHIND", "IRIS_CENTRES", "IRIS_RIMS", "EYE_CORNERS",
           "MODEL_CORNERS", "MEAN_CORNER_AXES", "corner_axes", "eye_directions",
           "gaze_angles", "angles_from_directions", "directions_from_angles", "iris_offset"]

#: ``A``: the iris centre's distance from the eyeball's centre, in eye widths.
IRIS_ARM = 10.0 / 29.0
#: ``B``: how far the eyeball's centre lies behind the corners' midpoint, in eye widths.
CENTRE_BEHIND = 6.0 / 29.0
#: MediaPipe's iris centres, subject's left eye then right (468-472 ring the right iris,
#: 473-477 the left).
IRIS_CENTRES = (473, 468)
#: The four points on each iris's rim, in the same order.
IRIS_RIMS = ((474, 475, 476, 477), (469, 470, 471, 472))
#: MediaPipe's (outer, inner) eye corners, subject's left eye then right.
EYE_CORNERS = ((263, 362), (33, 133))
#: CANDIDE-3's (outer, inner) eye corner vertices, left eye then right
#: (:mod:`facemime.model.vertices`).
MODEL_CORNERS = (LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS)

#: The unit corner-to-corner directions (outer minus inner) of CANDIDE-3's mean shape,
#: left eye then right: the eyes' outer corners lie 0.11 model units behind the inner
#: ones, 0.34 apart (used where no fitted mask is at hand, as in :mod:`facemime.judge`).
MEAN_CORNER_AXES = ((0.9506, 0.0, -0.3104), (-0.9506, 0.0, -0.3104))

_P = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def corner_axes(model_vertices: np.ndarray) -> np.ndarray:
    """(2, 3) unit corner-to-corner directions (outer minus inner) of a mask's eyes."""
    v = np.asarray(model_vertices, dtype=np.float64)
    k = np.array([v[o] - v[i] for o, i in MODEL_CORNERS])
    return k / np.linalg.norm(k, axis=1, keepdims=True)


def eye_directions(iris: np.ndarray, outer: np.ndarray, inner: np.ndarray,
                   rotation: np.ndarray, corner_axis: np.ndarray) -> np.ndarray:
    """Unit gaze directions in head axes, by (1) of the module's model.

    Parameters
    ----------
    iris, outer, inner : (n, 2) array_like
        Image positions of one eye's iris centre and corners, pixels (y down).
    rotation : (n, 3, 3) array_like
        The head's rotation, head axes to camera axes (y up, z towards the camera); a
        rotation (orthonormal), as :func:`facemime.model.candide.rotation_matrix` makes.
    corner_axis : (3,) or (n, 3) array_like
        The eye's unit corner-to-corner direction (outer minus inner) in head axes (one
        a row: both eyes of a frame in one call).

    Returns
    -------
    (n, 3) ndarray
        NaN where an input is not finite.
    """
    iris, outer, inner = (np.asarray(a, dtype=np.float64) for a in (iris, outer, inner))
    rotation = np.asarray(rotation, dtype=np.float64)
    good = (np.isfinite(iris).all(axis=1) & np.isfinite(outer).all(axis=1)
            & np.isfinite(inner).all(axis=1) & np.isfinite(rotation).all(axis=(1, 2)))
    out = np.full((len(iris), 3), np.nan)
    if not good.any():
        return out
    axis = np.broadcast_to(np.asarray(corner_axis, dtype=np.float64), (len(good), 3))
    if not good.all():
        iris, outer, inner, rotation = iris[good], outer[good], inner[good], rotation[good]
        axis = axis[good]
    m = _P @ rotation  # (n, 2, 3)
    corner = outer - inner
    sw = np.linalg.norm(corner, axis=1) / np.maximum(
        np.linalg.norm(np.einsum("nij,nj->ni", m, axis), axis=1), 1e-9)
    z = np.array([0.0, 0.0, 1.0])
    offset = iris - 0.5 * (outer + inner)
    b = (offset / np.maximum(sw, 1e-9)[:, None] + CENTRE_BEHIND * (m @ z)) / IRIS_ARM
    # m's rows are two rows of a rotation (one negated): orthonormal, so its
    # pseudo-inverse is its transpose.
    d0 = np.einsum("nji,nj->ni", m, b)
    n = np.cross(m[:, 0], m[:, 1])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    t = np.sqrt(np.clip(1.0 - (d0 ** 2).sum(axis=1), 0.0, None))
    # Of d0 + t n and d0 - t n, the one facing out of the face (+z in head axes).
    d = d0 + np.where((n[:, 2] >= 0), 1.0, -1.0)[:, None] * t[:, None] * n
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    out[good] = d
    return out


def angles_from_directions(d: np.ndarray) -> np.ndarray:
    """(..., 2) ``[yaw, pitch]`` degrees of unit directions (..., 3) in head axes."""
    d = np.asarray(d, dtype=np.float64)
    yaw = np.degrees(np.arctan2(d[..., 0], d[..., 2]))
    pitch = np.degrees(np.arcsin(np.clip(d[..., 1], -1.0, 1.0)))
    return np.stack([yaw, pitch], axis=-1)


def directions_from_angles(angles: np.ndarray) -> np.ndarray:
    """(..., 3) unit directions in head axes of ``[yaw, pitch]`` degrees (..., 2)."""
    a = np.radians(np.asarray(angles, dtype=np.float64))
    yaw, pitch = a[..., 0], a[..., 1]
    return np.stack([np.sin(yaw) * np.cos(pitch), np.sin(pitch),
                     np.cos(yaw) * np.cos(pitch)], axis=-1)


def gaze_angles(landmarks: np.ndarray, rotation: np.ndarray,
                axes: np.ndarray | tuple = MEAN_CORNER_AXES) -> np.ndarray:
    """Each eye's gaze, relative to the head, from MediaPipe's landmarks.

    Parameters
    ----------
    landmarks : (n, 478, 2 or 3) array_like
        Pixels (x, y; a third column is not used).
    rotation : (n, 3) or (n, 3, 3) array_like
        The head's ``[yaw, pitch, roll]`` in degrees (the fit's convention), or its
        rotation matrices (head axes to camera axes).
    axes : (2, 3) array_like
        The eyes' corner-to-corner directions in head axes (:func:`corner_axes` of the
        fitted mask; default CANDIDE-3's mean shape's).

    Returns
    -------
    (n, 2, 2) ndarray
        Degrees, ``[eye, (yaw, pitch)]`` with eye 0 the subject's left; NaN on frames
        without landmarks or pose.
    """
    raw = np.asarray(landmarks)
    if raw.ndim != 3 or raw.shape[1] < 478:
        raise ValueError(f"landmarks must be (n, 478, 2|3) with the iris points, got {raw.shape}")

    def both(indices: tuple[int, int]) -> np.ndarray:
        # (2n, 2) eye by eye, float64 only where read (12 KB a frame otherwise)
        return np.asarray(raw[:, list(indices), :2], dtype=np.float64
                          ).transpose(1, 0, 2).reshape(-1, 2)

    n = len(raw)
    r = np.asarray(rotation, dtype=np.float64)
    if r.ndim == 2:
        r = rotation_matrix_degrees(r)
    axes = np.asarray(axes, dtype=np.float64)
    outer, inner = zip(*EYE_CORNERS, strict=True)
    d = eye_directions(both(IRIS_CENTRES), both(outer), both(inner),
                       np.concatenate([r, r]), np.repeat(axes, n, axis=0))
    return angles_from_directions(d).reshape(2, n, 2).transpose(1, 0, 2)


def iris_offset(angles: np.ndarray, width: float) -> np.ndarray:
    """(..., 3) how far the iris centre moves from straight ahead, in head axes.

    ``w A (d(yaw, pitch) - d(0, 0))`` for an eye ``width`` wide (model units): what the
    animation moves a target's iris by.
    """
    d = directions_from_angles(angles)
    return width * IRIS_ARM * (d - np.array([0.0, 0.0, 1.0]))
