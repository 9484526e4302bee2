"""Eyelids that close: the eye table, the layered mesh, and closed eyes MediaPipe reads as
closed, on both renderers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from PIL import Image

from conftest import shared_file
from facemime.model.candide import model_to_image
from facemime.render.compose import (
    ViewSettings,
    front_view,
    profile_frame,
    profile_view,
)
from facemime.render.cpu import rasterize, sample_bilinear
from facemime.render.eyes import (
    LASH_HALF_WIDTH,
    LASH_STRIP,
    LOWER_DROP,
    PATCH,
    PATCH_CREASE,
    PATCH_EYE,
    PATCH_GAP,
    SKIN_CLEAR,
    TEXTURE_EASE,
    aperture,
    band_uv,
    closure,
    eye_layers,
    eyeball_triangles,
    lash_overlays,
    lid_atlas,
    lid_edges,
    lid_height,
    load_eyes,
    lower_uv,
    patch_frames,
    push_behind,
    shut_lids,
)
from media import target_meshes


def _mask(candide, **units: float) -> np.ndarray:
    alpha = np.zeros(candide.n_action_units)
    for unit, value in units.items():
        alpha[candide.action_unit_index(unit)] = value
    return candide.deform(alpha=alpha)


def _front_screen(vertices: np.ndarray, size: int = 400) -> np.ndarray:
    """The mask seen from the front, the eyes around the middle of a size x size image."""
    return model_to_image(vertices, size * 0.9, np.zeros(3), [size / 2, size * 0.55])


def test_eye_table_matches_the_model(candide):
    """The eyes of data/candide_vertices.toml: the eyeball quads sit at z = -0.03 behind
    the margins; each column's lower margin, upper margin and crease lie one over the
    other, in that order, as do the lower margin and the row below it; the right eye
    mirrors the left."""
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


def _photo_uv(candide, seed=20240611):
    rng = np.random.default_rng(seed)
    return candide.vertices[:, :2] * [200, -200] + [300, 300] + rng.normal(0, 0.5, (113, 2))


def test_lower_lid_and_crease_slide_in_the_photo(candide):
    """At c = 0 nothing moves; at c = 1 the crease takes the skin t bands above it and the
    lower margin tucks LOWER_DROP of the way under; each eye by its own closure, eased
    (k = c ** TEXTURE_EASE)."""
    uv = _photo_uv(candide)
    np.testing.assert_array_equal(lower_uv(uv, [0.0, 0.0], [2.0, 1.5]), uv)
    moved = lower_uv(uv, [1.0, 0.0], [2.0, 1.5])
    left, right = load_eyes()
    band = uv[list(left.crease)] - uv[list(left.upper)]
    np.testing.assert_allclose(moved[list(left.crease)], uv[list(left.crease)] + 2.0 * band)
    np.testing.assert_allclose(moved[list(left.lower)], uv[list(left.lower)] + LOWER_DROP * (
        uv[list(left.below)] - uv[list(left.lower)]))
    untouched = np.setdiff1d(np.arange(113), left.crease + left.lower)
    np.testing.assert_array_equal(moved[untouched], uv[untouched])
    k = 0.25 ** TEXTURE_EASE
    part = lower_uv(uv, [0.25, 0.0], [2.0, 1.5])
    np.testing.assert_allclose(part[list(left.crease)], uv[list(left.crease)] + 2 * k * band)


def test_patch_frames_are_upright_similarities(candide):
    """Each eye's patch is the photo rotated level, scaled and shifted, not mirrored: the
    corners level, PATCH_EYE of the side apart and centred, the crease's middle at
    PATCH_CREASE of the side; a rolled photo gives the same patch places."""
    uv = _photo_uv(candide)
    theta = np.radians(25)
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    rolled = (uv - 300) @ rot.T * 1.7 + [500, 400]
    for points in (uv, rolled):
        frames = patch_frames(points)
        for e, eye in enumerate(load_eyes()):
            a = frames[e, :, :2]
            assert np.linalg.det(a) > 0
            np.testing.assert_allclose(a @ a.T, np.eye(2) * (a @ a.T)[0, 0], atol=1e-9)
            p = points[[eye.outer, eye.inner]] @ a.T + frames[e, :, 2]
            assert p[0, 1] == pytest.approx(p[1, 1], abs=1e-9)
            assert abs(p[0, 0] - p[1, 0]) == pytest.approx(PATCH_EYE * PATCH)
            assert p[:, 0].mean() == pytest.approx(PATCH / 2)
            crease = points[list(eye.crease)] @ a.T + frames[e, :, 2]
            assert crease[:, 1].mean() == pytest.approx(PATCH_CREASE * PATCH)
            assert (crease[:, 1] < p[0, 1]).all()  # above the corners: y down, upright
    np.testing.assert_allclose(band_uv(uv, [0.7, 0.3], 2.0).strip,
                               band_uv(rolled, [0.7, 0.3], 2.0).strip, atol=1e-6)


def test_lid_atlas_holds_the_photo_and_skin_without_streaks(candide):
    """Below the seam (the skin start over the crease) a patch is the photo, resampled;
    above it the made skin, whose colour varies smoothly across the eye however striped
    the photo is there, and which meets the photo's colour at the seam."""
    uv = _photo_uv(candide)
    yy, xx = np.mgrid[0:600, 0:600]
    image = np.stack([120 + 100 * (xx % 6 < 3), 90 + 0 * xx, 60 + yy % 40], -1).astype(np.uint8)
    atlas = lid_atlas(image, uv, 1.0)
    assert atlas.shape == (PATCH, 2 * PATCH + PATCH_GAP, 3)
    frames = patch_frames(uv)
    for e in range(2):
        patch = atlas[:, e * (PATCH + PATCH_GAP):e * (PATCH + PATCH_GAP) + PATCH]
        below = np.array([[PATCH // 2 + 0.5, PATCH - 3.5],
                          [PATCH // 3 + 0.5, PATCH * 4 // 5 + 0.5]])
        a = frames[e]
        photo = sample_bilinear(image, (below - a[:, 2]) @ np.linalg.inv(a[:, :2]).T)
        for (x, y), want in zip(below, photo, strict=True):
            np.testing.assert_allclose(patch[int(y), int(x)], want, atol=0.5)
        top = patch[2:8, int(PATCH * 0.25):int(PATCH * 0.75), 0]  # high in the made skin
        assert np.abs(np.diff(top, axis=1)).max() < 3.0  # the photo's stripes: 100 apart
        assert 120 < top.mean() < 220  # between the stripes' two reds


def test_lid_band_slides_into_the_made_skin(candide):
    """band_uv: at c = 0 every band vertex at its rest place in its patch; at c = 1 the
    crease and corners at the skin start, the strip's row the lid's height above it (into
    the made skin), the margin where it was; the right eye in the second patch."""
    uv = _photo_uv(candide)
    frames = patch_frames(uv)
    height = lid_height(uv, frames)
    still, shut = band_uv(uv, [0.0, 0.0], 2.0), band_uv(uv, [1.0, 1.0], 2.0)
    for e, eye in enumerate(load_eyes()):
        shift = [e * (PATCH + PATCH_GAP), 0]
        place = uv[list(eye.crease)] @ frames[e, :, :2].T + frames[e, :, 2] + shift
        np.testing.assert_allclose(still.crease[e], place)
        band = uv[list(eye.crease)] - uv[list(eye.upper)]
        start = (uv[list(eye.crease)] + 2.0 * band) @ frames[e, :, :2].T + frames[e, :, 2] + shift
        np.testing.assert_allclose(shut.crease[e], start)
        np.testing.assert_allclose(shut.strip[e], start - [0, SKIN_CLEAR + height[e]])
        np.testing.assert_allclose(shut.margin[e], still.margin[e])
        assert (height[e] > 0) and (still.strip[e][:, 1] < still.margin[e][:, 1]).all()


def test_layered_mesh_counts_indices_and_depth(candide):
    """The combined mesh: the mask's vertices, then the eyeball copies at rest, the upper
    lids' corners and creases and the lash strips' rows; the mask's triangles (the eye
    openings on the copies, the lids' bands on the rows) and six more a strip; at rest
    the same surface as the mask's, all of it textured from the photo; shut, the bands'
    vertices (and only those) in the lid atlas; the eyeball pushed behind every lid
    triangle of its eye."""
    tri = candide.oriented_triangles()
    rest = candide.vertices
    uv = rest[:, :2] * [200, -200] + [300, 300]
    g = _mask(candide, AUV6=1.2, AUV11=0.4)
    layers = eye_layers(g, rest, tri, uv)
    ball = eyeball_triangles(tri)
    ball_vertices = np.unique(tri[ball])
    n = candide.n_vertices
    assert layers.n_mask == n and len(layers.source) == len(ball_vertices) + 4 + 6 + 6
    assert layers.triangles.shape == (len(tri) + 12, 3)
    assert layers.triangles.max() < len(layers.vertices)
    np.testing.assert_array_equal(layers.vertices[:n], shut_lids(g))
    np.testing.assert_array_equal(layers.source[layers.eyeball], ball_vertices)
    np.testing.assert_array_equal(layers.vertices[n:][layers.eyeball], rest[ball_vertices])
    np.testing.assert_array_equal(layers.uv[n:][layers.eyeball], uv[ball_vertices])
    # The eye openings use only copies; nothing else uses them; the eyeball vertices of
    # the mask are left unused.
    is_ball = np.concatenate([np.zeros(n, bool), layers.eyeball])
    on_copies = is_ball[layers.triangles].all(axis=1)
    assert not (is_ball[layers.triangles].any(axis=1) & ~on_copies).any()
    np.testing.assert_array_equal(layers.source[layers.triangles[on_copies] - n],
                                  tri[ball])
    eyeball = [v for eye in load_eyes() for v in eye.eyeball]
    assert not np.isin(layers.triangles, eyeball).any()
    np.testing.assert_allclose(layers.closure, [1, 1])
    band = {v for eye in load_eyes() for v in (eye.outer, eye.inner, *eye.upper, *eye.crease)}
    atlas = np.flatnonzero(layers.in_atlas)
    assert len(atlas) == 2 * (2 + 3 + 3 + 3)
    sources = np.concatenate([np.arange(n), layers.source])[atlas]
    assert set(sources.tolist()) == band and not layers.in_atlas[n:][layers.eyeball].any()
    # The triangles textured from the atlas use no vertex textured from the photo.
    mixed = layers.in_atlas[layers.triangles]
    assert (mixed.all(axis=1) | ~mixed.any(axis=1)).all()
    # At rest: the triangles away from the lids' bands are the mask's, point for point
    # and texel for texel; the strips' rows lie on their columns, LASH_STRIP of the way
    # to the crease, in place and in texture; the bands and strips cover what the bands
    # covered.
    still = eye_layers(rest, rest, tri, uv)
    assert not still.in_atlas.any()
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
        ball = np.concatenate([np.zeros(layers.n_mask, bool), layers.eyeball])
        on_copies = ball[layers.triangles].all(axis=1)
        seen.append(int(on_copies[owner[owner >= 0]].sum()))
    assert seen[0] > 1000 and 0.25 * seen[0] < seen[1] < 0.75 * seen[0]
    assert seen[2] == 0


def test_lash_line_only_where_the_eye_is_nearest(candide):
    """The lash line of a shut eye runs along its margin, hanging below it (its upper
    edge on the margin); at rest there is none; where a surface in front hides the eye,
    none is drawn there."""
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
        w = LASH_HALF_WIDTH * np.ptp(screen[[eye.outer, eye.inner], 0])
        x = int(middle[0]) - cols.start
        y = middle[1] - rows.start
        assert alpha[int(y + w), x] > 0.8  # its middle, a half-width below the margin
        assert alpha[int(y - w), x] == 0  # nothing on the lid above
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


def test_lid_edges_soften_the_band_where_it_meets_the_face(candide):
    """A shut lid's band meets the face in a soft edge: on a view where the band is one
    colour and all else another, the blend is strongest on the band's top edge (the
    step there falls by half or more), fades to nothing within three edge widths of it,
    leaves the lid's lower edge (the lash line's place) and the rows below it alone, and
    there is none at rest."""
    from facemime.render.cpu import box_blur

    tri = candide.oriented_triangles()
    rest = candide.vertices
    uv = rest[:, :2] * [200, -200] + [300, 300]
    at_rest = eye_layers(rest, rest, tri, uv)
    assert lid_edges(np.zeros((400, 400, 3), np.uint8), _owners(at_rest)[1], at_rest) == []
    layers = eye_layers(_mask(candide, AUV6=1.0), rest, tri, uv)
    owner, screen = _owners(layers)
    band = layers.in_atlas[layers.triangles].all(axis=1)
    on_band = (owner >= 0) & band[np.maximum(owner, 0)]
    view = np.where(on_band[..., None], 200, 60).astype(np.uint8) * np.ones(3, np.uint8)
    edges = lid_edges(view, screen, layers)
    assert len(edges) == 2
    for (alpha, blurred, (rows, cols)), e in zip(edges, (0, 1), strict=True):
        mine = on_band[rows, cols] & (layers.triangle_eye[np.maximum(owner[rows, cols], 0)] == e)
        columns = np.flatnonzero(mine.any(axis=0))
        top = mine.argmax(axis=0)[columns]
        bottom = mine.shape[0] - 1 - mine[::-1].argmax(axis=0)[columns]
        # the step across the top edge: the pixels just outside and just inside
        mixed = view[rows, cols].astype(float) * (1 - alpha[..., None]) + blurred * alpha[..., None]
        inside, outside = mixed[top, columns, 0], mixed[np.maximum(top - 1, 0), columns, 0]
        middle = slice(len(columns) // 4, 3 * len(columns) // 4)
        assert np.median((inside - outside)[middle]) < 0.5 * 140
        assert alpha.max() <= 1.0 and alpha[top[middle], columns[middle]].min() > 0.5
        assert np.all(alpha[bottom[middle] + 1, columns[middle]] == 0)  # below the lid
        eye = load_eyes()[e]
        r = max(1, round(0.04 * float(np.linalg.norm(screen[eye.outer] - screen[eye.inner]))))
        np.testing.assert_allclose(blurred[..., 1], box_blur(view[rows, cols, 1].astype(float),
                                                             r), atol=1e-3)
    far = np.ones(on_band.shape, bool)
    for alpha, _, (rows, cols) in edges:
        far[rows, cols] &= alpha == 0
    assert far[on_band].sum() > 0 and far.mean() > 0.9


# --- on a real photo, both renderers --------------------------------------------------

def _blinks(image: np.ndarray, path, landmarker_path) -> np.ndarray:
    from facemime.tracking.tracker import track

    Image.fromarray(image).save(path)
    tracked = track(path, landmarker=landmarker_path)
    names = list(tracked.blendshape_names)
    return np.array([tracked.blendshapes[0, names.index(k)]
                     for k in ("eyeBlinkLeft", "eyeBlinkRight")])


def test_shut_eyes_read_as_shut(audrey, candide, renderer, tmp_path, landmarker_path):
    """audrey.jpg with "Eyes closed" at 1.2, front view: MediaPipe's eyeBlink scores rise
    above 0.5 on both eyes (observed 0.63 and 0.52 on the CPU renderer, 0.64 and 0.54 on
    GL, with the lid atlas; 0.63 and 0.56 before it; the squashed eye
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


def _seen_closure(images, tmp_path, landmarker_path) -> np.ndarray:
    """MediaPipe's closure of each image's eyes (mean of both), relative to the first."""
    from facemime.judge import eye_aperture
    from facemime.tracking.tracker import track

    apertures = []
    for i, image in enumerate(images):
        Image.fromarray(image).save(tmp_path / f"{i}.png")
        points = track(tmp_path / f"{i}.png", landmarker=landmarker_path).landmarks[:1, :, :2]
        apertures.append(np.mean([eye_aperture(points, e)[0] for e in ("left", "right")]))
    return 1.0 - np.array(apertures[1:]) / apertures[0]


def test_hooded_eyes_read_as_shut(candide, renderer, tmp_path, landmarker_path):
    """SeanConnery.jpg, whose photo shows almost no lid between lashes and brow: shut on
    the mask (closure 1), MediaPipe sees its eyes 0.7 closed or more (observed 0.74 on
    the CPU renderer, 0.79 with the lids' edges drawn hard, before :func:`lid_edges`,
    and 0.86 when this test was written; with the photo's own few rows of lid skin stretched
    over them, as before the lid atlas, 0.63)."""
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", "SeanConnery.jpg"), candide,
                               landmarker=landmarker_path)
    tri = candide.oriented_triangles()
    rest, shut = target_meshes(target, candide, "AUV6", 1.3)
    assert closure(shut_lids(shut), rest).min() == pytest.approx(1.0)
    settings = ViewSettings(size=512, renderer=renderer)
    views = [front_view(target, g, tri, settings, rest=rest) for g in (rest, shut)]
    assert _seen_closure(views, tmp_path, landmarker_path)[0] >= 0.7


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
