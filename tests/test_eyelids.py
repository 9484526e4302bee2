"""Eyelids that close: the eye table, the layered mesh, and closed eyes MediaPipe reads as
closed, on both renderers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from PIL import Image

from facemime.render.compose import ViewSettings, front_view, profile_frame, profile_view
from facemime.render.cpu import rasterize
from facemime.render.eyes import (
    LASH_STRIP,
    TEXTURE_EASE,
    aperture,
    closure,
    eye_layers,
    eyeball_triangles,
    lash_overlays,
    lid_uv,
    load_eyes,
    push_behind,
    shut_lids,
)
from facemime.retarget import model_to_image


def _mask(candide, **units: float) -> np.ndarray:
    alpha = np.zeros(candide.n_action_units)
    for unit, value in units.items():
        alpha[candide.action_unit_index(unit)] = value
    return candide.deform(alpha=alpha)


def _front_screen(vertices: np.ndarray, size: int = 400) -> np.ndarray:
    """The mask seen from the front, the eyes around the middle of a size x size image."""
    return model_to_image(vertices, size * 0.9, np.zeros(3), [size / 2, size * 0.55])


def test_eye_table_matches_the_model(candide):
    """data/eyes.txt: the eyeball quads sit at z = -0.03 behind the margins; each column's
    lower margin, upper margin and crease lie one over the other, in that order, as do the
    lower margin and the row below it; the right eye mirrors the left."""
    v = candide.vertices
    left, right = load_eyes()
    for eye in (left, right):
        np.testing.assert_allclose(v[list(eye.eyeball), 2], -0.03)
        for below, lo, up, cr in zip(eye.below, eye.lower, eye.upper, eye.crease, strict=True):
            np.testing.assert_allclose(v[[below, lo, cr], 0], v[up, 0])
            assert v[below, 1] < v[lo, 1] < v[up, 1] < v[cr, 1]
        assert abs(v[eye.outer, 0]) > abs(v[eye.inner, 0])
    assert (v[list(left.margin), 0] > 0).all()
    for part in ("margin", "fold", "lower", "below", "eyeball"):
        np.testing.assert_allclose(v[list(getattr(right, part))],
                                   v[list(getattr(left, part))] * [-1, 1, 1])
    # The eye openings: 14 triangles an eye, each on an eyeball or the ring around it.
    ball = eyeball_triangles(candide.triangles)
    assert ball.sum() == 28
    ring = {v for eye in (left, right) for v in (*eye.margin, *eye.lower, *eye.eyeball)}
    assert set(np.unique(candide.triangles[ball]).tolist()) <= ring


def test_closure_follows_the_lids(candide):
    """c is 0 at rest and when the lids open wider, 1 when "Eyes closed" shuts them (AUV6 =
    1 brings each upper margin onto the lower one), about half way at 0.5, one eye for
    FAP19; beyond 1 the upper lid stops at the lower one."""
    rest = candide.vertices
    np.testing.assert_allclose(closure(rest, rest), [0, 0])
    np.testing.assert_allclose(closure(_mask(candide, AUV10=1.0), rest), [0, 0])
    np.testing.assert_allclose(closure(_mask(candide, AUV6=1.0), rest), [1, 1], atol=1e-9)
    np.testing.assert_allclose(closure(_mask(candide, AUV6=0.5), rest), [0.5, 0.5], atol=1e-9)
    wink = closure(_mask(candide, FAP19=0.06), rest)
    assert 0.6 < wink[0] < 0.9 and wink[1] == 0
    shut = shut_lids(_mask(candide, AUV6=1.3))
    for eye in load_eyes():
        assert aperture(shut, eye) == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_array_equal(shut[list(eye.upper), 1], shut[list(eye.lower), 1])
    np.testing.assert_array_equal(shut_lids(rest), rest)


def test_lid_texture_slides_with_closure(candide):
    """At c = 0 nothing moves; at c = 1 the upper margin takes skin t + 1 bands above the
    crease and the crease t bands, each eye by its own closure; the margin eased."""
    rng = np.random.default_rng(20240611)
    uv = candide.vertices[:, :2] * [200, -200] + [300, 300] + rng.normal(0, 0.5, (113, 2))
    same, corners = lid_uv(uv, [0.0, 0.0], [2.0, 1.5])
    np.testing.assert_array_equal(same, uv)
    np.testing.assert_allclose(corners, [uv[[e.outer, e.inner]] for e in load_eyes()])
    moved, _ = lid_uv(uv, [1.0, 0.0], [2.0, 1.5], strip=1.0)
    left, right = load_eyes()
    band = uv[list(left.crease)] - uv[list(left.upper)]
    np.testing.assert_allclose(moved[list(left.upper)], uv[list(left.crease)] + 3.0 * band)
    np.testing.assert_allclose(moved[list(left.crease)], uv[list(left.crease)] + 2.0 * band)
    untouched = np.setdiff1d(np.arange(113), left.upper + left.crease + left.lower)
    np.testing.assert_array_equal(moved[untouched], uv[untouched])
    # Part way, c = 0.25: the texture k = c ** TEXTURE_EASE = 0.5 of its way (early: the
    # photo's lashes stretched over a lid read as open), the margin (eased) k ** 2.
    k = 0.25 ** TEXTURE_EASE
    part, _ = lid_uv(uv, [0.25, 0.0], [2.0, 1.5], strip=1.0)
    np.testing.assert_allclose(part[list(left.crease)], uv[list(left.crease)] + 2 * k * band)
    np.testing.assert_allclose(part[list(left.upper)], uv[list(left.upper)] + k ** 2 * (
        uv[list(left.crease)] + 3.0 * band - uv[list(left.upper)]))


def test_layered_mesh_counts_indices_and_depth(candide):
    """The combined mesh: the mask's vertices, then the eyeball copies at rest, the upper
    lids' corners and the lash strips' rows; the mask's triangles (the eye openings on
    the copies, the lids' bands on the rows) and six more a strip; at rest the same
    surface as the mask's; the eyeball pushed behind every lid triangle of its eye."""
    tri = candide.oriented_triangles()
    rest = candide.vertices
    uv = rest[:, :2] * [200, -200] + [300, 300]
    g = _mask(candide, AUV6=1.2, AUV11=0.4)
    layers = eye_layers(g, rest, tri, uv, 1.5)
    ball = eyeball_triangles(tri)
    ball_vertices = np.unique(tri[ball])
    n = candide.n_vertices
    assert layers.n_mask == n and len(layers.source) == len(ball_vertices) + 4 + 6
    assert layers.triangles.shape == (len(tri) + 12, 3)
    assert layers.triangles.max() < len(layers.vertices)
    np.testing.assert_array_equal(layers.vertices[:n], shut_lids(g))
    np.testing.assert_array_equal(layers.source[layers.eyeball], ball_vertices)
    np.testing.assert_array_equal(layers.vertices[n:][layers.eyeball], rest[ball_vertices])
    np.testing.assert_array_equal(layers.uv[n:][layers.eyeball], uv[ball_vertices])
    # The eye openings use only copies; nothing else uses them; the eyeball vertices of
    # the mask are left unused.
    on_copies = (layers.triangles >= n).all(axis=1)
    np.testing.assert_array_equal(layers.source[layers.triangles[on_copies] - n],
                                  tri[ball])
    eyeball = [v for eye in load_eyes() for v in eye.eyeball]
    assert not np.isin(layers.triangles, eyeball).any()
    np.testing.assert_allclose(layers.closure, [1, 1])
    # At rest: the triangles away from the lids' bands are the mask's, point for point
    # and texel for texel; the strips' rows lie on their columns, LASH_STRIP of the way
    # to the crease, in place and in texture; the bands and strips cover what the bands
    # covered.
    still = eye_layers(rest, rest, tri, uv, 1.5)
    strip = still.blend > 0
    assert strip.sum() == 6 and (still.toward[strip] >= 0).all()
    src, dst = still.source[strip], still.toward[strip]
    np.testing.assert_allclose(still.vertices[n:][strip],
                               rest[src] + LASH_STRIP * (rest[dst] - rest[src]))
    np.testing.assert_allclose(still.uv[n:][strip], uv[src] + LASH_STRIP * (uv[dst] - uv[src]))
    rows = n + np.flatnonzero(strip)
    moved = np.isin(still.triangles[:len(tri)], rows).any(axis=1)
    np.testing.assert_array_equal(still.vertices[still.triangles[:len(tri)][~moved]],
                                  rest[tri[~moved]])
    np.testing.assert_array_equal(still.uv[still.triangles[:len(tri)][~moved]], uv[tri[~moved]])

    def area(points, triangles):
        a, b, c = (points[triangles[:, i], :2] for i in range(3))
        u, v = b - a, c - a
        return np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]).sum() / 2

    new = np.concatenate([still.triangles[:len(tri)][moved], still.triangles[len(tri):]])
    assert area(still.vertices, new) == pytest.approx(area(rest, tri[moved]), rel=1e-9)
    # Depth (z towards the viewer): every copy lies behind every vertex of the lid
    # triangles of its eye, by the gap; x, y unchanged.
    screen = _front_screen(layers.vertices)
    pushed = push_behind(screen, layers)
    np.testing.assert_array_equal(pushed[:, :2], screen[:, :2])
    np.testing.assert_array_equal(pushed[:n], screen[:n])
    for e in (0, 1):
        lids = np.unique(layers.triangles[(layers.triangle_eye == e) & ~on_copies])
        copies = n + np.flatnonzero(layers.eyeball & (layers.copy_eye == e))
        assert pushed[copies, 2].max() < pushed[lids, 2].min() - 1.0


def _owners(layers, size=400):
    screen = push_behind(_front_screen(layers.vertices, size), layers)
    return rasterize(screen, layers.triangles, size, size).triangle, screen


def test_lids_cover_the_eyeball_as_they_close(candide):
    """Rasterized from the front: the eyeball layer shows in the opening at rest, less as
    the lids close, and nowhere once they are shut (the lid skin covers it)."""
    tri = candide.oriented_triangles()
    rest = candide.vertices
    uv = rest[:, :2] * [200, -200] + [300, 300]
    seen = []
    for amount in (0.0, 0.5, 1.2):
        layers = eye_layers(_mask(candide, AUV6=amount), rest, tri, uv)
        owner, _ = _owners(layers)
        on_copies = (layers.triangles >= layers.n_mask).all(axis=1)
        seen.append(int(on_copies[owner[owner >= 0]].sum()))
    assert seen[0] > 1000 and 0.25 * seen[0] < seen[1] < 0.75 * seen[0]
    assert seen[2] == 0


def test_lash_line_only_where_the_eye_is_nearest(candide):
    """The lash line of a shut eye runs along its margin; at rest there is none; where a
    surface in front hides the eye, none is drawn there."""
    tri = candide.oriented_triangles()
    rest = candide.vertices
    uv = rest[:, :2] * [200, -200] + [300, 300]
    assert lash_overlays(_owners(eye_layers(rest, rest, tri, uv))[1],
                         eye_layers(rest, rest, tri, uv), 400, 400) == []
    layers = eye_layers(_mask(candide, AUV6=1.0), rest, tri, uv)
    _, screen = _owners(layers)
    lines = lash_overlays(screen, layers, 400, 400)
    assert len(lines) == 2
    left = load_eyes()[0]
    for (alpha, (rows, cols)), eye in zip(lines, load_eyes(), strict=True):
        assert alpha.max() == pytest.approx(0.9, abs=0.01)
        middle = screen[eye.upper[1], :2]
        assert alpha[int(middle[1]) - rows.start, int(middle[0]) - cols.start] > 0.8
    # A card in front of the left eye's outer half (and past its corner), owned by no
    # eye, wound both ways so that one of them faces the viewer.
    outer, middle = screen[left.outer], screen[left.upper[1]]
    a, b = middle[0], outer[0] + 20 * np.sign(outer[0] - middle[0])
    y = outer[1]
    card = np.array([[a, y - 30, 1e4], [a, y + 30, 1e4], [b, y + 30, 1e4], [b, y - 30, 1e4]])
    k = len(screen)
    quad = np.array([[k, k + 1, k + 2], [k, k + 2, k + 3]])
    covered = dataclasses.replace(
        layers, triangles=np.concatenate([layers.triangles, quad, quad[:, ::-1]]),
        triangle_eye=np.concatenate([layers.triangle_eye, [-1] * 4]))
    lines_hidden = lash_overlays(np.concatenate([screen, card]), covered, 400, 400)
    alpha, (rows, cols) = lines_hidden[0]
    xs = np.arange(cols.start, cols.stop) + 0.5
    behind = (xs > min(a, b) + 1) & (xs < max(a, b) - 1)
    assert alpha[:, behind].max() == 0 and alpha[:, ~behind].max() > 0.8
    np.testing.assert_array_equal(lines_hidden[1][0], lines[1][0])


# --- on a real photo, both renderers --------------------------------------------------

def _blinks(image: np.ndarray, path, landmarker_path) -> np.ndarray:
    from facemime.tracker import track

    Image.fromarray(image).save(path)
    tracked = track(path, landmarker=landmarker_path)
    names = list(tracked.blendshape_names)
    return np.array([tracked.blendshapes[0, names.index(k)]
                     for k in ("eyeBlinkLeft", "eyeBlinkRight")])


def test_shut_eyes_read_as_shut(audrey, candide, renderer, tmp_path, landmarker_path):
    """audrey.jpg with "Eyes closed" at 1.2, front view: MediaPipe's eyeBlink scores rise
    above 0.5 on both eyes (observed 0.63 and 0.56 on either renderer; the squashed eye
    openings drawn without the rest mask, 0.06 and 0.02). At rest they stay as low as the
    photo's own (0.01, 0.004)."""
    tri = candide.oriented_triangles()
    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    alpha = audrey.rest_alpha.copy()
    alpha[candide.action_unit_index("AUV6")] += 1.2
    shut = candide.deform(sigma=audrey.shape_units, alpha=alpha)
    settings = ViewSettings(size=512, renderer=renderer)
    photo = _blinks(np.asarray(audrey.image), tmp_path / "photo.png", landmarker_path)
    at_rest = _blinks(front_view(audrey, rest, tri, settings, rest=rest),
                      tmp_path / "rest.png", landmarker_path)
    closed = _blinks(front_view(audrey, shut, tri, settings, rest=rest),
                     tmp_path / "shut.png", landmarker_path)
    squashed = _blinks(front_view(audrey, shut, tri, settings), tmp_path / "old.png",
                       landmarker_path)
    assert (closed > 0.5).all(), closed
    assert (squashed < 0.2).all(), squashed
    assert (at_rest < photo + 0.05).all(), (at_rest, photo)


def test_views_at_rest_are_unchanged_by_the_layers(audrey, candide, renderer):
    """With the rest mask and no expression the front view is the one drawn without it,
    pixel for pixel, and the profile all but a few pixels: depths changed, and the upper
    lids' band is split by the lash strip's row, so its (not flat) surface is drawn by
    other triangles (measured: 26 to 29 pixels of 65,536, at most 7 grey levels). The
    mouth is drawn dark in both: with the rest mask, the synthetic one would show its
    cavity in the photo's thin gap between the lips (see tests/test_mouth.py); and the
    profile without its head (tests/test_head.py), which only the rest mask draws."""
    tri = candide.oriented_triangles()
    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    settings = ViewSettings(size=256, renderer=renderer, mouth="dark", head=False)
    np.testing.assert_array_equal(front_view(audrey, rest, tri, settings, rest=rest),
                                  front_view(audrey, rest, tri, settings))
    framing = profile_frame(rest, settings.yaw, settings.size)
    d = np.abs(profile_view(audrey, rest, tri, settings, framing, rest=rest).astype(int)
               - profile_view(audrey, rest, tri, settings, framing).astype(int))
    assert (d.max(axis=2) > 0).sum() < 60 and d.max() <= 12, (int((d.max(axis=2) > 0).sum()),
                                                              int(d.max()))
