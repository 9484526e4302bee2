"""The inside of the mouth: a cavity closed at the back, teeth and a tongue.

CANDIDE-3 has no triangles between the inner lips: where the jaw opens there is a hole.
Filled with one dark colour it reads as a flat hole, and in a turned view or a glTF
viewer the background shows through it. :func:`mouth_interior` builds, from the
animated mask ``g`` and the target's rest mask, a mesh of its own in model coordinates:

* **a cavity**: a bag whose rim is the inner-lip loop (:data:`LOOP`, copies of the
  mask's vertices, so it follows every lip unit), widening behind the lips (ring 1),
  narrowing towards the back (ring 2) and closed by a back vertex, and across the loop
  a membrane that faces into the head (drawn only when a turned view looks out through
  the far half of the opening). Its triangles face into the bag: from any view through
  the opening one sees its inside, never the background. Its texture darkens with
  depth.
* **upper teeth**, a curved band fixed to the head (the rest mask's lip line), and
* **lower teeth and a tongue**, which follow the jaw: the chin's displacement
  ``J = g[CHIN] - rest[CHIN]`` (:data:`facemime.model.vertices.CHIN`: jaw drop moves the
  chin, the lower-lip units do not).

Every vertex is an affine function of ``g`` (the rest mask, through the target's shape,
fixes the rest), so the same construction gives exact morph targets for the glTF export
(:func:`mouth_interior` of ``g0 + S sigma + A_k`` minus that of the rest).

Sizes are fractions of the inner mouth width ``w`` (inner lip corner to corner, at rest)
from the lip line ``y_l`` (the rest inner lips' mean height) and ``z_f`` (the rest upper
lip's middle, the mouth's front): the dentition spans about the outer lip corners and sits
a little behind the lips, so a closed mouth hides it in every view.

The texture is drawn by facemime itself (:func:`mouth_atlas`): a dark gradient for the
cavity, two rows of teeth with gums and gaps between them, a tongue with its groove;
shaded darker towards the back and toned to the photo's brightness
(:func:`photo_tone`). Positions are model coordinates: x to the subject's left, y up, z
towards the camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from ..model.vertices import CHIN, INNER_LIP_LEFT, INNER_LIP_MIDLINE, INNER_LIP_RIGHT, MOUTH_LOOP

__all__ = ["MouthMesh", "mouth_interior", "mouth_atlas", "atlas_regions", "photo_tone", "lip_gap",
           "with_atlas", "interior_light", "lip_backs", "mouth_open", "MOUTH_MODES", "LOOP",
           "CHIN", "ATLAS_SIZE", "driver_fan", "driver_mouth", "lip_colour"]

#: How the inside of an open mouth is drawn: ``synthetic`` (cavity, teeth and tongue,
#: this module), ``driver`` (in the front view, the driver's own mouth's inside from its
#: frame, warped onto the opening and colour-matched, :func:`driver_mouth`; the
#: synthetic one in a turned view) or ``dark`` (one dark colour over the opening's
#: polygon, the front view only: the background shows through it in a turned view).
MOUTH_MODES = ("synthetic", "driver", "dark")
#: The inner lip loop of CANDIDE-3: left corner, upper lip (left, middle, right), right
#: corner, lower lip (right, middle, left) (:data:`facemime.model.vertices.MOUTH_LOOP`).
LOOP = MOUTH_LOOP
#: Where each loop vertex lies around the mouth: x from -1 (the subject's right) to 1,
#: and +1 on the upper lip, -1 on the lower, 0 at the corners.
_AROUND = np.array([[1.0, 0.0], [0.5, 1.0], [0.0, 1.0], [-0.5, 1.0], [-1.0, 0.0],
                    [-0.5, -1.0], [0.0, -1.0], [0.5, -1.0]])

#: Where the lips' V (seen from above) is rounded off in the middle, fraction of w.
ROUND = 0.15
# The cavity's rings behind the loop: (half width, half height, depth behind the lips),
# fractions of w. Ring 1 is taller than any mouth opening and than the teeth, behind
# the lips and within the outer lip corners; ring 2 narrows towards the throat.
_RINGS = ((0.64, 0.50, 0.12), (0.56, 0.50, 0.60))
#: Depth of the cavity's back vertex behind z_f, fraction of w.
CAVITY_DEPTH = 1.0
#: The teeth's arch: half width, how far behind the lips it lies, how far back its ends
#: curve besides (fractions of w), and how many columns it has.
TEETH_HALF_WIDTH, TEETH_BEHIND, TEETH_CURVE, TEETH_COLUMNS = 0.60, 0.15, 0.20, 17
#: Upper teeth: the top of the gum (hidden by the upper lip) and the biting edge, above
#: y_l (fractions of w); the biting edge a little below the lip line, as at rest.
UPPER_TOP, UPPER_EDGE = 0.30, -0.08
#: Lower teeth: the biting edge and the bottom of the gum, and how far behind the
#: upper teeth they stand (an overbite), fractions of w.
LOWER_EDGE, LOWER_BOTTOM, LOWER_BACK = -0.04, -0.34, 0.05
#: Tongue: half width, the height of its tip below y_l, its length back from the lower
#: teeth, how far its sides fall (a dome) and how far its back rises, fractions of w.
#: Its tip lies just below the lower teeth's edge: an open mouth shows it behind them.
TONGUE_HALF_WIDTH, TONGUE_TOP, TONGUE_LENGTH, TONGUE_DOME = 0.40, 0.07, 0.70, 0.08
TONGUE_RISE = 0.12
#: How much light reaches the inside of the mouth: none through a slit, all through an
#: opening (the inner lips' mean gap, fraction of w) of :data:`LIT_OPENING`; between
#: them a smoothstep, from :data:`DARKEST`. A thin gap between the lips reads as a dark
#: line, as in a photo, not as a row of teeth.
SLIT_OPENING, LIT_OPENING, DARKEST = 0.02, 0.15, 0.12
#: Below this mean gap (fraction of w) the lips are shut and no inside is drawn: where
#: they touch, the mask's lips leave cracks of a pixel along the lip line, which would
#: show the dark cavity as a broken line (the views then show the photo there, as with
#: ``dark``).
SHUT_OPENING = 0.01
#: Lip pairs (upper, lower) across the opening, as in :data:`LOOP`: left, middle, right.
_PAIRS = (INNER_LIP_LEFT, INNER_LIP_MIDLINE, INNER_LIP_RIGHT)
#: The atlas's size in pixels (width, height) and its regions (x0, y0, x1, y1).
ATLAS_SIZE = (512, 512)
_REGIONS = {"cavity": (0, 0, 96, 384), "upper": (96, 0, 512, 128),
            "lower": (96, 128, 512, 256), "tongue": (96, 256, 512, 384),
            "driver": (0, 384, 256, 512)}
#: Texels kept clear inside each region's edge, so bilinear sampling never mixes two.
_PAD = 3
#: The luma of the whites of the eyes in a well-lit photo: :func:`photo_tone`'s unit.
WHITE_LUMA = 200.0
#: Rows between the photo and the atlas in a texture that holds both.
_GAP = 4


@dataclass(frozen=True, eq=False)
class MouthMesh:
    """The mouth's inside as a mesh of its own.

    Attributes
    ----------
    vertices : (M, 3) ndarray
        Model coordinates.
    triangles : (T, 3) ndarray of int64
        Into ``vertices``, wound as :func:`facemime.model.candide.oriented_triangles` winds the
        mask: the normal ``(b - a) x (c - a)`` points at whoever may see the face (into
        the cavity; out of the teeth and the tongue).
    uv : (M, 2) ndarray
        Atlas coordinates in [0, 1] (x right, y down; :func:`mouth_atlas`).
    part : (M,) ndarray of int64
        0 cavity, 1 upper teeth, 2 lower teeth, 3 tongue.
    light : float
        How lit the inside is, in [DARKEST, 1] (:func:`interior_light`): the
        renderers' shading of its vertices.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray
    part: np.ndarray
    light: float = 1.0


def lip_gap(g: np.ndarray) -> float:
    """The inner lips' mean vertical gap over :data:`_PAIRS` (left, middle, right), model
    units (y up; negative where they cross)."""
    g = np.asarray(g, dtype=np.float64)
    return float(np.mean([g[a, 1] - g[b, 1] for a, b in _PAIRS]))


def _opening(g: np.ndarray, rest: np.ndarray) -> float:
    """:func:`lip_gap` over the rest inner mouth width."""
    w = max(float(abs(rest[LOOP[0], 0] - rest[LOOP[4], 0])), 1e-9)
    return lip_gap(g) / w


def mouth_open(g: np.ndarray, rest: np.ndarray) -> bool:
    """Whether the lips of ``g`` are apart by more than :data:`SHUT_OPENING`."""
    return _opening(g, rest) > SHUT_OPENING


def interior_light(g: np.ndarray, rest: np.ndarray) -> float:
    """How much light the mouth's opening lets in, in [DARKEST, 1].

    ``DARKEST + (1 - DARKEST) * smoothstep(SLIT_OPENING, LIT_OPENING, gap / w)``, with
    ``gap`` the mean of the inner lips' vertical gaps (:data:`_PAIRS`) of ``g`` and ``w``
    the rest mask's inner mouth width.
    """
    gap = _opening(g, rest)
    return float(DARKEST + (1 - DARKEST) * _smoothstep(SLIT_OPENING, LIT_OPENING,
                                                        np.asarray(gap)))


def _frame(rest: np.ndarray) -> tuple[float, float, float, float, float]:
    """(w, x_c, y_l, z_f, slope) of a rest mask: width, centre, lip line, front, and how
    fast the lips curve back (z per unit of x from the middle to the inner corners)."""
    loop = rest[list(LOOP)]
    w = float(abs(rest[LOOP[0], 0] - rest[LOOP[4], 0]))
    z_f = float(rest[LOOP[2], 2])
    corners = 0.5 * (rest[LOOP[0], 2] + rest[LOOP[4], 2])
    slope = max(0.0, (z_f - float(corners)) / max(w / 2, 1e-9))
    return w, float(loop[:, 0].mean()), float(loop[:, 1].mean()), z_f, slope


def _lip_depth(x: np.ndarray, w: float, x_c: float, z_f: float, slope: float) -> np.ndarray:
    """The lips' depth at ``x``: back from the front ``z_f`` by ``slope`` per unit from
    the middle, rounded over ``ROUND * w`` there (CANDIDE's lips are a V seen from above)."""
    r = ROUND * w
    return z_f - slope * (np.sqrt((np.asarray(x) - x_c) ** 2 + r ** 2) - r)


def _grid(columns: int, rows: int, offset: int) -> np.ndarray:
    """Triangles of a ``rows x columns`` vertex grid stored row by row."""
    r, c = np.mgrid[0:rows - 1, 0:columns - 1]
    a = (offset + r * columns + c).ravel()
    return np.concatenate([np.stack([a, a + columns, a + 1], axis=1),
                           np.stack([a + 1, a + columns, a + columns + 1], axis=1)])


def _orient(points: np.ndarray, triangles: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """Triangles flipped where their normal points away from ``toward`` (a direction,
    (T, 3) or (3,))."""
    a, b, c = (points[triangles[:, i]] for i in range(3))
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a),
                     np.broadcast_to(toward, a.shape)) < 0
    out = triangles.copy()
    out[flip] = out[flip][:, [0, 2, 1]]
    return out


def _atlas_uv(name: str, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 2) atlas coordinates in [0, 1] of fractions (u, v) of a region's inside."""
    x0, y0, x1, y1 = _REGIONS[name]
    aw, ah = ATLAS_SIZE
    x = x0 + _PAD + np.asarray(u) * (x1 - x0 - 2 * _PAD)
    y = y0 + _PAD + np.asarray(v) * (y1 - y0 - 2 * _PAD)
    return np.column_stack([np.ravel(x) / aw, np.ravel(y) / ah])


def _arch(frame: tuple[float, ...], columns: int) -> tuple[np.ndarray, np.ndarray,
                                                             np.ndarray]:
    """(s, x, z): the teeth's arch, ``s`` from -1 (the subject's right) to 1."""
    w, x_c, _, z_f, slope = frame
    s = np.linspace(-1.0, 1.0, columns)
    x = x_c + TEETH_HALF_WIDTH * w * s
    z = _lip_depth(x, w, x_c, z_f, slope) - TEETH_BEHIND * w - TEETH_CURVE * w * s ** 4
    return s, x, z


def _teeth(frame: tuple[float, ...], jaw: np.ndarray, *, upper: bool
           ) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, uv) of one row of teeth: 3 rows of the arch (top, gum line, bottom)."""
    w, y_l = frame[0], frame[2]
    s, x, z = _arch(frame, TEETH_COLUMNS)
    if upper:
        heights, v = (UPPER_TOP, 0.5 * (UPPER_TOP + UPPER_EDGE), UPPER_EDGE), (0.0, 0.5, 1.0)
        shift = np.zeros(3)
    else:
        heights, v = (LOWER_EDGE, 0.5 * (LOWER_EDGE + LOWER_BOTTOM), LOWER_BOTTOM), (0.0, 0.5,
                                                                                    1.0)
        z = z - LOWER_BACK * w
        shift = jaw
    rows = [np.column_stack([x, np.full_like(x, y_l + h * w), z]) + shift for h in heights]
    uu, vv = np.meshgrid((s + 1) / 2, v)
    return np.concatenate(rows), _atlas_uv("upper" if upper else "lower", uu, vv)


def _tongue(frame: tuple[float, ...], jaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, uv) of the tongue: a 7 x 5 dome from behind the lower teeth back."""
    w, x_c, y_l, z_f, slope = frame
    s = np.linspace(-1.0, 1.0, 7)
    t = np.linspace(0.0, 1.0, 5)
    ss, tt = np.meshgrid(s, t)
    x = x_c + TONGUE_HALF_WIDTH * w * ss * (1 - 0.25 * tt)
    front = _lip_depth(x, w, x_c, z_f, slope) - (TEETH_BEHIND + LOWER_BACK + 0.06) * w
    y = y_l - TONGUE_TOP * w - TONGUE_DOME * w * ss ** 2 + TONGUE_RISE * w * tt
    z = front - TONGUE_LENGTH * w * tt
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()]) + jaw
    return vertices, _atlas_uv("tongue", (ss.ravel() + 1) / 2, tt.ravel())


def _cavity(g: np.ndarray, frame: tuple[float, ...], jaw: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, uv): the loop (copies of ``g``'s), two rings and the back vertex."""
    w, x_c, y_l, z_f, slope = frame
    around = _AROUND
    lower = (around[:, 1] < 0).astype(float) + 0.5 * (around[:, 1] == 0)
    rings = [np.asarray(g, dtype=np.float64)[list(LOOP)]]
    for half_w, half_h, depth in _RINGS:
        ux = around[:, 0]
        uy = np.sign(around[:, 1]) * np.sqrt(np.clip(1 - ux ** 2, 0, 1))
        x = x_c + half_w * w * ux
        ring = np.column_stack([x, y_l + half_h * w * uy,
                                _lip_depth(x, w, x_c, z_f, slope) - depth * w])
        rings.append(ring + lower[:, None] * jaw)
    back = np.array([[x_c, y_l, z_f - CAVITY_DEPTH * w]]) + 0.5 * jaw
    centre = rings[0].mean(axis=0, keepdims=True)  # the membrane's (see _topology)
    vertices = np.concatenate([*rings, back, centre])
    u = np.tile((around[:, 0] + 1) / 2, 3)
    v = np.repeat([0.0, 0.25, 0.7], len(LOOP))
    return vertices, np.concatenate([_atlas_uv("cavity", u, v),
                                     _atlas_uv("cavity", np.array([0.5, 0.5]),
                                               np.array([1.0, 0.1]))])


@cache
def _topology() -> tuple[np.ndarray, np.ndarray]:
    """(triangles, part) of the mouth mesh, wound once on an open mouth of the mean shape."""
    n = len(LOOP)
    tris = []
    for k in range(2):  # loop -> ring 1 -> ring 2
        a, b = k * n, (k + 1) * n
        for i in range(n):
            j = (i + 1) % n
            tris += [(a + i, a + j, b + j), (a + i, b + j, b + i)]
    back = 3 * n
    tris += [(2 * n + i, 2 * n + (i + 1) % n, back) for i in range(n)]
    cavity = np.array(tris, dtype=np.int64)
    # The membrane: a fan across the loop, facing into the head. From in front it is a
    # back face, never drawn; CANDIDE's lips are a V seen from above, so a turned view
    # can look in through the near half of the opening and out through the far half,
    # and there it closes the bag.
    centre = back + 1
    membrane = np.array([(centre, i, (i + 1) % n) for i in range(n)], dtype=np.int64)
    m = centre + 1
    rows = 3 * TEETH_COLUMNS
    upper = _grid(TEETH_COLUMNS, 3, m)
    lower = _grid(TEETH_COLUMNS, 3, m + rows)
    tongue = _grid(7, 5, m + 2 * rows)
    part = np.concatenate([np.zeros(m), np.ones(rows), np.full(rows, 2), np.full(35, 3)])
    # Wind them on a template: an open mouth around the origin.
    w, y_l, z_f = 0.4, 0.0, 0.1
    template = _template(w, y_l, z_f)
    inside = template[:m].mean(axis=0)
    p0, p1, p2 = (template[cavity[:, i]] for i in range(3))
    cavity = _orient(template, cavity, inside - (p0 + p1 + p2) / 3)
    membrane = _orient(template, membrane, np.array([0.0, 0.0, -1.0]))
    forward = np.array([0.0, 0.0, 1.0])
    upper = _orient(template, upper, forward)
    lower = _orient(template, lower, forward)
    tongue = _orient(template, tongue, np.array([0.0, 1.0, 0.3]))
    triangles = np.concatenate([cavity, membrane, upper, lower, tongue])
    triangles.setflags(write=False)
    part = part.astype(np.int64)
    part.setflags(write=False)
    return triangles, part


def _template(w: float, y_l: float, z_f: float) -> np.ndarray:
    """The mouth's vertices for a synthetic open mouth (used to wind the triangles)."""
    loop = np.column_stack([_AROUND[:, 0] * w / 2, y_l + _AROUND[:, 1] * 0.2 * w,
                            z_f - 0.3 * w * _AROUND[:, 0] ** 2])
    g = np.zeros((max(LOOP) + 1, 3))
    g[list(LOOP)] = loop
    jaw = np.array([0.0, -0.2 * w, 0.0])
    return _vertices(g, (w, 0.0, y_l, z_f, 0.6), jaw)[0]


def _vertices(g: np.ndarray, frame: tuple[float, ...], jaw: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    cavity, cavity_uv = _cavity(g, frame, jaw)
    upper, upper_uv = _teeth(frame, jaw, upper=True)
    lower, lower_uv = _teeth(frame, jaw, upper=False)
    tongue, tongue_uv = _tongue(frame, jaw)
    return (np.concatenate([cavity, upper, lower, tongue]),
            np.concatenate([cavity_uv, upper_uv, lower_uv, tongue_uv]))


def mouth_interior(g: np.ndarray, rest: np.ndarray) -> MouthMesh:
    """The cavity, teeth and tongue of an animated mask.

    Parameters
    ----------
    g : (V, 3) array_like
        The animated mask, model coordinates.
    rest : (V, 3) array_like
        The target's rest mask: it sizes the mouth and holds the upper teeth.

    Returns
    -------
    MouthMesh
        Affine in ``g`` (the loop's vertices and the chin's displacement).
    """
    g = np.asarray(g, dtype=np.float64)
    rest = np.asarray(rest, dtype=np.float64)
    jaw = g[CHIN] - rest[CHIN]
    vertices, uv = _vertices(g, _frame(rest), jaw)
    triangles, part = _topology()
    return MouthMesh(vertices=vertices, triangles=triangles, uv=uv, part=part,
                     light=interior_light(g, rest))


def lip_backs(triangles: np.ndarray) -> np.ndarray:
    """The mask's triangles at the inner lips (those with a :data:`LOOP` vertex), wound
    the other way round: drawn with them, the lips are two-sided.

    A lip triangle that folds over (at a mouth corner, where the fit or a wide jaw drop
    pinches it) faces away and is not drawn; without its back, it would open a window
    onto the cavity, or onto the background in a viewer.

    Parameters
    ----------
    triangles : (T, 3) array_like of int
        The mask's, consistently wound.

    Returns
    -------
    (L, 3) ndarray of int64
    """
    tri = np.asarray(triangles, dtype=np.int64)
    return tri[np.isin(tri, LOOP).any(axis=1)][:, ::-1].copy()


#: How far behind the lips' front the driver's mouth is drawn (a plane in front of the
#: synthetic teeth), a fraction of the mouth's width.
DRIVER_BEHIND = 0.02
#: The ring of lips just outside a loop, sampled to match the driver's colours to the
#: target's: this fraction of the way from the loop's centre beyond each loop point.
LIP_RING = 0.25


def driver_fan(g: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fan the driver's mouth is drawn on: (vertices (9, 3), triangles (8, 3)).

    The target's inner-lip loop (copies) and its centre, flattened to a plane a little
    behind the loop's front (:data:`DRIVER_BEHIND` of the mouth's width behind its
    nearest point), facing the camera: seen from in front it covers the opening, and
    only the opening, in front of the synthetic teeth.
    """
    g = np.asarray(g, dtype=np.float64)
    loop = g[list(LOOP)]
    w = float(abs(rest[LOOP[0], 0] - rest[LOOP[4], 0]))
    vertices = np.concatenate([loop, loop.mean(axis=0, keepdims=True)])
    vertices[:, 2] = loop[:, 2].max() - DRIVER_BEHIND * w
    n = len(LOOP)
    tri = np.array([(n, i, (i + 1) % n) for i in range(n)], dtype=np.int64)
    a, b, c = (vertices[tri[:, i]] for i in range(3))
    flip = np.cross(b - a, c - a)[:, 2] < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return vertices, tri


def driver_mouth(image: np.ndarray, loop: np.ndarray, target_lips: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The driver's mouth's inside, cut from its frame for the atlas's ``driver`` region.

    Parameters
    ----------
    image : (H, W, 3) array_like
        The driver's frame.
    loop : (8, 2) array_like
        Its fitted inner-lip loop (:data:`LOOP`) in the frame, pixels.
    target_lips : (3,) array_like
        The mean colour of the target's lips around its own loop (:func:`lip_colour`).

    Returns
    -------
    patch : (h, w, 3) ndarray of float32
        The crop around the loop, resized to fill the region, its colours scaled
        channel by channel so that the driver's lips' mean becomes the target's.
    uv : (9, 2) ndarray
        The loop's points and its centre in the region, in [0, 1] of the atlas.
    """
    from PIL import Image

    img = np.asarray(image)
    h, w = img.shape[:2]
    loop = np.asarray(loop, dtype=np.float64)
    lo, hi = loop.min(axis=0) - 2, loop.max(axis=0) + 2
    x0, y0 = (int(max(0, np.floor(v))) for v in lo)
    x1, y1 = int(min(w, np.ceil(hi[0]) + 1)), int(min(h, np.ceil(hi[1]) + 1))
    rx0, ry0, rx1, ry1 = _REGIONS["driver"]
    size = (rx1 - rx0 - 2 * _PAD, ry1 - ry0 - 2 * _PAD)
    crop = np.asarray(Image.fromarray(np.ascontiguousarray(img[y0:max(y1, y0 + 1),
                                                             x0:max(x1, x0 + 1)]))
                      .resize(size, Image.Resampling.BILINEAR), dtype=np.float32)
    gain = np.clip(np.asarray(target_lips, dtype=np.float64)
                   / np.maximum(lip_colour(img, loop), 1.0), 0.5, 2.0)
    patch = np.clip(crop * gain.astype(np.float32), 0, 255)
    points = np.concatenate([loop, loop.mean(axis=0, keepdims=True)])
    u = (points[:, 0] - x0) / max(x1 - x0, 1)
    v = (points[:, 1] - y0) / max(y1 - y0, 1)
    return patch, _atlas_uv("driver", np.clip(u, 0, 1), np.clip(v, 0, 1))


def lip_colour(image: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """(3,) the mean colour of the lips around an inner-lip loop (8, 2), pixels: sampled
    :data:`LIP_RING` of the way beyond each loop point from the loop's centre."""
    from .cpu import sample_bilinear

    loop = np.asarray(loop, dtype=np.float64)
    centre = loop.mean(axis=0)
    ring = loop + LIP_RING * (loop - centre)
    return np.asarray(sample_bilinear(np.asarray(image), ring), dtype=np.float64).mean(axis=0)


def atlas_regions() -> dict[str, tuple[int, int, int, int]]:
    """The atlas's regions, ``name -> (x0, y0, x1, y1)`` pixels."""
    return dict(_REGIONS)


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


# Widths of the teeth seen from the front, from the middle to the back of the arch
# (central incisor, lateral incisor, canine, two premolars, first molar), relative.
_UPPER_WIDTHS = (8.5, 6.5, 7.5, 7.0, 6.5, 10.0)
_LOWER_WIDTHS = (5.5, 6.0, 7.0, 7.0, 7.0, 11.0)
_ENAMEL = np.array([238.0, 232.0, 215.0])
_GUM = np.array([196.0, 104.0, 108.0])
_GAP_COLOUR = np.array([118.0, 84.0, 80.0])
_CAVITY_NEAR, _CAVITY_FAR = np.array([104.0, 40.0, 46.0]), np.array([16.0, 5.0, 7.0])
_TONGUE = np.array([192.0, 88.0, 94.0])


def _teeth_texture(height: int, width: int, widths: tuple[float, ...], upper: bool
                   ) -> np.ndarray:
    """(height, width, 3) a row of teeth: u across the arch, v top to bottom."""
    u = (np.arange(width) + 0.5) / width * 2 - 1  # -1 .. 1 across the arch
    v = (np.arange(height) + 0.5) / height
    vv, uu = np.meshgrid(v, u, indexing="ij")
    edges = np.cumsum((0.0,) + widths)
    edges = edges / edges[-1]
    a = np.abs(uu)
    k = np.clip(np.searchsorted(edges, a, side="right") - 1, 0, len(widths) - 1)
    t = (a - edges[k]) / (edges[k + 1] - edges[k])  # 0..1 across the tooth
    # The gum line: scalloped, highest between teeth; gum above it (upper), below (lower).
    depth = vv if upper else 1 - vv
    gum_line = 0.42 + 0.08 * (1 - np.sin(np.pi * t))
    enamel = _smoothstep(gum_line - 0.03, gum_line + 0.03, depth)
    # Rounded teeth: darker at their sides, a dark gap between them, a rounded tip.
    body = 0.80 + 0.20 * np.sin(np.pi * t) ** 0.5
    gap = _smoothstep(0.0, 0.07, t) * _smoothstep(0.0, 0.07, 1 - t)
    tip = 1 - 0.55 * _smoothstep(0.88, 1.0, depth) * (1 - np.sin(np.pi * t))
    tooth = _ENAMEL * body[..., None]
    tooth = tooth * gap[..., None] + _GAP_COLOUR * (1 - gap[..., None])
    tooth = tooth * tip[..., None] + _CAVITY_FAR * (1 - tip[..., None])
    gum = _GUM * (0.85 + 0.15 * depth)[..., None]
    colour = gum * (1 - enamel[..., None]) + tooth * enamel[..., None]
    # Darker towards the back of the arch, where the cheeks shade it.
    return colour * (1 - 0.55 * a ** 1.6)[..., None]


def _region_fill(atlas: np.ndarray, name: str, image: np.ndarray) -> None:
    x0, y0, x1, y1 = _REGIONS[name]
    atlas[y0:y1, x0:x1] = image


@cache
def mouth_atlas() -> np.ndarray:
    """The mouth's texture, drawn procedurally: (ATLAS_SIZE[1], ATLAS_SIZE[0], 3) float32
    RGB 0..255, read-only.

    Regions (:func:`atlas_regions`): ``cavity`` (u around the mouth, v from the lips to
    the back: dark red to almost black), ``upper`` and ``lower`` teeth (u across the
    arch, v top to bottom; gums, rounded teeth with gaps, darker towards the back) and
    ``tongue`` (u across, v from the tip back; a groove down its middle).
    """
    aw, ah = ATLAS_SIZE
    atlas = np.zeros((ah, aw, 3))
    x0, y0, x1, y1 = _REGIONS["cavity"]
    v = ((np.arange(y1 - y0) + 0.5) / (y1 - y0))[:, None, None]
    _region_fill(atlas, "cavity", np.broadcast_to(
        _CAVITY_NEAR * (1 - v) ** 1.5 + _CAVITY_FAR * (1 - (1 - v) ** 1.5), (y1 - y0, x1 - x0, 3)))
    for name, widths in (("upper", _UPPER_WIDTHS), ("lower", _LOWER_WIDTHS)):
        x0, y0, x1, y1 = _REGIONS[name]
        _region_fill(atlas, name, _teeth_texture(y1 - y0, x1 - x0, widths, name == "upper"))
    x0, y0, x1, y1 = _REGIONS["tongue"]
    u = (np.arange(x1 - x0) + 0.5) / (x1 - x0) * 2 - 1
    v = (np.arange(y1 - y0) + 0.5) / (y1 - y0)
    vv, uu = np.meshgrid(v, u, indexing="ij")
    groove = 1 - 0.22 * np.exp(-(uu / 0.12) ** 2) * (1 - vv)
    light = (1 - 0.6 * vv ** 1.2) * (1 - 0.35 * uu ** 2)
    _region_fill(atlas, "tongue", _TONGUE * (groove * light)[..., None])
    out = atlas.astype(np.float32)
    out.setflags(write=False)
    return out


def photo_tone(image: np.ndarray, uv: np.ndarray) -> float:
    """How bright the photo's whites are against a well-lit one's: the factor by which
    the mouth's texture is scaled to sit in it.

    The whites of the eyes are the photo's own reference for teeth (both white, both in
    the face's light, whatever the skin's colour): the median luma of the brightest
    fifth of the eye openings' pixels (the rest margins' polygons), or the face's own
    highlights (the 90th percentile of luma at its fitted vertices) where brighter (eyes
    narrowed or shut in the photo), over :data:`WHITE_LUMA`, clipped to [0.45, 1.05]:
    teeth never glow in a dark photo nor sink into a dark skin.

    Parameters
    ----------
    image : (H, W, 3) array_like
    uv : (V, 2) array_like
        The fitted vertices in the photo, pixels.
    """
    from .cpu import sample_bilinear
    from .gaze import eye_openings, opening_pixels

    img = np.asarray(image)
    luma = np.array([0.299, 0.587, 0.114])
    face = np.asarray(sample_bilinear(img, np.asarray(uv, dtype=np.float64)),
                      dtype=np.float64) @ luma
    white = float(np.quantile(face, 0.9))  # the face's own highlights
    pixels = np.concatenate([opening_pixels(img, o) for o in eye_openings(uv)])
    if len(pixels) >= 20:
        values = pixels.astype(np.float64) @ luma
        white = max(white, float(np.median(values[values >= np.quantile(values, 0.8)])))
    return float(np.clip(white / WHITE_LUMA, 0.45, 1.05))


def with_atlas(texture: np.ndarray, tone: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A texture that holds an image and, below it, the mouth's atlas.

    Parameters
    ----------
    texture : (H, W, 3) array_like
        The image (texture pixels stay where they are).
    tone : float
        The atlas's brightness (:func:`photo_tone`).

    Returns
    -------
    texture : (H + gap + AH, max(W, AW), 3) ndarray of float32
        The image at the top left (padded on the right with its last column where
        narrower than the atlas), the atlas below it.
    to_pixels : (2, 2) ndarray
        ``[scale, offset]``: atlas coordinates ``uv`` (in [0, 1]) are texture pixels
        ``uv * scale + offset``.
    """
    image = np.asarray(texture, dtype=np.float32)
    h, w = image.shape[:2]
    aw, ah = ATLAS_SIZE
    out = np.empty((h + _GAP + ah, max(w, aw), 3), np.float32)
    out[:h, :w] = image
    out[:h, w:] = image[:, -1:]
    out[h:h + _GAP] = 0.0
    out[h + _GAP:, :aw] = mouth_atlas() * np.float32(tone)
    out[h + _GAP:, aw:] = 0.0
    return out, np.array([[aw, ah], [0.0, h + _GAP]])
