"""The mouth's inside: a cavity closed at the back, teeth and a tongue, on both renderers."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import available_renderers, shared_file
from facemime.model.candide import model_to_image
from facemime.render import compose
from facemime.render.compose import ViewSettings, front_view, profile_frame, profile_view
from facemime.render.cpu import coverage_mask
from facemime.render.mouth import (
    ATLAS_SIZE,
    DARKEST,
    LOOP,
    atlas_regions,
    interior_light,
    mouth_atlas,
    mouth_interior,
    mouth_open,
    with_atlas,
)

_LUMA = np.array([0.299, 0.587, 0.114])


def _posed(candide, target, **units):
    alpha = target.rest_alpha.copy()
    for unit, value in units.items():
        alpha[candide.action_unit_index(unit)] += value
    return candide.deform(sigma=target.shape_units, alpha=alpha)


def _rest(candide, target):
    return candide.deform(sigma=target.shape_units, alpha=target.rest_alpha)


LAUGH = dict(AUV11=0.8, AUV0=0.5, FAP59=0.03, FAP60=0.03)


def _edges(triangles):
    e = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]],
                                triangles[:, [2, 0]]]), axis=1)
    keys, counts = np.unique(e, axis=0, return_counts=True)
    return keys, counts


def test_cavity_is_a_closed_bag(candide):
    """Every edge of the cavity is shared by exactly two of its triangles: closed at the
    back, and across the loop by the membrane, which faces into the head (a back face
    from in front)."""
    mouth = mouth_interior(candide.vertices, candide.vertices)
    cavity = mouth.triangles[(mouth.part[mouth.triangles] == 0).all(axis=1)]
    _, counts = _edges(cavity)
    assert (counts == 2).all()
    n = len(LOOP)
    membrane = cavity[(cavity == 3 * n + 1).any(axis=1)]  # around the loop's centre
    assert len(membrane) == n
    g = _open(candide)
    v = mouth_interior(g, candide.vertices).vertices
    a, b, c = (v[membrane[:, i]] for i in range(3))
    assert (np.cross(b - a, c - a)[:, 2] < 0).all()


def _open(candide):
    alpha = np.zeros(candide.n_action_units)
    alpha[candide.action_unit_index("AUV11")] = 0.8
    return candide.deform(alpha=alpha)


def test_cavity_faces_inwards_and_teeth_face_the_camera(candide, audrey):
    """On an open mouth, the cavity's normals point into the bag, the teeth's forward."""
    g = _posed(candide, audrey, **LAUGH)
    mouth = mouth_interior(g, _rest(candide, audrey))
    v, t = mouth.vertices, mouth.triangles
    a, b, c = (v[t[:, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    n = len(LOOP)
    cavity = (mouth.part[t] == 0).all(axis=1) & ((t < n).sum(axis=1) < 2)  # not the membrane
    inside = v[mouth.part == 0].mean(axis=0)
    towards = np.einsum("ij,ij->i", normal[cavity], inside - (a + b + c)[cavity] / 3)
    assert (towards > 0).mean() > 0.9
    teeth = np.isin(mouth.part[t[:, 0]], (1, 2))
    assert (normal[teeth, 2] > 0).all()


def test_mouth_is_affine_in_the_mask(candide, audrey):
    """v(a g1 + (1 - a) g2) = a v(g1) + (1 - a) v(g2): the same construction gives the glTF
    export's morph targets exactly."""
    rest = _rest(candide, audrey)
    g1, g2 = _posed(candide, audrey, **LAUGH), _posed(candide, audrey, AUV11=-0.1, FAP5=0.02)
    a = 0.3
    mix = mouth_interior(a * g1 + (1 - a) * g2, rest).vertices
    np.testing.assert_allclose(mix, a * mouth_interior(g1, rest).vertices
                               + (1 - a) * mouth_interior(g2, rest).vertices, atol=1e-12)


def test_lower_teeth_follow_the_jaw_and_upper_teeth_the_head(candide, audrey):
    rest = _rest(candide, audrey)
    still, opened = (mouth_interior(g, rest) for g in (rest, _posed(candide, audrey, AUV11=0.8)))
    shift = opened.vertices - still.vertices
    chin = _posed(candide, audrey, AUV11=0.8)[10] - rest[10]
    np.testing.assert_allclose(shift[still.part == 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(shift[np.isin(still.part, (2, 3))], np.broadcast_to(
        chin, shift[np.isin(still.part, (2, 3))].shape), atol=1e-12)


def test_interior_is_dark_through_a_slit_and_lit_when_open(candide, audrey):
    rest = _rest(candide, audrey)
    assert interior_light(rest, rest) < DARKEST + 0.05  # audrey's lips nearly touch
    assert interior_light(_posed(candide, audrey, **LAUGH), rest) == pytest.approx(1.0)
    assert mouth_open(rest, rest)  # her rest gap: 1.4% of the mouth's width
    shut = _posed(candide, audrey, FAP5=0.01, FAP4=0.01)
    assert not mouth_open(shut, rest)


def test_atlas_regions_and_placement():
    atlas = mouth_atlas()
    assert atlas.shape == (ATLAS_SIZE[1], ATLAS_SIZE[0], 3)
    luma = atlas @ _LUMA
    x0, y0, x1, y1 = atlas_regions()["cavity"]
    assert luma[y0:y1, x0:x1].max() < 80  # dark red to black
    cavity = luma[y0:y1, x0:x1].mean(axis=1)
    assert cavity[0] > 2 * cavity[-1]  # darker with depth
    for teeth in ("upper", "lower"):
        x0, y0, x1, y1 = atlas_regions()[teeth]
        assert np.percentile(luma[y0:y1, x0:x1], 90) > 200  # enamel
    image = np.full((50, 40, 3), 7.0)
    texture, to_pixels = with_atlas(image, 0.5)
    np.testing.assert_array_equal(texture[:50, :40], image)
    u = np.array([[0.0, 0.0], [1.0, 1.0]])
    px = u * to_pixels[0] + to_pixels[1]
    assert px[0, 1] > 50 and px[1, 0] == ATLAS_SIZE[0] and px[1, 1] == len(texture)
    np.testing.assert_allclose(texture[-ATLAS_SIZE[1]:, :ATLAS_SIZE[0]], atlas * 0.5, atol=1e-4)


def _opening(screen: np.ndarray, size: int) -> np.ndarray:
    """(size, size) bool: pixels inside the inner-lip loop's polygon."""
    loop = screen[list(LOOP)]
    centre = loop.mean(axis=0, keepdims=True)
    n = len(LOOP)
    tris = np.array([[n, i, (i + 1) % n] for i in range(n)])
    return coverage_mask(np.concatenate([loop, centre]), tris, size, size, cull_back=False)


def _front_opening(target, g, size):
    """(size, size) bool: the opening of mask ``g`` in a front view of ``target``."""
    h, w = target.image.shape[:2]
    f, ox, oy = compose.fit_into(w, h, size)
    screen = model_to_image(g, target.scale, target.rotation, target.translation) * f
    screen[:, :2] += [ox, oy]
    return _opening(screen, size)


def _profile_screen(g, rest, settings):
    from facemime.model.candide import rotation_matrix

    scale, centre = profile_frame(rest, settings.yaw, settings.size)
    p = g @ rotation_matrix(np.radians(settings.yaw), 0.0, 0.0).T
    s = settings.size
    return np.stack([(p[:, 0] - centre[0]) * scale + s / 2,
                     -(p[:, 1] - centre[1]) * scale + s / 2, p[:, 2] * scale], axis=1)


@pytest.mark.parametrize("yaw", [35.0, 70.0])
def test_no_background_through_an_open_mouth_in_profile(candide, audrey, renderer,
                                                        monkeypatch, yaw):
    """A laugh in profile on a green background: no green pixel inside the opening with
    the synthetic mouth; with the old dark fill the background shows through."""
    monkeypatch.setattr(compose, "BACKGROUND", (0, 255, 0))
    compose.plain.cache_clear()
    g, rest = _posed(candide, audrey, **LAUGH), _rest(candide, audrey)
    seen = {}
    for mode in ("synthetic", "dark"):
        settings = ViewSettings(size=384, yaw=yaw, renderer=renderer, mouth=mode)
        view = profile_view(audrey, g, candide.oriented_triangles(), settings,
                            profile_frame(rest, yaw, 384), rest=rest).astype(int)
        inside = _opening(_profile_screen(g, rest, settings), 384)
        green = (view[..., 1] > 200) & (view[..., 0] < 60) & (view[..., 2] < 60)
        seen[mode] = int((green & inside).sum())
    compose.plain.cache_clear()
    assert seen["synthetic"] == 0
    assert seen["dark"] > 20, seen


def test_open_mouth_shows_teeth_in_front(candide, audrey, renderer):
    """Front view of a laugh: a bright band (teeth) inside the opening, in its upper half,
    and dark cavity below it; the dark fill has no bright pixel there."""
    g, rest = _posed(candide, audrey, **LAUGH), _rest(candide, audrey)
    size = 512
    inside = _front_opening(audrey, g, size)
    bright = {}
    for mode in ("synthetic", "dark"):
        view = front_view(audrey, g, candide.oriented_triangles(),
                          ViewSettings(size=size, renderer=renderer, mouth=mode), rest=rest)
        luma = view.astype(float) @ _LUMA
        bright[mode] = float((luma[inside] > 170).mean())
        dark = float((luma[inside] < 60).mean())
    assert bright["synthetic"] > 0.15, bright
    assert bright["dark"] < 0.01, bright
    assert dark < 0.99


def test_closed_mouth_hides_the_inside(candide, audrey, renderer):
    """Lips pressed together (the rest mask with its gap closed): the synthetic mouth's
    views are the dark fill's, front and profile (drawn, the cavity showed in the
    cracks the lips leave: 19 and 14 pixels of 65,536; a laugh changes 483 and 361)."""
    rest = _rest(candide, audrey)
    w = abs(rest[88, 0] - rest[89, 0])
    gap = np.mean([rest[a, 1] - rest[b, 1] for a, b in ((81, 83), (87, 40), (82, 84))])
    closed = _posed(candide, audrey, FAP5=gap / 2 + 0.005 * w, FAP4=gap / 2 + 0.005 * w)
    tri = candide.oriented_triangles()
    for view in ("front", "profile"):
        images = []
        for mode in ("synthetic", "dark"):
            s = ViewSettings(size=256, renderer=renderer, mouth=mode)
            images.append((front_view(audrey, closed, tri, s, rest=rest) if view == "front"
                           else profile_view(audrey, closed, tri, s,
                                             profile_frame(rest, s.yaw, 256), rest=rest)
                           ).astype(int))
        d = np.abs(images[0] - images[1]).max(axis=2)
        assert (d > 8).sum() == 0, (view, int((d > 8).sum()))


def _green_inside(monkeypatch):
    """Paint the mouth's atlas pure green (and light it fully), so that a view shows
    where its inside is drawn."""
    real = compose.with_atlas

    def green(texture, tone=1.0):
        out, to_pixels = real(texture, tone)
        out = np.array(out, copy=True)
        out[np.asarray(texture).shape[0]:] = (0.0, 255.0, 0.0)
        return out, to_pixels

    monkeypatch.setattr(compose, "with_atlas", green)
    monkeypatch.setattr(compose, "interior_light", lambda g, rest: 1.0, raising=False)
    compose._with_mouth.cache_clear()


def _closed_on_an_open_photo(candide, audrey):
    """A photo fitted with its mouth open (jaw drop 0.6 at rest), its lips nearly closed
    by the driver (the contacts take its jaw back): target, rest mask, mask."""
    import dataclasses

    alpha = audrey.rest_alpha.copy()
    alpha[candide.action_unit_index("AUV11")] += 0.6
    target = dataclasses.replace(audrey, rest_alpha=alpha)
    return target, _rest(candide, target), _posed(candide, target, AUV11=-0.5)


def _green(view: np.ndarray) -> np.ndarray:
    view = view.astype(int)
    return (view[..., 1] > view[..., 0] + 60) & (view[..., 1] > view[..., 2] + 60)


@pytest.mark.parametrize("yaw", [0.0, 25.0])
def test_the_inside_shows_only_through_the_opening(candide, audrey, renderer,
                                                   monkeypatch, yaw):
    """The inside, wider and taller than the opening, lies in front of the lower lip and
    chin of a fit like :func:`_closed_on_an_open_photo`'s, the head turned; it is drawn
    in the opening only (clipped to the projected inner-lip loop,
    :data:`facemime.render.cpu.Clip`). Unclipped, it covered 580-780 pixels of skin
    outside the opening: teeth over the lower lip, dark wedges over the chin."""
    from scipy.ndimage import binary_dilation

    _green_inside(monkeypatch)
    target, rest, g = _closed_on_an_open_photo(candide, audrey)
    assert mouth_open(g, rest)
    rotation = np.asarray(target.rotation, dtype=np.float64) + [0.0, yaw, 0.0]
    size = 512
    view = front_view(target, g, candide.oriented_triangles(),
                      ViewSettings(size=size, renderer=renderer),
                      pose=(target.scale, rotation, target.translation), rest=rest)
    compose._with_mouth.cache_clear()
    h, w = target.image.shape[:2]
    f, ox, oy = compose.fit_into(w, h, size)
    screen = model_to_image(g, target.scale, rotation, target.translation) * f
    screen[:, :2] += [ox, oy]
    opening = binary_dilation(_opening(screen, size), iterations=2)
    green = _green(view)
    assert (green & opening).sum() > 50  # drawn where it belongs
    assert (green & ~opening).sum() == 0


def test_the_inside_stays_within_the_profile(candide, audrey, renderer, monkeypatch):
    """The same fit in profile: the cavity, which juts out in front of its chin below the
    lips, is not drawn there (unclipped, a dark wedge of 80-110 pixels on the background)."""
    from scipy.ndimage import binary_dilation

    _green_inside(monkeypatch)
    target, rest, g = _closed_on_an_open_photo(candide, audrey)
    settings = ViewSettings(size=384, renderer=renderer, light=False)
    view = profile_view(target, g, candide.oriented_triangles(), settings,
                        profile_frame(rest, settings.yaw, 384), rest=rest)
    compose._with_mouth.cache_clear()
    opening = binary_dilation(_opening(_profile_screen(g, rest, settings), 384), iterations=2)
    screen = _profile_screen(g, rest, settings)
    below = np.arange(384)[:, None] > screen[8, 1]  # CANDIDE-3 vertex 8: the lower lip's foot
    green = _green(view)
    assert (green & ~opening & below).sum() == 0
    assert (green & ~opening).sum() == 0  # nor anywhere else outside the opening


def test_gl_matches_cpu_on_an_open_mouth(candide, audrey):
    if "gl" not in available_renderers():
        pytest.skip("no OpenGL context here; .ci/run installs Mesa's EGL")
    g, rest = _posed(candide, audrey, **LAUGH), _rest(candide, audrey)
    tri = candide.oriented_triangles()
    views = {}
    for name in ("cpu", "gl"):
        s = ViewSettings(size=320, renderer=name)
        views[name] = (front_view(audrey, g, tri, s, rest=rest).astype(int),
                       profile_view(audrey, g, tri, s, profile_frame(rest, s.yaw, 320),
                                    rest=rest).astype(int))
    for cpu_view, gl_view in zip(views["cpu"], views["gl"], strict=True):
        d = np.abs(cpu_view - gl_view)
        assert d.mean() < 0.5 and np.percentile(d, 99) <= 2


def test_unknown_mouth_mode_is_refused():
    with pytest.raises(ValueError, match="mouth must be one of"):
        ViewSettings(mouth="teeth")


def test_driver_mode_draws_the_drivers_own_mouth(candide, audrey, renderer):
    """--mouth driver: a driver frame whose mouth's inside is pure blue, warped into the
    target's opening (colour-matched: the driver's lips are the target's colour here, so
    the gain is 1): blue fills the opening's middle; the synthetic mode shows none."""
    from facemime.render.mouth import lip_colour

    g, rest = _posed(candide, audrey, **LAUGH), _rest(candide, audrey)
    frame = np.zeros((200, 300, 3), np.uint8)
    frame[:] = np.round(lip_colour(audrey.image, audrey.uv[list(LOOP)])).astype(np.uint8)
    frame[84:116, 104:196] = (0, 0, 255)  # inside the loop, clear of the lips sampled
    t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    loop = np.column_stack([150 + 50 * np.cos(t), 100 - 20 * np.sin(t)])
    size = 512
    inside = _front_opening(audrey, g, size)
    blue = {}
    for mode in ("driver", "synthetic"):
        view = front_view(audrey, g, candide.oriented_triangles(),
                          ViewSettings(size=size, renderer=renderer, mouth=mode), rest=rest,
                          driver=(frame, loop)).astype(int)
        is_blue = (view[..., 2] > 180) & (view[..., 0] < 60) & (view[..., 1] < 60)
        blue[mode] = float(is_blue[inside].mean())
    assert blue["driver"] > 0.25, blue
    assert blue["synthetic"] == 0.0


def test_driver_mode_needs_the_drivers_frames(candide, tmp_path, capsys):
    from facemime.cli import main
    from test_export import make_performance

    perf = tmp_path / "p.json"
    make_performance(candide).save(perf)  # its source video does not exist
    code = main(["animate", str(perf), "--mouth", "driver", "--no-driver", "--target",
                 str(shared_file("data", "images", "audrey.jpg")), "-o",
                 str(tmp_path / "a.mp4"), "-q"])
    assert code == 2
    assert "--mouth driver needs the driver's frames" in capsys.readouterr().err
