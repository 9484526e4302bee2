"""A head behind the mask, for turned views: skull, temples, jaw line and neck.

CANDIDE-3 is a mask: turned by 70 degrees it is a floating shell, its edge showing and
nothing behind it. :func:`head_mesh` closes it into a head with geometry of its own, in
model coordinates (x to the subject's left, y up, z towards the camera):

* **a skull**: from each vertex of the mask's outer border (:func:`border_loop`) a
  path over an ellipsoid (:data:`SKULL`) to the back of the head. Ring ``j`` lies at
  ``t_j`` of the way (:data:`RINGS`): its direction from the ellipsoid's centre turns
  from the border vertex's to the back (spherical interpolation in the ellipsoid's own
  normalised space), its distance eases from the vertex's to the ellipsoid's surface;
  the last ring is the back of the head. The first ring is the border itself (the
  animated mask's vertices), so the head follows the face; the others are fixed to the
  rest mask.
* **a neck**: an elliptic tube (:data:`NECK`) from inside the skull down below the
  chin.
* **ears** (:func:`ear_grid`): on each side of the skull, behind the jaw between brow
  and nose height, a shell over an elliptic outline (:data:`EAR`) that stands off the
  skull most at its back and along its rim (the helix), least in its bowl (the concha),
  leaning back, as ears do.

The grids are open at one column (its first column repeated as its last), so that their
texture coordinates never wrap. Sizes are the mean head's in CANDIDE's units (the mask is
about 2 units tall, its border 1.22 across the temples), scaled by the rest mask's own
border.

The head is coloured from the photo (:func:`head_colours`), as a band of colours a
target (:func:`head_band`, one texel a vertex): the first ring takes the photo's own
colour at the mask's edge (the skin's where the fitted border lies past the face, on
the background), the second the photo's just beyond it over the forehead
(where that is not the background: like any colour the photo shows far beyond the
border, over the top and the sides), and the rings behind blend to
the hair's colour (the photo above the forehead, neither background nor skin; the skin's
where there is none: a bald head) over the top, the sides from the ears up
(:data:`HAIRLINE`) and the back, and to the skin's below the ears (the jaw's underside,
the throat, the side of the neck), whose columns turn to the hair of the back of the
head only behind the neck (:data:`NAPE`); the neck runs from the skin in the jaw's
shadow (:data:`NECK_SHADOW`) through the skin's to the photo's below the chin (clothes,
or more neck); each ear takes the photo's colour beside the face at its
height where that is skin (a frontal photo shows the ears there), else the skin's a
little redder (the views darken its bowl); the hair's where the photo shows hair there (the
ear is under it). The views light it by its own normals. The front view does not
draw the head: it composites the mask into the photo, which has its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np

from ..model.vertices import MOUTH_LOOP
from .cpu import rasterize, sample_bilinear

__all__ = ["border_loop", "head_mesh", "split_ears", "ear_shading", "head_colours",
           "collar_fill", "COLLAR_DISTANCE", "COLLAR_SHADE",
           "head_band", "HeadMesh", "HeadColours", "ear_grid", "SKULL", "NECK", "NECK_SHADOW",
           "HAIRLINE", "NAPE", "RINGS",
           "BAND_CELL", "EAR", "EAR_RINGS", "EAR_RELIEF", "EAR_COLUMNS", "EAR_SPREAD",
           "EAR_TINT", "EAR_SHADE"]

#: The skull: an ellipsoid's centre and radii (model units, the mean shape's: the
#: mask's border runs over its front; its back 1.5 units behind the face).
SKULL = ((0.0, 0.25, -0.55), (0.62, 1.2, 0.98))
#: The neck: centre (x, z), radii (x, z), and the heights of its tube's rings: its top
#: inside the skull, a ring below the jaw (the tube leaves the skull between the two,
#: at about -0.63 at the sides, -0.78 at the front and -0.84 at the back), its foot.
NECK = ((0.0, -0.5), (0.42, 0.46), (-0.5, -1.2, -2.2))
#: The neck's top ring is the skin darkened by this much: the neck under the jaw, in
#: its shadow.
NECK_SHADOW = 0.25
#: Where along the way from the border to the back of the head each ring lies.
RINGS = (0.0, 0.08, 0.25, 0.45, 0.7, 1.0)
#: An ear (the mean shape's, model units: the mask is 1.91 units from chin to
#: forehead, an ear about a third of that): its middle's height and depth (``y, z``:
#: between the eyes' and the nose's height, 0.8 behind the eyes' outer corners), half
#: its length and width, how far it leans back (degrees from upright) and how far its
#: rim stands off the skull at the back.
EAR = ((0.04, -0.92), (0.33, 0.18), 18.0, 0.13)
#: The ear's rings, as fractions of the way from its middle to its outline, and how far
#: each stands off, as a fraction of the rim's (the bowl low, the antihelix, the helix
#: highest, its edge rolled over).
EAR_RINGS = (0.0, 0.35, 0.62, 0.84, 1.0)
EAR_RELIEF = (0.15, 0.08, 0.55, 1.0, 0.7)
#: Columns of the ear's outline.
EAR_COLUMNS = 16
#: How far around the ear (degrees, seen from the skull's centre) the skull's vertices
#: are looked at for where its surface lies (:func:`ear_grid`).
EAR_SPREAD = 35.0
#: Columns of the neck's tube.
NECK_COLUMNS = 16
#: How far beyond the border the photo is looked at, fractions of the face's height in
#: it: the second ring's colour, the hair's (from above the forehead) and the neck's
#: (below the chin).
EDGE_REACH, HAIR_REACH, NECK_REACH = 0.03, (0.02, 0.16), (0.08, 0.3)
#: Where a photo cut off above the brows shows the hair: beyond the border points whose
#: outward direction is this far up (between the ears and the forehead).
TEMPLE_UP = (0.2, 0.6)
#: A sample counts as background within this RGB distance of any colour seen far from
#: the face (:data:`FAR_REACH`), as skin within this distance of the face's median
#: chroma (colour over its sum: a lit forehead is skin too).
BACKGROUND_DISTANCE, SKIN_CHROMA = 35.0, 0.06
#: How far inside the border ring 0 looks for the face where the photo at the border
#: is the background or off the photo, a fraction of the face's height in it.
INWARD_REACH = 0.2
#: A colour is the clothes (a collar, a turtleneck the fitted jaw runs over) within this
#: RGB distance of the photo's colour below the chin, and unlike the skin's hue
#: (:data:`SKIN_CHROMA`): the head's first ring and the mask's texture take the skin
#: there (:func:`collar_fill`); a beard or shadow on skin is kept.
COLLAR_DISTANCE = 35.0
#: The skin pulled down over a collar darkens by this much at the mask's lower edge
#: (the jaw's underside, in shadow).
COLLAR_SHADE = 0.15
#: Texels a vertex's colour takes in the band: one, at whose centre its texture
#: coordinate lies, so that the renderers' bilinear sampling blends neighbours smoothly.
BAND_CELL = 1
#: The hairline at the sides of the head, as the outward direction's up component of
#: the mask's border columns: below the first their paths back are skin (the jaw's
#: underside, the side of the neck under the ear), above the second hair, blended
#: between (the border's columns beside the ears lie at about 0.3 up, those at the jaw's
#: angle at about -0.3).
HAIRLINE = (-0.2, 0.25)
#: How late the skin's columns turn to the hair of the back of the head: at ring
#: fraction ``w`` their hair share is ``w ** (1 + NAPE (1 - s))``, ``s`` their share of
#: the side's hair (:data:`HAIRLINE`): the hair starts behind the neck, at the nape.
NAPE = 4.0
#: Where the background is looked at: this far beyond the border (fractions of the
#: face's height), over the top and the sides.
FAR_REACH = 0.5


def border_loop(triangles: np.ndarray) -> tuple[int, ...]:
    """The mask's outer border: its longest loop of edges in one triangle only, in order
    (found once a mesh: the views ask every frame)."""
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    return _border_loop(tri.tobytes(), len(tri))


@cache
def _border_loop(triangles: bytes, n: int) -> tuple[int, ...]:
    tri = np.frombuffer(triangles, np.int64).reshape(n, 3)
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    keys, counts = np.unique(edges, axis=0, return_counts=True)
    neighbours: dict[int, list[int]] = {}
    for a, b in keys[counts == 1]:
        neighbours.setdefault(int(a), []).append(int(b))
        neighbours.setdefault(int(b), []).append(int(a))
    loops: list[list[int]] = []
    seen: set[int] = set()
    for start in neighbours:
        if start in seen:
            continue
        loop, previous, current = [start], None, start
        seen.add(start)
        while True:
            ahead = [n for n in neighbours[current] if n != previous and n not in seen]
            if not ahead:
                break
            previous, current = current, ahead[0]
            loop.append(current)
            seen.add(current)
        loops.append(loop)
    longest = max(loops, key=len)
    return tuple(longest)


@dataclass(frozen=True, eq=False)
class HeadMesh:
    """The skull and neck.

    Attributes
    ----------
    vertices : (H, 3) ndarray
        Model coordinates: the skull's grid (``len(RINGS)`` rings of ``m + 1`` columns,
        ``m`` the border's length, row by row), then the neck's (``len(NECK[2])``
        rings of ``NECK_COLUMNS + 1``, top to foot).
    triangles : (T, 3) ndarray of int64
        Into ``vertices``, wound outwards (the normal ``(b - a) x (c - a)`` points away
        from the skull's centre, or the neck's axis).
    cell : (H, 2) ndarray of int64
        Each vertex's (column, row) in :func:`head_band`.

    The ears follow the neck: ``len(EAR_RINGS)`` rings of ``EAR_COLUMNS + 1`` each, the
    subject's left ear first.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    cell: np.ndarray


def _slerp(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """(..., 3) unit vectors ``t`` of the way from ``a`` (..., 3) to ``b`` (3,)."""
    cos = np.clip((a * b).sum(axis=-1, keepdims=True), -1.0, 1.0)
    angle = np.arccos(cos)
    sin = np.maximum(np.sin(angle), 1e-9)
    out = (np.sin((1 - t) * angle) * a + np.sin(t * angle) * b) / sin
    return np.where(sin > 1e-6, out, b if t >= 0.5 else a)


def _grid(columns: int, rows: int, first: int) -> np.ndarray:
    """(2 (rows - 1) (columns - 1), 3) the triangles of a grid of vertices, row by row."""
    j, i = np.meshgrid(np.arange(rows - 1), np.arange(columns - 1), indexing="ij")
    a = (first + j * columns + i).reshape(-1, 1)
    quads = np.concatenate([a, a + 1, a + 1 + columns, a, a + 1 + columns, a + columns],
                           axis=1)
    return quads.reshape(-1, 3).astype(np.int64)


@lru_cache(maxsize=16)
def _ears(key: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Both ears of a head (:func:`ear_grid`), from the bytes of its skull's centre,
    radii and size (3 each) and its fixed rings' vertices: made once a target (the
    views ask every frame)."""
    values = np.frombuffer(key, np.float64)
    centre, radii, k, fixed = values[:3], values[3:6], values[6:9], values[9:].reshape(-1, 3)
    left, right = (ear_grid(centre, radii, k, side, fixed) for side in (1.0, -1.0))
    left.setflags(write=False)
    right.setflags(write=False)
    return left, right


@cache
def _ear_fans() -> np.ndarray:
    """(T, 3) an ear's triangles, its first vertex index 0: the middle ring welded into
    its first vertex, so that its normal is the whole fan's."""
    fan = _grid(EAR_COLUMNS + 1, len(EAR_RINGS), 0)
    fan[fan < EAR_COLUMNS + 1] = 0
    fan.setflags(write=False)
    return fan


def ear_grid(centre: np.ndarray, radii: np.ndarray, k: np.ndarray, side: float,
             skull: np.ndarray | None = None) -> np.ndarray:
    """(len(EAR_RINGS), EAR_COLUMNS + 1, 3) one ear's vertices on a skull.

    Parameters
    ----------
    centre, radii : (3,) ndarray
        The skull's ellipsoid, model units.
    k : (3,) ndarray
        The head's size over the mean shape's, per axis.
    side : {1.0, -1.0}
        The subject's left (+x) or right ear.
    skull : (N, 3) ndarray, optional
        The skull's vertices: the ear stands on the ellipsoid grown to the farthest of
        them within :data:`EAR_SPREAD` degrees of it (the first rings keep the border's
        distance, outside the ellipsoid), so that no facet cuts into it.
    """
    (y, z), (half_length, half_width), lean, rim = EAR
    middle = np.array([0.0, y * k[1], z * k[2]])
    # Onto the skull's surface, at the ear's height and depth.
    q = ((middle - centre) / radii)[1:]
    middle[0] = side * radii[0] * np.sqrt(max(1.0 - float(q @ q), 0.05))
    if skull is not None:
        n = (np.asarray(skull, dtype=np.float64) - centre) / radii
        reach = np.linalg.norm(n, axis=1)
        towards = (middle - centre) / radii
        near = n @ towards > np.cos(np.radians(EAR_SPREAD)) * reach * np.linalg.norm(towards)
        grow = max(1.0, float(reach[near].max())) if near.any() else 1.0
        middle = centre + (middle - centre) * grow
    normal = (middle - centre) / radii ** 2
    normal /= np.linalg.norm(normal)
    a = np.radians(lean)
    up = np.array([0.0, np.cos(a), -np.sin(a)])  # the top leans back
    up -= (up @ normal) * normal
    up /= np.linalg.norm(up)
    back = np.cross(normal, up)
    if back[2] > 0:  # towards the back of the head
        back = -back
    theta = np.linspace(0.0, 2 * np.pi, EAR_COLUMNS + 1)
    along, across = np.cos(theta), np.sin(theta)  # up the ear, and towards its back
    # Wider at the top than at the lobe; standing off most at the back.
    width = half_width * k[2] * (1.0 + 0.18 * along)
    stand = rim * k[0] * (0.35 + 0.65 * np.clip(0.5 + 0.5 * across, 0.0, 1.0))
    rings = []
    for r, relief in zip(EAR_RINGS, EAR_RELIEF, strict=True):
        offset = ((r * half_length * k[1] * along)[:, None] * up
                  + (r * width * across)[:, None] * back)
        rings.append(middle + offset + (relief * stand)[:, None] * normal)
    return np.stack(rings)


def head_mesh(g: np.ndarray, rest: np.ndarray, triangles: np.ndarray) -> HeadMesh:
    """The skull and neck behind an animated mask.

    Parameters
    ----------
    g : (V, 3) array_like
        The animated mask, model coordinates.
    rest : (V, 3) array_like
        The target's rest mask: it sizes the head and holds its fixed part.
    triangles : (T, 3) array_like of int
        The mask's, consistently wound.

    Returns
    -------
    HeadMesh
    """
    g = np.asarray(g, dtype=np.float64)
    rest = np.asarray(rest, dtype=np.float64)
    border = list(border_loop(triangles))
    b = rest[border]
    k = np.array([np.ptp(b[:, 0]) / 1.22, np.ptp(b[:, 1]) / 1.91, np.ptp(b[:, 0]) / 1.22])
    centre, radii = np.array(SKULL[0]) * k, np.array(SKULL[1]) * k
    n = (b - centre) / radii
    r0 = np.linalg.norm(n, axis=1, keepdims=True)
    d0 = n / r0
    back = np.array([0.0, 0.0, -1.0])
    rings = [g[border]]
    for t in RINGS[1:]:
        # The first rings keep the border's distance (they stay behind the face); the
        # path then eases out onto the ellipsoid.
        u = min(1.0, max(0.0, (t - RINGS[1]) / 0.4))
        grow = u * u * (3 - 2 * u)
        rings.append(centre + radii * _slerp(d0, back, t) * (r0 + (1 - r0) * grow))
    m = len(border)
    skull = np.concatenate([np.concatenate([ring, ring[:1]]) for ring in rings])
    tris = [_grid(m + 1, len(RINGS), 0)]
    (cx, cz), (rx, rz), heights = NECK
    s = np.linspace(0, 2 * np.pi, NECK_COLUMNS + 1)
    tube = [np.column_stack([cx * k[0] + rx * k[0] * np.sin(s),
                             np.full(len(s), centre[1] + (y - SKULL[0][1]) * k[1]),
                             cz * k[2] + rz * k[2] * np.cos(s)]) for y in heights]
    first = len(skull)
    tris.append(_grid(NECK_COLUMNS + 1, len(heights), first))
    fixed = np.concatenate(rings[1:])  # the rings fixed to the rest mask
    ears = _ears(np.concatenate([centre, radii, k, fixed.reshape(-1)]).tobytes())
    ear_first = first + len(heights) * (NECK_COLUMNS + 1)
    ear_size = len(EAR_RINGS) * (EAR_COLUMNS + 1)
    tris += [_ear_fans() + ear_first + e * ear_size for e in range(2)]
    vertices = np.concatenate([skull, *tube, *(ear.reshape(-1, 3) for ear in ears)])
    tri = np.concatenate(tris)
    # Wind every triangle outwards: away from the skull's centre, or the neck's axis;
    # an ear's away from the head's middle plane (x = 0).
    a, b3, c = (vertices[tri[:, i]] for i in range(3))
    normal = np.cross(b3 - a, c - a)
    middle = (a + b3 + c) / 3
    neck = np.asarray(((tri >= first) & (tri < ear_first)).all(axis=1))[:, None]
    axis = np.where(neck, np.column_stack([np.full(len(tri), cx * k[0]), middle[:, 1],
                                           np.full(len(tri), cz * k[2])]), centre)
    ear = np.asarray((tri >= ear_first).all(axis=1))
    axis[ear] = middle[ear] * [0.0, 1.0, 1.0]
    inward = np.einsum("ij,ij->i", normal, middle - axis) < 0
    tri[inward] = tri[inward][:, [0, 2, 1]]
    # A ring collapsed to a point (the back pole) leaves slivers of no area: drop them.
    a, b3, c = (vertices[tri[:, i]] for i in range(3))
    tri = tri[np.linalg.norm(np.cross(b3 - a, c - a), axis=1) > 1e-12]
    skull_cells = np.stack(np.meshgrid(np.arange(m + 1), np.arange(len(RINGS))), -1)
    neck_cells = np.stack(np.meshgrid(np.arange(NECK_COLUMNS + 1),
                                      len(RINGS) + np.arange(len(heights))), -1)
    ear_cells = np.stack(np.meshgrid(np.arange(EAR_COLUMNS + 1),
                                     len(RINGS) + len(heights)
                                     + np.arange(2 * len(EAR_RINGS))), -1)
    cell = np.concatenate([skull_cells.reshape(-1, 2), neck_cells.reshape(-1, 2),
                           ear_cells.reshape(-1, 2)])
    return HeadMesh(vertices, tri, cell)


def ear_shading() -> np.ndarray:
    """(len(EAR_RINGS) * (EAR_COLUMNS + 1),) how much an ear's vertices are darkened
    (:data:`EAR_SHADE`, ring by ring: its bowl in shadow), over the light. A factor of
    the shading, not of the colour: the renderers interpolate it alike, where a step of
    colour between neighbouring texels of the band is sampled a little differently."""
    return np.repeat(np.asarray(EAR_SHADE, dtype=np.float64), EAR_COLUMNS + 1)


def split_ears(head: HeadMesh, rotation: np.ndarray) -> tuple[HeadMesh, HeadMesh]:
    """The head without its ears, and the ear that faces a view turned by ``rotation``.

    The head is drawn at half the view's resolution (its colours are smooth) and the face
    over it; an ear is a small shape of sharp edges, drawn at the view's resolution in a
    pass of its own, over the skull and under the face. The far ear, on the far side of
    the skull, is left out.

    Parameters
    ----------
    head : HeadMesh
    rotation : (3, 3) array_like
        Model axes to the view's (z towards the viewer).

    Returns
    -------
    skull, ear : HeadMesh
        Each with its own vertices, triangles indexing them and band cells.
    """
    size = len(EAR_RINGS) * (EAR_COLUMNS + 1)
    first = len(head.vertices) - 2 * size
    turned = np.asarray(rotation, dtype=np.float64) @ np.array([1.0, 0.0, 0.0])
    e = 0 if turned[2] >= 0 else 1  # the subject's left ear (+x) faces the viewer
    start = first + e * size
    tri = head.triangles
    skull = HeadMesh(head.vertices[:first], tri[(tri < first).all(axis=1)], head.cell[:first])
    mine = ((tri >= start) & (tri < start + size)).all(axis=1)
    ear = HeadMesh(head.vertices[start:start + size], tri[mine] - start,
                   head.cell[start:start + size])
    return skull, ear


@dataclass(frozen=True, eq=False)
class HeadColours:
    """The colours of a target's head, RGB 0..255.

    Attributes
    ----------
    skull : (len(RINGS), m + 1, 3) ndarray
        Each skull vertex's, ring by ring.
    neck : (len(NECK[2]), NECK_COLUMNS + 1, 3) ndarray
        The neck's rings', top to foot: the skin in the jaw's shadow
        (:data:`NECK_SHADOW`), the skin, the photo's below the chin (``neck[-1]``: the
        clothes, or more neck).
    skin, hair : (3,) ndarray
        The face's median colour and the hair's (the skin's on a bald head).
    ears : (2, len(EAR_RINGS), EAR_COLUMNS + 1, 3) ndarray
        Each ear's vertices', the subject's left ear first (one colour an ear: the
        views shade it, :func:`ear_shading`).
    """

    skull: np.ndarray
    neck: np.ndarray
    skin: np.ndarray
    hair: np.ndarray
    ears: np.ndarray


def _colours_at(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    h, w = image.shape[:2]
    return sample_bilinear(image, np.clip(points, 0, [w - 1, h - 1])).astype(np.float64)


def _inside(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N,) bool: which of ``points`` (..., 2) lie inside the photo."""
    h, w = image.shape[:2]
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return np.asarray(((p >= 0) & (p <= [w - 1, h - 1])).all(axis=1))


def _unlike(colours: np.ndarray, others: np.ndarray, distance: float) -> np.ndarray:
    """(N,) bool: colours farther than ``distance`` from every one of ``others`` (M, 3)."""
    if not len(others):
        return np.ones(len(colours), bool)
    d = np.linalg.norm(colours[:, None] - others[None], axis=-1)
    return d.min(axis=1) > distance


def _chroma(colours: np.ndarray) -> np.ndarray:
    """(N, 3) colours over their sum: their hue and saturation, not their brightness."""
    c = np.asarray(colours, dtype=np.float64)
    return c / np.maximum(c.sum(axis=-1, keepdims=True), 1.0)


def _hue_distance(colours: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """(...,) how far colours (..., 3) are from the skin's chroma, whatever the light."""
    return np.linalg.norm(_chroma(colours) - _chroma(skin), axis=-1)


def _skin_hued(colours: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """(...,) bool: colours (..., 3) of the skin's hue (within :data:`SKIN_CHROMA` of its
    chroma), whatever the light on them."""
    return _hue_distance(colours, skin) <= SKIN_CHROMA


def _region_colour(image: np.ndarray, points: np.ndarray, background: np.ndarray,
                   skin: np.ndarray | None) -> np.ndarray | None:
    """The median colour of the samples at ``points`` inside the photo that are neither
    background nor (given) skin; None when fewer than a tenth of them are (a photo cut
    off above the brows shows no hair: its top row is the forehead)."""
    points = points.reshape(-1, 2)
    c = _colours_at(image, points)
    keep = _inside(image, points) & _unlike(c, background, BACKGROUND_DISTANCE)
    if skin is not None:  # skin by its hue, whatever the light on it
        keep &= ~_skin_hued(c, skin)
    return np.median(c[keep], axis=0) if keep.sum() >= max(3, 0.1 * len(c)) else None


#: Beside and below the face (the border's outward direction below this far up), a
#: colour this far from the skin's chroma that is not dark (its mean RGB above
#: FOREIGN_DARK) is not the head's but what is behind it (a car's window, a wall): the
#: skin inside is taken there. Dark ones stay (a beard, hair, shadow).
FOREIGN_UP, FOREIGN_CHROMA, FOREIGN_DARK = 0.5, 0.15, 80.0


def _foreign(colours: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """(...,) bool: colours (..., 3) far from the skin's hue and not dark (see
    :data:`FOREIGN_CHROMA`)."""
    c = np.asarray(colours, dtype=np.float64)
    return (_hue_distance(c, skin) > FOREIGN_CHROMA) & (c.mean(axis=-1) > FOREIGN_DARK)


#: Where an ear's colour is looked for beside the face: border points whose outward
#: direction is within this of sideways (``|up|``), from this far to that far beyond
#: them (fractions of the face's height).
EAR_SIDE, EAR_REACH = 0.35, (0.02, 0.1)
#: An ear seen as skin when this share of those samples is; under the hair when this
#: share is neither background nor skin and their median is the hair's colour (within
#: :data:`BACKGROUND_DISTANCE`).
EAR_SKIN_SHARE, EAR_HAIR_SHARE = 0.3, 0.5
#: An ear the photo does not show takes the skin's colour times this (a little redder),
#: and each of its rings is shaded by these (its bowl in shadow, :func:`ear_shading`).
EAR_TINT = (1.02, 0.94, 0.92)
#: ... in full from this saturation of the skin on (``(max - min) / max`` of its RGB; the
#: shared photos' skins are 0.2 to 0.5), less below it, none on a grey photo.
TINT_SATURATION = 0.2
EAR_SHADE = (0.72, 0.78, 0.95, 1.0, 0.92)


def _tinted(skin: np.ndarray) -> np.ndarray:
    """(3,) the skin's colour as an ear the photo does not show: times :data:`EAR_TINT`
    by as much as the skin has colour (its saturation over :data:`TINT_SATURATION`): a
    grey photo's ears stay grey."""
    skin = np.asarray(skin, dtype=np.float64)
    saturation = float((skin.max() - skin.min()) / max(float(skin.max()), 1.0))
    share = min(1.0, saturation / TINT_SATURATION)
    return skin * (1.0 + share * (np.array(EAR_TINT) - 1.0))


def _ear_colour(image: np.ndarray, edge: np.ndarray, out: np.ndarray, height: float,
                background: np.ndarray, skin: np.ndarray, hair: np.ndarray
                ) -> np.ndarray:
    """(3,) an ear's colour from the photo beside the face at the given border points."""
    if not len(edge):
        return _tinted(skin)
    steps = np.linspace(*EAR_REACH, 5)[None, :, None]
    points = (edge[:, None] + out[:, None] * steps * height).reshape(-1, 2)
    inside = _inside(image, points)
    c = _colours_at(image, points)
    seen = inside & _unlike(c, background, BACKGROUND_DISTANCE)
    skin_like = seen & _skin_hued(c, skin)
    if skin_like.mean() >= EAR_SKIN_SHARE:
        return np.median(c[skin_like], axis=0)
    other = seen & ~skin_like
    if other.mean() >= EAR_HAIR_SHARE and \
            np.linalg.norm(np.median(c[other], axis=0) - hair) <= BACKGROUND_DISTANCE:
        return hair
    return _tinted(skin)


def _collar(colours: np.ndarray, clothes: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """(...,) bool: colours (..., 3) of the clothes below the chin (within
    :data:`COLLAR_DISTANCE`) and unlike the skin's hue (a beard, or shadow on skin, is
    kept)."""
    c = np.asarray(colours, dtype=np.float64)
    return ((np.linalg.norm(c - clothes, axis=-1) < COLLAR_DISTANCE)
            & ~_skin_hued(c, skin))


def _inward(image: np.ndarray, edge: np.ndarray, out: np.ndarray, height: float,
            background: np.ndarray, skin: np.ndarray,
            clothes: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) the photo at each border point, or, where that is background, off the
    photo, beside or below the face a colour foreign to it (:func:`_foreign`) or (given
    ``clothes``) a collar (:func:`_collar`), at the first point inward
    (up to :data:`INWARD_REACH` of the face's height) that is skin (by its hue, as
    :data:`SKIN_CHROMA`); ``skin`` where none is."""
    steps = np.linspace(0.0, INWARD_REACH, 11)
    points = edge[:, None] - steps[None, :, None] * height * out[:, None]  # (N, S, 2)
    inside = _inside(image, points).reshape(points.shape[:2])
    colours = _colours_at(image, points.reshape(-1, 2)).reshape(*points.shape[:2], 3)
    flat = colours.reshape(-1, 3)
    seen = inside & _unlike(flat, background, BACKGROUND_DISTANCE).reshape(inside.shape)
    skin_like = _skin_hued(flat, skin).reshape(inside.shape)
    if clothes is not None:
        seen &= ~_collar(flat, clothes, skin).reshape(inside.shape)
    low = -out[:, 1] < FOREIGN_UP  # y is down in the photo
    seen &= ~(low[:, None] & _foreign(flat, skin).reshape(inside.shape))
    # The photo at the border where it shows something; else the skin nearest inside.
    good = np.where(seen[:, :1], seen, seen & skin_like)
    first = good.argmax(axis=1)
    found = good.any(axis=1)
    chosen = colours[np.arange(len(edge)), first]
    return np.where(found[:, None], chosen, skin)


def head_colours(image: np.ndarray, uv: np.ndarray, triangles: np.ndarray) -> HeadColours:
    """The head's colours for a photo and its fitted mask (see the module's notes).

    Parameters
    ----------
    image : (h, w, 3) array_like
        The target photo.
    uv : (V, 2) array_like
        The mask's vertices in it (``Target.uv``).
    triangles : (T, 3) array_like of int
        The mask's.
    """
    img = np.asarray(image)
    uv = np.asarray(uv, dtype=np.float64)
    border = list(border_loop(triangles))
    edge = uv[border]
    centre = uv.mean(axis=0)
    height = float(np.ptp(uv[:, 1]))
    out = edge - centre
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
    up = -out[:, 1]  # y is down in the photo
    h, w = img.shape[:2]
    far = edge[up > -0.3, None] + out[up > -0.3, None] * (
        np.linspace(0.5, 1.0, 3)[None, :, None] * FAR_REACH * height)
    background = _colours_at(img, far.reshape(-1, 2))  # clipped to the photo's edges
    skin = np.median(_colours_at(img, uv), axis=0)
    # Hair: above the forehead; the neck: below the chin.
    top = edge[up > 0.5]
    steps = np.linspace(*HAIR_REACH, 8)[None, :, None]
    above = top[:, None] + out[up > 0.5][:, None] * steps * height
    hair = _region_colour(img, above, background, skin)
    if hair is None and not _inside(img, above).mean() >= 0.5:
        # A photo cut off above the brows: the hair it shows is beside the temples
        # (what lies far from the face there is the hair too, not a backdrop).
        sides = (up > TEMPLE_UP[0]) & (up <= TEMPLE_UP[1])
        hair = _region_colour(img, edge[sides, None] + out[sides, None] * steps * height,
                              np.zeros((0, 3)), skin)
    hair = 0.95 * skin if hair is None else hair
    chin = edge[int(np.argmax(edge[:, 1]))]
    below = chin + np.column_stack([np.linspace(-0.1, 0.1, 5).repeat(6) * height,
                                    np.tile(np.linspace(*NECK_REACH, 6), 5) * height])
    clothes = _region_colour(img, below, background, None)
    clothes = 0.85 * skin if clothes is None else clothes
    # Ring 0: the photo at the mask's edge; where that is the background or past the
    # photo's edge (the border can lie beyond the face), the face's own skin nearest it
    # inside (what the mask shows there); ring 1: just beyond, unless background.
    ring0 = _inward(img, edge, out, height, background, skin, clothes)
    beyond = _colours_at(img, edge + out * EDGE_REACH * height)
    # (over the top only: beside the cheeks a photo shows ears, hair or the backdrop)
    keep = _unlike(beyond, background, BACKGROUND_DISTANCE) & (up > 0.5)
    ring1 = np.where(keep[:, None], beyond, ring0)
    # Behind: hair over the top and the sides from the ears up, skin below them (the
    # jaw's underside, the throat, the side of the neck under the ear), by the column's
    # height; the back of the head is hair, which the skin's columns reach only
    # behind the neck (the nape).
    side = np.clip((up - HAIRLINE[0]) / (HAIRLINE[1] - HAIRLINE[0]), 0.0, 1.0)[:, None]
    target = hair * side + skin * (1 - side)
    rows = [ring0, ring1]
    for t in RINGS[2:]:
        w = (t - RINGS[1]) / (RINGS[-1] - RINGS[1])
        h = w ** (1.0 + NAPE * (1 - side))
        behind = target * (1 - h) + hair * h
        rows.append(ring1 * (1 - min(1.0, 2.5 * w)) + behind * min(1.0, 2.5 * w))
    skull = np.stack([np.concatenate([r, r[:1]]) for r in rows])
    neck = np.stack([np.broadcast_to(c, (NECK_COLUMNS + 1, 3))
                     for c in ((1 - NECK_SHADOW) * skin, 0.9 * skin, clothes)])
    # The ears: the subject's left one beside the image's right of the face; one colour
    # each (the views shade its bowl, :func:`ear_shading`).
    sideways = np.abs(up) < EAR_SIDE
    ears = np.zeros((2, len(EAR_RINGS), EAR_COLUMNS + 1, 3))
    for e, right_of_image in enumerate((True, False)):
        mine = sideways & ((out[:, 0] > 0) == right_of_image)
        colour = _ear_colour(img, edge[mine], out[mine], height, background, skin, hair)
        ears[e] = colour
    return HeadColours(skull=skull, neck=np.array(neck), skin=skin, hair=hair, ears=ears)


def collar_fill(image: np.ndarray, uv: np.ndarray, triangles: np.ndarray,
                colours: HeadColours) -> np.ndarray:
    """The photo with the clothes the mask's jaw lies on painted over with skin.

    A fitted mask's lower border can run over a collar or a turtleneck (audrey.jpg):
    from the front the view composites into the photo, which shows the same there, but
    a turned view sees the jaw's underside, black. In each column of the mask below the
    mouth, the run of pixels like the clothes (:data:`COLLAR_DISTANCE` of
    ``colours.neck[-1]``, the photo below the chin) that reaches the mask's lower edge
    takes the colour just above it (the skin at the chin's edge, smoothed across the
    columns), darkening by :data:`COLLAR_SHADE` towards the edge.

    Parameters
    ----------
    image : (h, w, 3) array_like
        The photo (any dtype; the result is float32).
    uv : (V, 2) array_like
        The mask's vertices in it, pixels.
    triangles : (T, 3) array_like of int
    colours : HeadColours
        :func:`head_colours` of the photo.

    Returns
    -------
    (h, w, 3) ndarray of float32
        A copy (the photo itself where no collar is found).
    """
    out = np.array(image, dtype=np.float32)
    uv = np.asarray(uv, dtype=np.float64)
    h, w = out.shape[:2]
    top = float(uv[list(MOUTH_LOOP), 1].max())
    x0, y0 = int(max(0, np.floor(uv[:, 0].min()))), int(max(0, np.ceil(top)))
    x1, y1 = int(min(w, np.ceil(uv[:, 0].max()) + 1)), int(min(h, np.ceil(uv[:, 1].max()) + 1))
    if x1 - x0 < 3 or y1 - y0 < 3:
        return out
    screen = np.column_stack([uv - [x0, y0], np.zeros(len(uv))])
    inside = rasterize(screen, np.asarray(triangles), x1 - x0, y1 - y0,
                       cull_back=False).triangle >= 0
    view = out[y0:y1, x0:x1]
    skin = colours.skin
    collar = _collar(view, colours.neck[-1, 0], skin) & inside
    # The run that reaches the mask's lower edge in each column: collar (or outside)
    # from the edge up.
    from_edge = np.cumprod((collar | ~inside)[::-1], axis=0)[::-1].astype(bool) & inside
    columns = np.flatnonzero(from_edge.any(axis=0) & inside.any(axis=0))
    if not len(columns):
        return out
    starts = from_edge[:, columns].argmax(axis=0)  # the run's first row
    ends = inside.shape[0] - 1 - inside[::-1, columns].argmax(axis=0)  # the edge's
    above = np.clip(starts - 1, 0, None)
    reference = np.where(((starts > 0) & inside[above, columns])[:, None],
                         view[above, columns], skin)
    # Smooth across the columns (a stray dark pixel above a run leaves no streak).
    k = max(1, (x1 - x0) // 40)
    kernel = np.ones(2 * k + 1) / (2 * k + 1)
    padded = np.pad(reference, ((k, k), (0, 0)), mode="edge")
    reference = np.stack([np.convolve(padded[:, c], kernel, mode="valid")
                          for c in range(3)], axis=1)
    rows = np.arange(inside.shape[0])[:, None]
    depth = np.clip((rows - starts) / np.maximum(ends - starts, 1), 0.0, 1.0)
    fill = reference[None] * (1.0 - COLLAR_SHADE * depth)[..., None]  # (rows, n, 3)
    mine = from_edge[:, columns]
    part = view[:, columns]
    part[mine] = fill[mine]
    view[:, columns] = part
    return out


def head_band(colours: HeadColours) -> np.ndarray:
    """(rows * BAND_CELL, columns * BAND_CELL, 3) float32: a block of texels a vertex, the
    skull's rings, the neck's, then the ears' (:attr:`HeadMesh.cell` indexes it)."""
    ears = colours.ears.reshape(-1, *colours.ears.shape[2:])
    m = max(colours.skull.shape[1], colours.neck.shape[1], ears.shape[1])
    rows = colours.skull.shape[0]
    necks = len(colours.neck)
    band = np.zeros((rows + necks + len(ears), m, 3))
    band[:rows, :colours.skull.shape[1]] = colours.skull
    band[rows:rows + necks, :colours.neck.shape[1]] = colours.neck
    band[rows + necks:, :ears.shape[1]] = ears
    return np.repeat(np.repeat(band, BAND_CELL, axis=0), BAND_CELL, axis=1).astype(np.float32)
