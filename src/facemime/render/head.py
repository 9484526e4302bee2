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
where there is none: a bald head) over the top, the sides and the back, and to the
skin's under the jaw; the neck runs from the skin's to the photo's below the chin
(clothes, or more neck). The views light it by its own normals. The front view does not
draw the head: it composites the mask into the photo, which has its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from .cpu import sample_bilinear

__all__ = ["border_loop", "head_mesh", "head_colours", "head_band", "HeadMesh",
           "HeadColours", "SKULL", "NECK", "RINGS", "BAND_CELL"]

#: The skull: an ellipsoid's centre and radii (model units, the mean shape's: the
#: mask's border runs over its front; its back 1.5 units behind the face).
SKULL = ((0.0, 0.25, -0.55), (0.62, 1.2, 0.98))
#: The neck: centre (x, z), radii (x, z), and the heights its tube runs between.
NECK = ((0.0, -0.5), (0.42, 0.46), (-0.5, -2.2))
#: Where along the way from the border to the back of the head each ring lies.
RINGS = (0.0, 0.08, 0.25, 0.45, 0.7, 1.0)
#: Columns of the neck's tube.
NECK_COLUMNS = 16
#: How far beyond the border the photo is looked at, fractions of the face's height in
#: it: the second ring's colour, the hair's (from above the forehead) and the neck's
#: (below the chin).
EDGE_REACH, HAIR_REACH, NECK_REACH = 0.03, (0.02, 0.16), (0.08, 0.3)
#: A sample counts as background within this RGB distance of any colour seen far from
#: the face (:data:`FAR_REACH`), as skin within this distance of the face's median
#: chroma (colour over its sum: a lit forehead is skin too).
BACKGROUND_DISTANCE, SKIN_CHROMA = 35.0, 0.06
#: How far inside the border ring 0 looks for the face where the photo at the border
#: is the background or off the photo, a fraction of the face's height in it.
INWARD_REACH = 0.2
#: Texels a vertex's colour takes in the band: one, at whose centre its texture
#: coordinate lies, so that the renderers' bilinear sampling blends neighbours smoothly.
BAND_CELL = 1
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
        ``m`` the border's length, row by row), then the neck's (2 rings of
        ``NECK_COLUMNS + 1``).
    triangles : (T, 3) ndarray of int64
        Into ``vertices``, wound outwards (the normal ``(b - a) x (c - a)`` points away
        from the skull's centre, or the neck's axis).
    cell : (H, 2) ndarray of int64
        Each vertex's (column, row) in :func:`head_band`.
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


def _grid(columns: int, rows: int, first: int) -> list[tuple[int, int, int]]:
    out = []
    for j in range(rows - 1):
        for i in range(columns - 1):
            a = first + j * columns + i
            out += [(a, a + 1, a + 1 + columns), (a, a + 1 + columns, a + columns)]
    return out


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
    tris = _grid(m + 1, len(RINGS), 0)
    (cx, cz), (rx, rz), (top, bottom) = NECK
    s = np.linspace(0, 2 * np.pi, NECK_COLUMNS + 1)
    tube = [np.column_stack([cx * k[0] + rx * k[0] * np.sin(s),
                             np.full(len(s), centre[1] + (y - SKULL[0][1]) * k[1]),
                             cz * k[2] + rz * k[2] * np.cos(s)]) for y in (top, bottom)]
    first = len(skull)
    tris += _grid(NECK_COLUMNS + 1, 2, first)
    vertices = np.concatenate([skull, *tube])
    tri = np.array(tris, dtype=np.int64)
    # Wind every triangle outwards: away from the skull's centre, or the neck's axis.
    a, b3, c = (vertices[tri[:, i]] for i in range(3))
    normal = np.cross(b3 - a, c - a)
    middle = (a + b3 + c) / 3
    neck = np.asarray((tri >= first).all(axis=1))[:, None]
    axis = np.where(neck, np.column_stack([np.full(len(tri), cx * k[0]), middle[:, 1],
                                           np.full(len(tri), cz * k[2])]), centre)
    inward = np.einsum("ij,ij->i", normal, middle - axis) < 0
    tri[inward] = tri[inward][:, [0, 2, 1]]
    # A ring collapsed to a point (the back pole) leaves slivers of no area: drop them.
    a, b3, c = (vertices[tri[:, i]] for i in range(3))
    tri = tri[np.linalg.norm(np.cross(b3 - a, c - a), axis=1) > 1e-12]
    skull_cells = np.stack(np.meshgrid(np.arange(m + 1), np.arange(len(RINGS))), -1)
    neck_cells = np.stack(np.meshgrid(np.arange(NECK_COLUMNS + 1),
                                      len(RINGS) + np.arange(2)), -1)
    cell = np.concatenate([skull_cells.reshape(-1, 2), neck_cells.reshape(-1, 2)])
    return HeadMesh(vertices, tri, cell)


@dataclass(frozen=True, eq=False)
class HeadColours:
    """The colours of a target's head, RGB 0..255.

    Attributes
    ----------
    skull : (len(RINGS), m + 1, 3) ndarray
        Each skull vertex's, ring by ring.
    neck : (2, NECK_COLUMNS + 1, 3) ndarray
        The neck's top and bottom rings'.
    skin, hair : (3,) ndarray
        The face's median colour and the hair's (the skin's on a bald head).
    """

    skull: np.ndarray
    neck: np.ndarray
    skin: np.ndarray
    hair: np.ndarray


def _colours_at(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    h, w = image.shape[:2]
    return sample_bilinear(image, np.clip(points, 0, [w - 1, h - 1])).astype(np.float64)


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


def _region_colour(image: np.ndarray, points: np.ndarray, background: np.ndarray,
                   skin: np.ndarray | None) -> np.ndarray | None:
    """The median colour of the samples at ``points`` that are neither background nor
    (given) skin; None when fewer than a tenth are."""
    c = _colours_at(image, points.reshape(-1, 2))
    keep = _unlike(c, background, BACKGROUND_DISTANCE)
    if skin is not None:  # skin by its hue, whatever the light on it
        keep &= np.linalg.norm(_chroma(c) - _chroma(skin[None]), axis=1) > SKIN_CHROMA
    return np.median(c[keep], axis=0) if keep.sum() >= max(3, 0.1 * len(c)) else None


def _inward(image: np.ndarray, edge: np.ndarray, out: np.ndarray, height: float,
            background: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """(N, 3) the photo at each border point, or, where that is background or off the
    photo, at the first point inward (up to :data:`INWARD_REACH` of the face's height)
    that is skin (by its hue, as :data:`SKIN_CHROMA`); ``skin`` where none is."""
    h, w = image.shape[:2]
    steps = np.linspace(0.0, INWARD_REACH, 11)
    points = edge[:, None] - steps[None, :, None] * height * out[:, None]  # (N, S, 2)
    inside = ((points >= 0) & (points <= [w - 1, h - 1])).all(axis=2)
    colours = _colours_at(image, points.reshape(-1, 2)).reshape(*points.shape[:2], 3)
    flat = colours.reshape(-1, 3)
    seen = inside & _unlike(flat, background, BACKGROUND_DISTANCE).reshape(inside.shape)
    skin_like = (np.linalg.norm(_chroma(flat) - _chroma(skin[None]), axis=1)
                 <= SKIN_CHROMA).reshape(inside.shape)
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
    hair = _region_colour(img, top[:, None] + out[up > 0.5][:, None] * steps * height,
                          background, skin)
    hair = 0.95 * skin if hair is None else hair
    chin = edge[int(np.argmax(edge[:, 1]))]
    below = chin + np.column_stack([np.linspace(-0.1, 0.1, 5).repeat(6) * height,
                                    np.tile(np.linspace(*NECK_REACH, 6), 5) * height])
    clothes = _region_colour(img, below, background, None)
    clothes = 0.85 * skin if clothes is None else clothes
    # Ring 0: the photo at the mask's edge; where that is the background or past the
    # photo's edge (the border can lie beyond the face), the face's own skin nearest it
    # inside (what the mask shows there); ring 1: just beyond, unless background.
    ring0 = _inward(img, edge, out, height, background, skin)
    beyond = _colours_at(img, edge + out * EDGE_REACH * height)
    # (over the top only: beside the cheeks a photo shows ears, hair or the backdrop)
    keep = _unlike(beyond, background, BACKGROUND_DISTANCE) & (up > 0.5)
    ring1 = np.where(keep[:, None], beyond, ring0)
    # Behind: hair over the top, sides and back, skin under the jaw, by the column's height.
    low = np.clip(-up, 0.0, 1.0)[:, None]  # 1 at the chin, 0 at the ears and above
    target = hair * (1 - low) + skin * low
    rows = [ring0, ring1]
    for t in RINGS[2:]:
        w = (t - RINGS[1]) / (RINGS[-1] - RINGS[1])
        behind = target * (1 - w) + hair * w  # the back of the head: hair
        rows.append(ring1 * (1 - min(1.0, 2.5 * w)) + behind * min(1.0, 2.5 * w))
    skull = np.stack([np.concatenate([r, r[:1]]) for r in rows])
    neck = np.stack([np.broadcast_to(0.9 * skin, (NECK_COLUMNS + 1, 3)),
                     np.broadcast_to(clothes, (NECK_COLUMNS + 1, 3))])
    return HeadColours(skull=skull, neck=np.array(neck), skin=skin, hair=hair)


def head_band(colours: HeadColours) -> np.ndarray:
    """(rows * BAND_CELL, columns * BAND_CELL, 3) float32: a block of texels a vertex, the
    skull's rings then the neck's (:attr:`HeadMesh.cell` indexes it)."""
    m = max(colours.skull.shape[1], colours.neck.shape[1])
    band = np.zeros((colours.skull.shape[0] + 2, m, 3))
    band[:colours.skull.shape[0], :colours.skull.shape[1]] = colours.skull
    band[colours.skull.shape[0]:, :colours.neck.shape[1]] = colours.neck
    return np.repeat(np.repeat(band, BAND_CELL, axis=0), BAND_CELL, axis=1).astype(np.float32)
