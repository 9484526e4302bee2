"""Lips that close on a photo whose lips are parted: the texture's teeth painted over,
and a seam drawn where the lips meet (:mod:`facemime.render.lips`)."""

from __future__ import annotations

import numpy as np
import pytest

from facemime.render.lips import (
    PARTED_LIPS,
    SEAM_OPACITY,
    closed_lips_image,
    lip_closure,
    parted_lips,
    seam_line,
    seam_overlay,
)
from facemime.tracking.track import MOUTH_OPENING


def _landmarks(gap: float) -> np.ndarray:
    """478 landmarks: the eye corners 100 px apart, the inner lips an ellipse 40 px
    wide whose upper and lower midpoints (13, 14) are ``gap`` px apart."""
    lm = np.zeros((478, 3))
    lm[33, :2], lm[263, :2] = (50, 50), (150, 50)
    t = np.linspace(np.pi, -np.pi, len(MOUTH_OPENING), endpoint=False)
    ring = np.column_stack([100 + 20 * np.cos(t), 120 - 0.5 * gap * np.sin(t)])
    lm[list(MOUTH_OPENING), :2] = ring
    lm[13, :2], lm[14, :2] = (100, 120 - gap / 2), (100, 120 + gap / 2)
    return lm


def test_parted_lips_are_the_photos_opening_only_where_apart():
    """The inner-lip contour comes back where the lips are apart by more than
    PARTED_LIPS of the eye distance; None where they touch or a point is unknown."""
    apart = parted_lips(_landmarks(8.0))
    assert apart is not None and apart.shape == (len(MOUTH_OPENING), 2)
    assert parted_lips(_landmarks(0.9 * PARTED_LIPS * 100)) is None
    unknown = _landmarks(8.0)
    unknown[14] = np.nan
    assert parted_lips(unknown) is None


def test_the_teeth_between_parted_lips_are_painted_over_with_lip():
    """A photo's white teeth between a pink upper lip (above) and a red lower lip
    (below): inside the opening (grown by a pixel) each column runs from the upper lip's
    colour to the lower lip's, nothing as bright as the teeth is left, and outside the
    grown opening the photo is unchanged."""
    img = np.zeros((200, 200, 3), np.uint8)
    img[:120] = (200, 120, 130)
    img[120:] = (170, 60, 70)
    opening = parted_lips(_landmarks(12.0))
    yy, xx = np.mgrid[0:200, 0:200] + 0.5
    teeth = ((xx - 100) / 20) ** 2 + ((yy - 120) / 6) ** 2 < 1
    img[teeth] = (245, 245, 240)
    out = closed_lips_image(img, opening)
    assert out.dtype == np.uint8
    assert np.all(out[teeth] <= [200, 120, 130]) and np.all(out[teeth] >= [170, 60, 70])
    column = out[112:129, 100].astype(float)
    assert np.all(np.diff(column[:, 0]) <= 0)  # from the upper lip down to the lower
    far = ((xx - 100) / 23) ** 2 + ((yy - 120) / 9) ** 2 > 1
    np.testing.assert_array_equal(out[far], img[far])


def test_lip_closure_is_the_share_of_the_rest_gap_closed(candide):
    """0 at the rest mask, 1 where the inner lips touch, between in proportion; 0 on a
    rest whose lips touch."""
    opened = candide.deform(alpha=candide.full_alpha(["AUV11"], np.array([0.3])))
    half = candide.deform(alpha=candide.full_alpha(["AUV11"], np.array([0.15])))
    assert lip_closure(opened, opened) == 0.0
    assert lip_closure(candide.deform(), opened) == pytest.approx(1.0)
    assert lip_closure(half, opened) == pytest.approx(0.5)
    assert lip_closure(opened, candide.deform()) == 0.0


def _screen(g: np.ndarray) -> np.ndarray:
    """The mask frontal in a 1200-pixel image, y down, z towards the viewer (the mouth
    about 240 pixels wide)."""
    g = np.asarray(g, dtype=np.float64)
    return np.column_stack([600 + 600 * g[:, 0], 600 - 600 * g[:, 1], 600 * g[:, 2]])


def test_the_seam_lies_along_the_closed_lips_and_only_on_them(candide):
    """Closed lips get a seam of SEAM_OPACITY along their line, thicker in the middle
    than at the corners, nothing beyond a few pixels of it; half closed, a quarter as
    opaque; at rest none."""
    g = candide.deform()
    tri = candide.oriented_triangles()
    screen = _screen(g)
    alpha, (rows, cols) = seam_overlay(screen, tri, 1.0, 1200, 1200)
    line = seam_line(screen)
    middle = np.round(line[2]).astype(int) - [cols.start, rows.start]
    assert alpha[middle[1] - 1:middle[1] + 2, middle[0]].max() == pytest.approx(SEAM_OPACITY)
    yy, xx = np.mgrid[rows, cols] + 0.5
    below = yy > line[:, 1].max() + 4
    assert below.any() and alpha[below].max() == 0.0
    corner = np.round(line[0] + 0.15 * (line[1] - line[0])).astype(int)
    assert (alpha[:, middle[0]] > 0.1).sum() > (alpha[:, corner[0] - cols.start] > 0.1).sum()
    half, _ = seam_overlay(screen, tri, 0.5, 1200, 1200)
    assert half.max() == pytest.approx(0.25 * alpha.max())
    assert seam_overlay(screen, tri, 0.0, 1200, 1200) is None
    # Not on a surface in front of the lips: a card over the whole mouth hides it.
    x0, x1 = line[:, 0].min() - 20, line[:, 0].max() + 20
    y0, y1 = line[:, 1].min() - 20, line[:, 1].max() + 20
    card = np.array([[x0, y0, 900], [x1, y0, 900], [x1, y1, 900], [x0, y1, 900]])
    n = len(screen)
    quads = np.array([[n, n + 1, n + 2], [n, n + 2, n + 3], [n, n + 2, n + 1],
                      [n, n + 3, n + 2]])
    hidden = seam_overlay(np.concatenate([screen, card]), np.concatenate([tri, quads]), 1.0,
                          1200, 1200)[0]
    assert hidden.max() == 0.0


def test_a_photo_smiling_with_teeth_keeps_its_opening_and_a_closed_one_none(
        candide, audrey, landmarker_path, tmp_path):
    """The astronaut smiles with her teeth: her target keeps the opening, and the
    texture's teeth there are painted over (the photo itself is unchanged, and so is
    everything more than a few pixels from her mouth); audrey.jpg's lips touch: none."""
    skimage_data = pytest.importorskip("skimage.data")
    from PIL import Image

    from facemime.render.lips import face_image
    from facemime.retarget.target import Target

    assert audrey.lips is None and face_image(audrey) is audrey.image
    path = tmp_path / "astronaut.png"
    Image.fromarray(skimage_data.astronaut()).save(path)
    astronaut = Target.from_photo(path, candide, landmarker=landmarker_path)
    assert astronaut.lips is not None
    texture = face_image(astronaut)
    changed = np.abs(texture.astype(int) - astronaut.image).max(axis=2) > 0
    lo, hi = astronaut.lips.min(axis=0) - 4, astronaut.lips.max(axis=0) + 4
    ys, xs = np.nonzero(changed)
    assert len(ys) > 50
    assert xs.min() >= lo[0] and xs.max() <= hi[0] and ys.min() >= lo[1] and ys.max() <= hi[1]
    luma = texture[changed].astype(float).mean(axis=1)
    assert luma.max() < astronaut.image[changed].astype(float).mean(axis=1).max()
    np.testing.assert_array_equal(astronaut.image, skimage_data.astronaut())
