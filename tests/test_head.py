"""A head behind the mask in turned views: a closed skull and a neck, coloured from the photo."""

from __future__ import annotations

import numpy as np
import pytest

from facemime.render import compose
from facemime.render.compose import ViewSettings, front_view, profile_frame, profile_view
from facemime.render.head import (
    EAR_COLUMNS,
    EAR_RINGS,
    EAR_TINT,
    HAIRLINE,
    NECK,
    RINGS,
    SKULL,
    border_loop,
    ear_shading,
    head_band,
    head_colours,
    head_mesh,
)


def _edges(triangles):
    e = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]],
                                triangles[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)


def test_border_is_the_masks_outer_edge(candide):
    border = border_loop(candide.oriented_triangles())
    assert len(border) == 16
    v = candide.vertices[list(border)]
    assert v[:, 1].max() > 1.0 and v[:, 1].min() < -0.8  # forehead to chin
    assert 10 in border  # the chin


def test_skull_closes_the_mask(candide):
    """Mask and skull together: every edge in two triangles (but the mouth's and eyes'
    openings and the neck's open ends): no border is left to see through; the skull
    faces outwards, and its first ring is the animated border itself."""
    tri = candide.oriented_triangles()
    g = candide.deform()
    head = head_mesh(g, g, tri)
    border = list(border_loop(tri))
    m = len(border)
    np.testing.assert_array_equal(head.vertices[:m], g[border])
    # Weld the first ring onto the mask's border, each ring's repeated last column onto
    # its first, and the back ring (a point) into one vertex.
    n, rows = len(g), len(RINGS)
    index = n + np.arange(len(head.vertices))
    index[:m] = border
    for j in range(rows):
        index[j * (m + 1) + m] = index[j * (m + 1)]
    pole = (rows - 1) * (m + 1)
    index[pole:pole + m + 1] = index[pole]
    skull = head.triangles[(head.triangles < rows * (m + 1)).all(axis=1)]
    welded = np.concatenate([tri, index[skull]])
    points = np.concatenate([g, head.vertices])
    keys, counts = _edges(welded)
    assert (counts <= 2).all()
    open_edges = keys[counts == 1]
    inner = {88, 81, 87, 82, 89, 84, 40, 83}  # the mouth; the eyes have no hole
    assert all(a in inner and b in inner for a, b in open_edges), open_edges
    a, b, c = (points[welded[len(tri):, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    centre = np.array([0.0, 0.25, -0.55])
    assert (np.einsum("ij,ij->i", normal, (a + b + c) / 3 - centre) > 0).mean() > 0.97


def test_head_follows_the_jaw_and_stays_behind_the_face(candide):
    tri = candide.oriented_triangles()
    rest = candide.deform()
    alpha = np.zeros(candide.n_action_units)
    alpha[candide.action_unit_index("AUV11")] = 0.8
    head = head_mesh(candide.deform(alpha=alpha), rest, tri)
    still = head_mesh(rest, rest, tri)
    m = len(border_loop(tri))
    moved = np.linalg.norm(head.vertices - still.vertices, axis=1)
    assert moved[:m].max() > 0.05  # the jaw line moves with the mask
    np.testing.assert_allclose(moved[m + 1:], 0.0, atol=1e-12)  # the skull does not
    assert head.vertices[:, 2].max() <= rest[:, 2].max()  # nothing in front of the nose


def test_colours_come_from_the_photo(candide, audrey):
    """audrey.jpg: dark hair over the skull (not the white backdrop, not skin), her own
    skin at the edge; the band holds one texel a vertex."""
    tri = candide.oriented_triangles()
    colours = head_colours(audrey.image, audrey.uv, tri)
    luma = np.array([0.299, 0.587, 0.114])
    assert colours.hair @ luma < 80 < colours.skin @ luma
    assert colours.skull[-1].mean(axis=0) @ luma < 90  # the back of the head: hair
    band = head_band(colours)
    assert band.shape[:2] == (len(RINGS) + len(NECK[2]) + 2 * len(EAR_RINGS),
                              colours.skull.shape[1])


def test_the_head_under_the_ears_is_skin(candide, audrey):
    """audrey.jpg: the skull's columns from the jaw's angle down (their paths back pass
    under the ear, the jaw and the throat) keep her skin's hue and light until behind
    the neck; the hair is over the top, from the ears up and at the back of the head.
    Before the hairline (:data:`HAIRLINE`) the columns at the jaw's angle took two
    thirds of the hair's colour there: a dark band over the neck in profile. The neck
    runs from the skin in the jaw's shadow through the skin to the clothes below."""
    from facemime.render.head import _chroma

    tri = candide.oriented_triangles()
    colours = head_colours(audrey.image, audrey.uv, tri)
    luma = np.array([0.299, 0.587, 0.114])
    border = list(border_loop(tri))
    out = audrey.uv[border] - audrey.uv.mean(axis=0)
    up = -out[:, 1] / np.linalg.norm(out, axis=1)
    below = up < HAIRLINE[0]
    above = up > HAIRLINE[1]
    assert below.sum() >= 5 and above.sum() >= 5
    hair = colours.hair @ luma
    under = colours.skull[2:RINGS.index(0.7) + 1, :-1][:, below]  # the rings behind the jaw
    assert (under @ luma > hair + 60).all(), under @ luma
    assert (np.linalg.norm(_chroma(under.reshape(-1, 3)) - _chroma(colours.skin[None]),
                           axis=1) < 0.06).all()
    over = colours.skull[RINGS.index(0.45):, :-1][:, above]
    assert (np.abs(over @ luma - hair) < 15).all(), over @ luma
    assert np.allclose(colours.skull[-1], colours.hair)  # the back of the head
    top, middle, foot = colours.neck[:, 0] @ luma
    assert top < middle and foot < 40  # the jaw's shadow; the black turtleneck


def test_bald_head_takes_the_skin(candide, landmarker_path):
    from conftest import shared_file
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", "SeanConnery.jpg"), candide,
                               landmarker=landmarker_path)
    colours = head_colours(target.image, target.uv, candide.oriented_triangles())
    assert np.linalg.norm(colours.hair - 0.95 * colours.skin) < 30


@pytest.mark.parametrize(("photo", "bound"), [("obama4_crop.jpg", 45.0),
                                             ("SeanConnery.jpg", 30.0),
                                             ("openface_sample2.jpg", 40.0)])
def test_first_ring_takes_the_faces_edge(candide, landmarker_path, photo, bound):
    """Where the mask's border lies on the background or off the photo (obama4_crop.jpg
    is cut at the forehead), the head's first ring takes the skin nearest inside the
    border, not the face's median colour: its median RGB distance to the photo a tenth
    of the way in from the border (what the mask shows there) is below the bound
    (measured 37.8, 17.2 and 26.1; 62.8, 42.8 and 66.1 with the median skin)."""
    from conftest import shared_file
    from facemime.render.head import _colours_at, border_loop
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", photo), candide,
                               landmarker=landmarker_path)
    tri = candide.oriented_triangles()
    colours = head_colours(target.image, target.uv, tri)
    edge = target.uv[list(border_loop(tri))]
    inner = edge + 0.1 * (target.uv.mean(axis=0) - edge)
    h, w = target.image.shape[:2]
    inside = ((inner >= 0) & (inner <= [w - 1, h - 1])).all(axis=1)
    shown = _colours_at(target.image, inner)
    distance = np.linalg.norm(colours.skull[0, :-1] - shown, axis=1)[inside]
    assert inside.sum() >= 8 and np.median(distance) < bound, np.median(distance)


def test_profile_shows_a_head(candide, audrey, renderer, monkeypatch):
    """On a green background, turned 70 degrees: with the head, the silhouette is larger
    behind the face (the skull), above (the crown) and below (the neck); the front view
    does not change."""
    monkeypatch.setattr(compose, "BACKGROUND", (0, 255, 0))
    compose.plain.cache_clear()
    tri = candide.oriented_triangles()
    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    covered = {}
    for head in (False, True):
        s = ViewSettings(size=256, renderer=renderer, head=head)
        framing = profile_frame(rest, 70, 256)
        view = profile_view(audrey, rest, tri, s, framing, rest=rest).astype(int)
        covered[head] = ~((view[..., 1] > 200) & (view[..., 0] < 60) & (view[..., 2] < 60))
    compose.plain.cache_clear()
    assert covered[True].sum() > 1.6 * covered[False].sum()
    ys, xs = np.nonzero(covered[True])
    y0, x0 = np.nonzero(covered[False])
    assert xs.min() < x0.min() - 20  # the back of the head, behind (left of) the face
    assert ys.max() >= y0.max()  # the neck
    s = ViewSettings(size=256, renderer=renderer)
    np.testing.assert_array_equal(front_view(audrey, rest, tri, s, rest=rest),
                                  front_view(audrey, rest, tri,
                                             ViewSettings(size=256, renderer=renderer,
                                                          head=False), rest=rest))


def test_framing_holds_the_head(candide):
    tri = candide.oriented_triangles()
    g = candide.deform()
    bare, whole = profile_frame(g, 70, 512), profile_frame(g, 70, 512, triangles=tri)
    assert whole[0] < bare[0]  # a smaller scale: the head fits
    assert whole[0] > 0.5 * bare[0]


@pytest.mark.parametrize("yaw", [40.0, -70.0])
def test_other_turns_draw_a_head(candide, audrey, yaw):
    """Turned the other way, or less: the head still covers more of the view than the
    bare mask does in the same framing."""
    tri = candide.oriented_triangles()
    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    framing = profile_frame(rest, yaw, 200, triangles=tri)
    covered = []
    for head in (False, True):
        view = profile_view(audrey, rest, tri, ViewSettings(size=200, yaw=yaw, head=head),
                            framing, rest=rest)
        covered.append(int((np.abs(view.astype(int) - compose.BACKGROUND).sum(axis=2)
                            > 12).sum()))
    assert covered[1] > 1.3 * covered[0], covered


def test_ears_stand_on_the_sides_of_the_skull(candide):
    """Each ear lies on its own side of the skull, behind the mask's border, between the
    nose's and the brows' height; it stands off the skull (never inside it), most at its
    back, and faces outwards."""
    tri = candide.oriented_triangles()
    g = candide.deform()
    head = head_mesh(g, g, tri)
    size = len(EAR_RINGS) * (EAR_COLUMNS + 1)
    ears = head.vertices[-2 * size:].reshape(2, len(EAR_RINGS), EAR_COLUMNS + 1, 3)
    border = g[list(border_loop(tri))]
    k = np.array([np.ptp(border[:, 0]) / 1.22, np.ptp(border[:, 1]) / 1.91,
                  np.ptp(border[:, 0]) / 1.22])
    centre, radii = np.array(SKULL[0]) * k, np.array(SKULL[1]) * k
    for e, side in enumerate((1.0, -1.0)):
        ear = ears[e].reshape(-1, 3)
        assert (side * ear[:, 0] > 0.4).all()
        assert ear[:, 2].max() < border[:, 2].min() - 0.2  # behind the mask's border
        assert -0.4 < ear[:, 1].min() and ear[:, 1].max() < 0.5
        lengths = np.ptp(ear, axis=0)
        assert 0.5 < lengths[1] < 0.8 and 0.25 < lengths[2] < 0.5  # taller than wide
        reach = np.linalg.norm((ear - centre) / radii, axis=1)
        assert reach.min() > 0.999  # on or off the skull, never inside it
        rim = ears[e, EAR_RINGS.index(0.84)]
        off = np.linalg.norm((rim - centre) / radii, axis=1)
        assert off[rim[:, 2].argmin()] > off[rim[:, 2].argmax()]  # most at the back
    first = len(head.vertices) - 2 * size
    mine = head.triangles[(head.triangles >= first).all(axis=1)]
    a, b, c = (head.vertices[mine[:, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    middle = (a + b + c) / 3
    assert len(mine) > 2 * EAR_COLUMNS * (len(EAR_RINGS) - 1)
    assert (normal[:, 0] * np.sign(middle[:, 0]) > 0).mean() > 0.9  # outwards


@pytest.mark.parametrize(("photo", "seen"), [("audrey.jpg", False),
                                            ("SeanConnery.jpg", True),
                                            ("obama4_crop.jpg", False)])
def test_ears_take_the_skin(candide, landmarker_path, photo, seen):
    """The ears are skin-coloured (the skin's hue), darker in their bowl: SeanConnery.jpg
    shows its right ear beside the face (that colour: lit, lighter than the face's median
    skin); audrey.jpg's shows
    shadow and hair there, and obama4_crop.jpg is cut at the ears, so they take the
    skin's, a little redder. Never the hair's: audrey's ears are not dark holes."""
    from conftest import shared_file
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", photo), candide,
                               landmarker=landmarker_path)
    colours = head_colours(target.image, target.uv, candide.oriented_triangles())
    rim = EAR_RINGS.index(0.84)
    tinted = colours.skin * np.array(EAR_TINT)
    for e in range(2):
        ear = colours.ears[e, rim, 0]
        chroma = ear / ear.sum() - colours.skin / colours.skin.sum()
        assert np.linalg.norm(chroma) < 0.04, (e, ear, colours.skin)  # skin's hue
        assert np.linalg.norm(ear - colours.hair) > 20 or \
            np.linalg.norm(colours.hair - colours.skin) < 40
    shade = ear_shading().reshape(len(EAR_RINGS), -1)
    assert (shade[0] < shade[rim]).all() and shade.max() <= 1.0  # the bowl in shadow
    # The right ear (the image's left) of Sean Connery is the photo's, not the tint.
    right = colours.ears[1, rim, 0]
    assert (np.linalg.norm(right - tinted) > 3) == seen


def test_profile_shows_an_ear(candide, audrey, renderer):
    """audrey.jpg turned 70 degrees: where the near ear's middle lies in the view, the
    view is skin-light, not the dark hair of the skull around it."""
    tri = candide.oriented_triangles()
    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    size = 256
    scale, centre = profile_frame(rest, 70, size, triangles=tri)
    view = profile_view(audrey, rest, tri, ViewSettings(size=size, renderer=renderer),
                        (scale, centre), rest=rest).astype(float)
    head = head_mesh(rest, rest, tri)
    n = len(EAR_RINGS) * (EAR_COLUMNS + 1)
    turned = head.vertices[-2 * n:].reshape(2, -1, 3) @ compose.rotation_matrix(
        np.radians(70.0), 0.0, 0.0).T
    near = turned[int(np.argmax(turned[..., 2].mean(axis=1)))]  # towards the viewer
    x, y = ((near[:, :2] - centre) * [scale, -scale] + size / 2).mean(axis=0)
    luma = view[int(y) - 2:int(y) + 3, int(x) - 2:int(x) + 3] @ [0.299, 0.587, 0.114]
    colours = head_colours(audrey.image, audrey.uv, tri)
    assert luma.mean() > colours.hair @ [0.299, 0.587, 0.114] + 40, luma.mean()


def test_a_collar_under_the_jaw_takes_the_skin(candide, audrey):
    """audrey.jpg's fitted jaw runs over her black turtleneck: in the head's first ring
    the lower border takes her skin (by its hue), not the black, and the profile's
    texture paints the collar inside the mask below the mouth over with skin, leaving
    the photo above the mouth and outside the mask as it was."""
    from facemime.model.vertices import MOUTH_LOOP
    from facemime.render.cpu import rasterize
    from facemime.render.head import _chroma, _collar, collar_fill

    tri = candide.oriented_triangles()
    colours = head_colours(audrey.image, audrey.uv, tri)
    luma = np.array([0.299, 0.587, 0.114])
    assert colours.neck[-1, 0] @ luma < 40  # the turtleneck below the chin
    border = list(border_loop(tri))
    edge = audrey.uv[border]
    low = edge[:, 1] > np.percentile(edge[:, 1], 75)  # the chin and the jaw's lowest
    ring = colours.skull[0, :-1][low]
    assert (ring @ luma > 100).all(), ring @ luma
    assert (np.linalg.norm(_chroma(ring) - _chroma(colours.skin[None]), axis=1) < 0.06).all()

    filled = collar_fill(audrey.image, audrey.uv, tri, colours)
    photo = np.asarray(audrey.image, dtype=np.float32)
    h, w = photo.shape[:2]
    screen = np.column_stack([audrey.uv, np.zeros(len(audrey.uv))])
    inside = rasterize(screen, tri, w, h, cull_back=False).triangle >= 0
    below = np.arange(h)[:, None] > audrey.uv[list(MOUTH_LOOP), 1].max()
    before = _collar(photo, colours.neck[-1, 0], colours.skin) & inside & below
    after = _collar(filled, colours.neck[-1, 0], colours.skin) & inside & below
    assert before.sum() > 300 and after.sum() < 0.05 * before.sum(), (before.sum(), after.sum())
    changed = np.abs(filled - photo).max(axis=2) > 0
    assert not changed[~(inside & below)].any()


def test_a_beard_is_not_a_collar(candide, landmarker_path):
    """SeanConnery.jpg: his grey beard lies at the mask's lower border and his collar is
    white below it: the texture keeps the beard (almost no pixel changes)."""
    from conftest import shared_file
    from facemime.render.head import collar_fill
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", "SeanConnery.jpg"), candide,
                               landmarker=landmarker_path)
    tri = candide.oriented_triangles()
    colours = head_colours(target.image, target.uv, tri)
    filled = collar_fill(target.image, target.uv, tri, colours)
    changed = np.abs(filled - np.asarray(target.image, np.float32)).max(axis=2) > 0
    assert changed.sum() < 0.002 * changed.size, changed.sum()


def test_the_ear_is_drawn_once_while_the_profile_holds_still(candide, audrey, renderer):
    """The ear, fixed to the rest mask, projects the same in every frame of a profile: it
    is drawn once and remembered (the frames are pixel for pixel those drawn afresh); a
    view turned otherwise draws it anew."""
    from media import target_meshes

    tri = candide.oriented_triangles()
    rest, g = target_meshes(audrey, candide, "AUV11", 0.5)
    s = ViewSettings(size=200, renderer=renderer)
    framing = profile_frame(rest, 70, 200, triangles=tri)
    compose._STILL.clear()
    first = profile_view(audrey, rest, tri, s, framing, rest=rest)
    assert len(compose._STILL) == 1
    second = profile_view(audrey, g, tri, s, framing, rest=rest)
    assert len(compose._STILL) == 1  # the same ear: not drawn again
    compose._STILL.clear()
    np.testing.assert_array_equal(second, profile_view(audrey, g, tri, s, framing, rest=rest))
    assert np.abs(first.astype(int) - second).sum() > 0  # the jaw moved
    turned = ViewSettings(size=200, renderer=renderer, yaw=50)
    profile_view(audrey, g, tri, turned, profile_frame(rest, 50, 200, triangles=tri),
                 rest=rest)
    assert len(compose._STILL) == 2


def test_a_grey_photos_ears_are_grey(candide, landmarker_path):
    """takeo.ppm is a grey photo: its ears take no tint (each one's R, G and B within a
    grey level of each other), where a coloured skin's are a little redder."""
    from conftest import shared_file
    from facemime.render.head import _tinted
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", "takeo.ppm"), candide,
                               landmarker=landmarker_path)
    colours = head_colours(target.image, target.uv, candide.oriented_triangles())
    assert (np.ptp(colours.ears, axis=-1) < 1.0).all()
    skin = np.array([205.0, 117.0, 102.0])  # audrey.jpg's
    np.testing.assert_allclose(_tinted(skin), skin * np.array(EAR_TINT))


def test_a_photo_cut_at_the_forehead_takes_the_hair_beside_it(candide, landmarker_path):
    """terminator_crop.jpg is cut off above the brows: its top row is the lit forehead
    (252, 229, 195 at the middle), its dark hair shows beside the temples. The hair is
    looked for inside the photo only, and where the photo ends above the brows, beside
    the temples: dark (observed 72, 53, 52; it was the forehead's highlight, 253, 254,
    238: a white skull)."""
    from conftest import shared_file
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", "terminator_crop.jpg"), candide,
                               landmarker=landmarker_path)
    colours = head_colours(target.image, target.uv, candide.oriented_triangles())
    luma = np.array([0.299, 0.587, 0.114])
    assert colours.hair @ luma < 80 < colours.skin @ luma, colours.hair
    assert colours.skull[-1].mean(axis=0) @ luma < 90  # the back of the head: hair


def test_a_window_beside_the_jaw_is_not_the_head(candide, landmarker_path):
    """breakingbad.jpg: beside and below the face (Walter White's) is a car's cyan
    window. The first ring takes the skin inside the border there, not the window: no
    column of the skull's first two rings is cyan (it was at the chin: 90, 182, 184)."""
    from conftest import shared_file
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", "breakingbad.jpg"), candide,
                               landmarker=landmarker_path)
    colours = head_colours(target.image, target.uv, candide.oriented_triangles())
    rings = colours.skull[:2].reshape(-1, 3)
    cyan = (rings[:, 1] > rings[:, 0] + 40) & (rings[:, 2] > rings[:, 0] + 40)
    assert not cyan.any(), rings[cyan]


def _border_dips(view: np.ndarray, screen: np.ndarray, border: list[int]) -> np.ndarray:
    """How much darker the view is on the mask's border than the darker of its two sides
    3 pixels away, at 7 points of each border edge whose sides are both drawn (neither
    the plain background): grey levels, > 0 where a line shows."""
    from facemime.render.compose import BACKGROUND

    luma = np.asarray(view, dtype=float) @ [0.299, 0.587, 0.114]
    flat = np.asarray(view, dtype=float)
    b = screen[border]
    out = []
    for i in range(len(b)):
        a, d = b[i], b[(i + 1) % len(b)] - b[i]
        n = np.array([d[1], -d[0]]) / max(float(np.linalg.norm(d)), 1e-9)
        for u in np.linspace(0.2, 0.8, 7):
            q = a + u * d
            sides = [np.rint(q + k * 3 * n).astype(int) for k in (1, -1)]
            if any(np.abs(flat[y, x] - BACKGROUND).max() < 12 for x, y in sides):
                continue
            x, y = np.rint(q).astype(int)
            out.append(min(luma[y1, x1] for x1, y1 in sides) - luma[y - 1:y + 2, x - 1:x + 2].min())
    return np.array(out)


@pytest.mark.parametrize("photo", ["SeanConnery.jpg", "obama4_crop.jpg"])
def test_no_line_where_the_face_meets_the_head(candide, landmarker_path, renderer, photo):
    """In profile the mask's border is the skull's first ring: drawn one over the other,
    the two passes' edge pixels let the dark background through between them, a thin
    line around the face (border 4 to 10 grey levels darker than its sides in
    median, on these photos and both renderers). The head is painted whole under the
    face's edge: under 2.5."""
    from conftest import shared_file
    from facemime.model.candide import rotation_matrix
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", photo), candide,
                               landmarker=landmarker_path)
    tri = candide.oriented_triangles()
    rest = candide.deform(sigma=target.shape_units, alpha=target.rest_alpha)
    settings = ViewSettings(size=384, renderer=renderer)
    scale, centre = profile_frame(rest, settings.yaw, 384)
    view = profile_view(target, rest, tri, settings, (scale, centre), rest=rest)
    p = rest @ rotation_matrix(np.radians(settings.yaw), 0.0, 0.0).T
    screen = np.stack([(p[:, 0] - centre[0]) * scale + 192,
                       -(p[:, 1] - centre[1]) * scale + 192], axis=1)
    dips = _border_dips(view, screen, list(border_loop(tri)))
    assert len(dips) > 60
    assert np.median(dips) < 2.5, np.median(dips)


def test_the_head_layer_looked_up_as_doubled():
    """The face's edge looks the head's layer up at its pixels as the view doubles it
    (:func:`compose._doubled_at` against :func:`compose._double`), odd sizes included;
    :func:`~facemime.render.cpu.grown_mask` grows a mask by a square's reach, or by
    its 4 neighbours."""
    from facemime.render.cpu import grown_mask

    rng = np.random.default_rng(5)
    planes = rng.uniform(0, 255, (7, 9, 3)).astype(np.float32)
    y, x = np.mgrid[0:14, 0:18]
    looked = compose._doubled_at(planes, y.ravel(), x.ravel())
    assert np.allclose(looked, compose._double(planes).reshape(-1, 3), atol=1e-4)
    mask = np.zeros((9, 9), bool)
    mask[4, 4] = True
    grown = grown_mask(mask, 2, square=True)
    assert grown.sum() == 25 and grown[2:7, 2:7].all()
    diamond = grown_mask(mask, 2)
    assert diamond.sum() == 13 and diamond[4, 2:7].all() and diamond[2:7, 4].all()
    assert not diamond[3, 2] and diamond[3, 3]
