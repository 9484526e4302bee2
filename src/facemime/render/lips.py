"""Lips that close on a photo whose lips are parted.

A target photo smiling with its teeth showing is fitted with its lips apart, and when the
driver's lips touch the target's close (:mod:`facemime.retarget.contacts`). Two things
then keep them from reading as closed, to a viewer and to MediaPipe:

- **the photo's teeth on the lips.** CANDIDE-3's inner-lip loop has eight vertices, so a
  smile's curved opening falls partly inside its lip triangles: closing them carries
  those teeth along as a pale band between the lips. :func:`closed_lips_image` paints
  the photo's opening (MediaPipe's inner-lip contour, :data:`MOUTH_OPENING`, grown by
  :data:`GROW` pixels) over with lip, column by column, interpolated from the lip just
  above it to the lip just below: the texture the mask draws with. An open mouth never
  shows it (the mouth's inside, :mod:`facemime.render.mouth`, is drawn in the opening).
- **no line where the lips meet.** Closed lips meet in a dark line of shadow; two lips
  stretched together from a smile meet in none. :func:`seam_overlay` draws one along the
  mask's inner lips (corner, the midpoints of the three inner-lip pairs, corner), in the
  lips' own colour darkened (:data:`SEAM_SHADE`), as the lips close: opacity
  ``SEAM_OPACITY * k ** 2`` at closure ``k = 1 - gap / rest gap``, ``SEAM_HALF_WIDTH`` of
  the mouth's width wide on each side in the middle, tapering towards the corners.

Photos whose lips touch (:data:`PARTED_LIPS`) need neither and get neither.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from ..model.vertices import INNER_LIP_LEFT, INNER_LIP_MIDLINE, INNER_LIP_RIGHT, MOUTH_LOOP
from ..tracking.track import MOUTH_OPENING
from .cpu import grown_mask, owners_in_box, polygon_mask
from .eyes import polyline_distance
from .mouth import lip_gap

if TYPE_CHECKING:
    from ..retarget.target import Target

__all__ = ["MOUTH_OPENING", "PARTED_LIPS", "GROW", "SEAM_HALF_WIDTH", "SEAM_TAPER",
           "SEAM_OPACITY", "SEAM_SHADE", "parted_lips", "closed_lips_image", "face_image",
           "lip_closure", "seam_line", "seam_overlay"]

#: MediaPipe's inner-lip gap (landmarks 13 to 14) over its eye-corner distance (33 to 263)
#: above which a photo's lips are parted: the judge's "lips touch" bound
#: (:data:`facemime.judge.Thresholds.lips_touch`).
PARTED_LIPS = 0.015
#: Pixels the photo's opening is grown by before it is painted over (its edge is blurred).
GROW = 1
#: The seam's half width in the middle, as a fraction of the mouth's inner width.
SEAM_HALF_WIDTH = 0.012
#: The seam's width at the corners, as a fraction of its width in the middle.
SEAM_TAPER = 0.4
#: The seam's opacity where the lips are closed.
SEAM_OPACITY = 0.85
#: The seam's colour: the lips' colour times this.
SEAM_SHADE = 0.45


def parted_lips(landmarks: np.ndarray) -> np.ndarray | None:
    """The photo's mouth opening, (20, 2) pixels (MediaPipe's inner-lip contour,
    :data:`MOUTH_OPENING`), where its lips are apart by more than :data:`PARTED_LIPS`;
    None where they touch or the landmarks are not all known.

    Parameters
    ----------
    landmarks : (478, 2 or 3) array_like
        MediaPipe's landmarks of the photo, pixels.
    """
    lm = np.asarray(landmarks, dtype=np.float64)[:, :2]
    if len(lm) < 468 or not np.isfinite(lm[list(MOUTH_OPENING) + [33, 263]]).all():
        return None
    eyes = float(np.linalg.norm(lm[263] - lm[33]))
    if eyes <= 0 or np.linalg.norm(lm[14] - lm[13]) / eyes <= PARTED_LIPS:
        return None
    return lm[list(MOUTH_OPENING)].copy()


def closed_lips_image(image: np.ndarray, opening: np.ndarray, *, grow: int = GROW
                      ) -> np.ndarray:
    """The photo with its mouth's opening painted over with lip (see the module).

    Parameters
    ----------
    image : (H, W, C) array_like
    opening : (k, 2) array_like
        The opening's polygon, pixels (:func:`parted_lips`).
    grow : int
        Pixels the opening is grown by, each way.

    Returns
    -------
    (H, W, C) ndarray
        Of the image's dtype; each column of the grown opening runs linearly from the
        pixel just above it to the pixel just below it.
    """
    img = np.asarray(image)
    h, w = img.shape[:2]
    poly = np.asarray(opening, dtype=np.float64)
    x0, y0 = (max(0, int(np.floor(v)) - grow - 2) for v in poly.min(axis=0))
    x1 = min(w, int(np.ceil(poly[:, 0].max())) + grow + 2)
    y1 = min(h, int(np.ceil(poly[:, 1].max())) + grow + 2)
    out = np.array(img, copy=True)
    if x1 <= x0 or y1 <= y0:
        return out
    inside = grown_mask(polygon_mask(poly, (x0, y0, x1, y1)), grow)  # 4-connected
    patch = out[y0:y1, x0:x1].astype(np.float64)
    for j in np.flatnonzero(inside.any(axis=0)):
        rows = np.flatnonzero(inside[:, j])
        top, bottom = rows.min() - 1, rows.max() + 1
        if top < 0 or bottom >= len(patch):
            continue
        t = ((rows - top) / (bottom - top))[:, None]
        patch[rows, j] = (1 - t) * patch[top, j] + t * patch[bottom, j]
    if np.issubdtype(out.dtype, np.integer):
        patch = np.clip(np.rint(patch), np.iinfo(out.dtype).min, np.iinfo(out.dtype).max)
    out[y0:y1, x0:x1] = patch.astype(out.dtype)
    return out


@lru_cache(maxsize=16)
def face_image(target: Target) -> np.ndarray:
    """The photo the mask is textured from: the target's, with its mouth's opening
    painted over with lip where its lips are parted (:attr:`Target.lips`,
    :func:`closed_lips_image`); (H, W, 3) uint8, read-only (cached a target)."""
    if target.lips is None:
        return target.image
    out = closed_lips_image(target.image, target.lips)
    out.setflags(write=False)
    return out


def lip_closure(g: np.ndarray, rest: np.ndarray) -> float:
    """``1 - gap / rest gap`` of the inner lips (the mean over the three pairs, model
    units, y up), in [0, 1]; 0 where the rest lips are not apart."""
    rest_gap = lip_gap(rest)
    if rest_gap <= 1e-9:
        return 0.0
    return float(np.clip(1.0 - lip_gap(g) / rest_gap, 0.0, 1.0))


def seam_line(screen: np.ndarray) -> np.ndarray:
    """(5, 2) where the lips meet: the inner-lip loop's corners and its pairs' midpoints,
    from the subject's left corner, in the pixels of ``screen`` (V, 2 or 3)."""
    s = np.asarray(screen, dtype=np.float64)[:, :2]
    mids = [(s[a] + s[b]) / 2 for a, b in (INNER_LIP_LEFT, INNER_LIP_MIDLINE, INNER_LIP_RIGHT)]
    return np.array([s[MOUTH_LOOP[0]], *mids, s[MOUTH_LOOP[4]]])


def seam_overlay(screen: np.ndarray, triangles: np.ndarray, closure: float, width: int,
                 height: int) -> tuple[np.ndarray, tuple[slice, slice]] | None:
    """The opacity of the lips' seam in a view, or None where there is none to draw.

    Parameters
    ----------
    screen : (N, 3) array_like
        The mesh in the pixels of a ``width x height`` image (y down, z towards the
        viewer), the mask's vertices first.
    triangles : (T, 3) array_like of int
        The triangles drawn: the seam shows only on pixels whose nearest surface is a
        lip triangle (one with an inner-lip vertex), not on a nose in front of it.
    closure : float
        :func:`lip_closure`.
    width, height : int

    Returns
    -------
    (alpha, (rows, columns)) or None
        (h, w) opacities in [0, 1] and the box of the image they cover; None where the
        seam would be too faint to change a pixel (or falls outside the image).
    """
    if SEAM_OPACITY * closure ** 2 < 0.5 / 255:  # nothing a uint8 view would show
        return None
    s = np.asarray(screen, dtype=np.float64)
    line = seam_line(s)
    half = max(SEAM_HALF_WIDTH * float(np.linalg.norm(line[0] - line[-1])), 0.5)
    x0, y0 = (int(max(0, np.floor(line[:, i].min() - half - 2))) for i in (0, 1))
    x1 = int(min(width, np.ceil(line[:, 0].max() + half + 2)))
    y1 = int(min(height, np.ceil(line[:, 1].max() + half + 2)))
    if x1 <= x0 or y1 <= y0:
        return None
    d, along = polyline_distance(line - [x0, y0], y1 - y0, x1 - x0)
    w = half * (SEAM_TAPER + (1.0 - SEAM_TAPER) * np.sin(np.pi * along))
    tris = np.asarray(triangles)
    owner = owners_in_box(s, tris, (x0, y0, x1, y1))
    lip = np.asarray(np.isin(tris, MOUTH_LOOP).any(axis=1))
    mine = (owner >= 0) & lip[np.maximum(owner, 0)]
    alpha = SEAM_OPACITY * closure ** 2 * np.clip(w - d + 0.5, 0.0, 1.0) * mine
    return alpha, (slice(y0, y1), slice(x0, x1))
