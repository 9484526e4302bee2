"""Gaze on the target: its own iris moved inside the eyeball layer.

The eyeball layer (:mod:`facemime.render.eyes`) draws the photo's eye openings at rest.
To make the target look where the driver looks, :func:`gaze_texture` warps the texture
inside each eye opening (the rest margins' polygon, in texture pixels) so that the
photo's iris disc moves by the iris's shift, and the sclera around it stretches on one
side and gathers on the other. For a pixel ``p`` of the opening, with the iris's centre
``c``, radius ``r`` and shift ``s``::

    q = p - s * f(|p - (c + s)|),   f = 1 within r, falling smoothly to 0 at r + L

with ``L = max(r, 2 |s|)``, so the map stays one to one (``|s| |f'| < 1``); the texture is
sampled at ``q``, and where ``q`` falls outside the opening (it would pick up lid skin
or lashes) at the largest fraction of the shift (:data:`STEPS`) that keeps it inside:
the opening's own rim stretches. Outside the
openings the texture is unchanged, and the lids, drawn over the layer, cover the iris as
they close.

The shift itself (:func:`iris_shift`) is the iris's move in the eye model of
:mod:`facemime.fitting.gaze` (the iris centre ``A w`` from the eyeball's centre) at the
driver's gaze relative to its rest, projected with the target photo's own pose: in
texture pixels, the same whichever view draws the layer.
"""

from __future__ import annotations

import numpy as np

from ..fitting.gaze import IRIS_CENTRES, IRIS_RIMS, iris_offset
from ..model.candide import rotation_matrix_degrees
from .cpu import polygon_mask, sample_bilinear
from .eyes import load_eyes

__all__ = ["iris_circles", "eye_openings", "opening_pixels", "iris_shift", "gaze_texture",
           "gaze_patches", "paste_patches", "MAX_SHIFT", "STEPS"]

#: The fractions of a pixel's shift tried, largest first, until its sample lies inside
#: the opening.
STEPS = (1.0, 0.8, 0.6, 0.4, 0.2, 0.0)
#: The largest shift of an iris, as a fraction of its eye's width (about 35 degrees).
MAX_SHIFT = 0.2


def iris_circles(landmarks: np.ndarray) -> np.ndarray:
    """(2, 3) each iris's ``(x, y, radius)`` in the image, left eye then right.

    Parameters
    ----------
    landmarks : (478, 2 or 3) array_like
        MediaPipe's landmarks of one frame, pixels.
    """
    lm = np.asarray(landmarks, dtype=np.float64)[:, :2]
    out = []
    for centre, rim in zip(IRIS_CENTRES, IRIS_RIMS, strict=True):
        c = lm[centre]
        out.append([*c, float(np.linalg.norm(lm[list(rim)] - c, axis=1).mean())])
    return np.array(out)


def eye_openings(uv: np.ndarray) -> list[np.ndarray]:
    """Each eye's opening at rest, a polygon (k, 2) in texture pixels: outer corner, the
    upper margin, inner corner, the lower margin back; left eye then right."""
    uv = np.asarray(uv, dtype=np.float64)
    return [uv[[eye.outer, *eye.upper, eye.inner, *eye.lower[::-1]]] for eye in load_eyes()]


def opening_pixels(image: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(N, 3) the image's pixels whose centres lie inside a polygon (k, 2), pixels."""
    img = np.asarray(image)
    h, w = img.shape[:2]
    box = _box(np.asarray(polygon, dtype=np.float64), 1, h, w)
    if box[2] <= box[0] or box[3] <= box[1]:
        return np.zeros((0, img.shape[2]), img.dtype)
    return img[box[1]:box[3], box[0]:box[2]][polygon_mask(polygon, box)]


def _box(polygon: np.ndarray, margin: float, height: int, width: int
         ) -> tuple[int, int, int, int]:
    lo = np.floor(polygon.min(axis=0) - margin).astype(int)
    hi = np.ceil(polygon.max(axis=0) + margin).astype(int)
    return (max(0, lo[0]), max(0, lo[1]), min(width, hi[0]), min(height, hi[1]))


def iris_shift(angles: np.ndarray, rest: np.ndarray, scale: float,
               rotation_deg: np.ndarray) -> np.ndarray:
    """(2, 2) each iris's shift in the photo, pixels, for gaze ``angles``.

    Parameters
    ----------
    angles : (2, 2) array_like
        ``[eye, (yaw, pitch)]`` degrees relative to the rest gaze, eye 0 the subject's
        left.
    rest : (V, 3) array_like
        The target's rest mask (its eyes' widths).
    scale, rotation_deg
        The photo's pose: pixels per model unit, ``[yaw, pitch, roll]``.

    Returns
    -------
    (2, 2) ndarray
        x, y (down); at most :data:`MAX_SHIFT` of each eye's width long.
    """
    rest = np.asarray(rest, dtype=np.float64)
    r = rotation_matrix_degrees(np.asarray(rotation_deg, dtype=np.float64))
    out = np.zeros((2, 2))
    for e, eye in enumerate(load_eyes()):
        width = float(np.linalg.norm(rest[eye.outer] - rest[eye.inner]))
        move = r @ iris_offset(np.nan_to_num(np.asarray(angles, dtype=np.float64)[e]), width)
        shift = scale * np.array([move[0], -move[1]])
        longest = MAX_SHIFT * width * scale
        length = float(np.linalg.norm(shift))
        out[e] = shift * min(1.0, longest / length) if length > 0 else shift
    return out


def gaze_patches(texture: np.ndarray, openings: list[np.ndarray], irises: np.ndarray,
                 shifts: np.ndarray) -> list[tuple[tuple[int, int, int, int], np.ndarray,
                                                   np.ndarray]]:
    """Each eye's warped pixels: ``(box, inside, values)``, box ``(x0, y0, x1, y1)``, the
    (h, w) pixels of the opening in it, and their new (N, 3) values (see the module).

    Parameters are :func:`gaze_texture`'s.
    """
    tex = np.asarray(texture)
    h, w = tex.shape[:2]
    out = []
    for opening, (cx, cy, radius), s in zip(openings, irises, shifts, strict=True):
        s = np.asarray(s, dtype=np.float64)
        if not np.isfinite(s).all() or np.hypot(*s) < 0.05 or radius <= 0:
            continue
        box = _box(opening, 1, h, w)
        x0, y0, x1, y1 = box
        if x1 <= x0 or y1 <= y0:
            continue
        inside = polygon_mask(opening, box)
        yy, xx = np.mgrid[y0:y1, x0:x1] + 0.5
        reach = max(radius, 2.0 * float(np.hypot(*s)))
        d = np.hypot(xx - (cx + s[0]), yy - (cy + s[1]))
        t = np.clip((d - radius) / reach, 0.0, 1.0)
        f = 1.0 - t * t * (3.0 - 2.0 * t)
        px, py, fi = xx[inside], yy[inside], f[inside]
        # The longest step back along the shift whose sample stays in the opening: lid
        # skin and lashes never move into the eye; the opening's own rim stretches.
        reach_in = np.zeros(len(px))
        found = np.zeros(len(px), bool)
        for step in STEPS:
            qi = np.clip(np.floor(py - s[1] * fi * step).astype(int) - y0, 0, y1 - y0 - 1)
            qj = np.clip(np.floor(px - s[0] * fi * step).astype(int) - x0, 0, x1 - x0 - 1)
            take = inside[qi, qj] & ~found
            reach_in[take] = step
            found |= take
        q = np.column_stack([px - s[0] * fi * reach_in, py - s[1] * fi * reach_in])
        out.append((box, inside, sample_bilinear(tex, q).astype(tex.dtype)))
    return out


def paste_patches(target: np.ndarray, patches: list) -> None:
    """Write :func:`gaze_patches` into ``target`` (in place)."""
    for (x0, y0, x1, y1), inside, values in patches:
        target[y0:y1, x0:x1][inside] = values


def gaze_texture(texture: np.ndarray, openings: list[np.ndarray], irises: np.ndarray,
                 shifts: np.ndarray) -> np.ndarray:
    """A copy of ``texture`` with each iris moved inside its eye's opening.

    Parameters
    ----------
    texture : (H, W, 3) array_like
    openings : list of (k, 2) ndarray
        :func:`eye_openings` in this texture's pixels.
    irises : (2, 3) array_like
        :func:`iris_circles` in this texture's pixels.
    shifts : (2, 2) array_like
        :func:`iris_shift` in this texture's pixels.

    Returns
    -------
    (H, W, 3) ndarray
        Of the texture's dtype.
    """
    out = np.array(texture, copy=True)
    paste_patches(out, gaze_patches(texture, openings, irises, shifts))
    return out
