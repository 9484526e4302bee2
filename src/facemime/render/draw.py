"""Pictures to check the work: landmarks and meshes drawn over frames.

Pure functions from an image and arrays of points to a new image; nothing is drawn
in place. Point and line sizes follow the size of the face, so a drawing reads the
same on a 320x240 clip and on a 4K photo.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["draw_landmarks", "draw_label", "draw_mesh", "label_patch", "landmark_contours"]

LANDMARK_COLOUR = (40, 255, 120)
CONTOUR_COLOUR = (255, 220, 40)
MESH_COLOUR = (80, 170, 255)
WARNING_COLOUR = (255, 80, 60)


@lru_cache(maxsize=1)
def landmark_contours() -> np.ndarray:
    """(E, 2) landmark index pairs of MediaPipe's face contours (eyes, brows, lips, oval).

    Taken from the installed mediapipe package at run time.
    """
    from mediapipe.tasks.python.vision import FaceLandmarksConnections

    edges = [(c.start, c.end) for c in FaceLandmarksConnections.FACE_LANDMARKS_CONTOURS]
    return np.array(edges, dtype=np.int64).reshape(-1, 2)


def _face_scale(points: np.ndarray) -> float:
    finite = points[np.isfinite(points).all(axis=1)]
    if len(finite) == 0:
        return 100.0
    extent = finite.max(axis=0) - finite.min(axis=0)
    return float(max(extent.max(), 1.0))


def draw_landmarks(
    image: np.ndarray,
    points: np.ndarray,
    *,
    contours: bool = True,
    colour: tuple[int, int, int] = LANDMARK_COLOUR,
) -> np.ndarray:
    """Draw face landmarks (and their contour lines) over an image.

    Parameters
    ----------
    image : (H, W, 3) ndarray of uint8
        RGB frame.
    points : (P, 2 or 3) array_like
        Landmarks in pixels; rows with NaN are skipped.
    contours : bool, default True
        Also draw MediaPipe's eye, brow, lip and face-oval contours (needs P == 478).
    colour : (3,) tuple of int

    Returns
    -------
    (H, W, 3) ndarray of uint8
        A new image.
    """
    from PIL import Image, ImageDraw

    pts = np.asarray(points, dtype=np.float64)[:, :2]
    canvas = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8))
    pen = ImageDraw.Draw(canvas)
    scale = _face_scale(pts)
    width = max(1, int(round(scale / 180)))
    if contours and len(pts) == 478:
        for a, b in landmark_contours():
            if np.isfinite(pts[[a, b]]).all():
                pen.line([tuple(pts[a]), tuple(pts[b])], fill=CONTOUR_COLOUR, width=width)
    r = max(0.8, scale / 260)
    for x, y in pts[np.isfinite(pts).all(axis=1)]:
        pen.ellipse([x - r, y - r, x + r, y + r], fill=colour)
    return np.asarray(canvas)


def draw_mesh(
    image: np.ndarray,
    points: np.ndarray,
    triangles: np.ndarray,
    *,
    colour: tuple[int, int, int] = MESH_COLOUR,
    size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Draw a triangle mesh's edges over an image.

    Parameters
    ----------
    image : (H, W, 3) ndarray of uint8
    points : (V, 2 or 3) array_like
        Projected vertices in pixels.
    triangles : (T, 3) array_like of int
    size : (width, height), optional
        Return the drawing resized to this (bilinear), as resizing the full-size
        result would, without making that result first.

    Returns
    -------
    (H, W, 3) ndarray of uint8, or (height, width, 3) with ``size``
    """
    from PIL import Image, ImageDraw

    pts = np.asarray(points, dtype=np.float64)[:, :2]
    tri = np.asarray(triangles, dtype=np.int64)
    edges = np.unique(np.sort(tri[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    canvas = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8))
    pen = ImageDraw.Draw(canvas)
    width = max(1, int(round(_face_scale(pts) / 250)))
    ends = pts[edges]  # (E, 2, 2): both ends of each edge
    for a, b in ends[np.isfinite(ends).all(axis=(1, 2))].tolist():
        pen.line([tuple(a), tuple(b)], fill=colour, width=width)
    if size is not None:
        canvas = canvas.resize((int(size[0]), int(size[1])), Image.Resampling.BILINEAR)
    return np.asarray(canvas)


@lru_cache(maxsize=8)
def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


@lru_cache(maxsize=256)
def label_patch(text: str, height: int, colour: tuple[int, int, int]
                ) -> tuple[np.ndarray, int, int]:
    """The opaque box of a label for images ``height`` tall, and where it goes.

    Returns
    -------
    patch : (h, w, 3) ndarray of uint8
        Cached: do not modify.
    left, top : int
        Where its top-left corner goes in the image (it may need cropping).
    """
    from PIL import Image, ImageDraw

    size = max(10, height // 24)
    font = _font(size)
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    x0, y0, x1, y1 = (int(v) for v in probe.textbbox((size // 2, size // 2), text, font=font))
    pad = size // 4
    left, top = max(0, x0 - pad), max(0, y0 - pad)
    box = Image.new("RGB", (x1 + pad - left + 1, y1 + pad - top + 1), (0, 0, 0))
    ImageDraw.Draw(box).text((size // 2 - left, size // 2 - top), text, fill=colour, font=font)
    return np.asarray(box), left, top


def draw_label(image: np.ndarray, text: str, *,
               colour: tuple[int, int, int] = WARNING_COLOUR) -> np.ndarray:
    """Write a short label in the top-left corner of an image, on a dark box.

    The box is drawn once per text and image height, then pasted.
    """
    out = np.array(image, dtype=np.uint8, copy=True)
    patch, left, top = label_patch(text, out.shape[0], tuple(colour))
    h = min(patch.shape[0], out.shape[0] - top)
    w = min(patch.shape[1], out.shape[1] - left)
    if h > 0 and w > 0:
        out[top:top + h, left:left + w] = patch[:h, :w]
    return out
