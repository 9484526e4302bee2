"""A vectorised numpy rasterizer: textured triangles with a z-buffer.

The CPU renderer of facemime, used where no OpenGL context can be had and as the
reference the GL renderer is checked against. Everything is whole-array numpy, so the
same inputs give bit-for-bit the same image on every run.

Screen space: x to the right and y down in pixels (pixel centres at ``i + 0.5``),
z towards the viewer (the largest z wins the depth test); orthographic projection,
so barycentric interpolation is exact. Triangles facing away from the viewer are
culled: a front face is counter-clockwise as the viewer sees it (with y up), that is
clockwise in the y-down screen. Edges are antialiased by supersampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Raster", "rasterize", "sample_bilinear", "render_textured", "render_window",
           "full_frame", "mesh_window", "coverage_mask", "coverage_fraction", "polygon_mask",
           "box_blur", "owners_in_box", "grown_mask", "Clip"]

#: What a renderer may be told to clip: ``(first, polygon)``, the triangles from index
#: ``first`` on drawn only inside ``polygon`` ((k, 2) float pixels, star-shaped: a fan
#: from its centroid), by pixel centre. The mouth's inside is clipped to the projected
#: inner-lip loop: a line of sight reaches it only through the opening, so it is seen
#: only there, whatever the fit's chin or lower lip (which it may jut out in front of)
#: and in every view.
Clip = tuple[int, np.ndarray]


@dataclass(frozen=True, eq=False)
class Raster:
    """Which triangle covers each pixel, and where in it.

    Attributes
    ----------
    triangle : (H, W) ndarray of int32
        Index of the nearest front-facing triangle at the pixel centre, -1 for none.
    bary : (H, W, 3) ndarray of float64
        Barycentric weights of the pixel centre in that triangle (0 where none).
    """

    triangle: np.ndarray
    bary: np.ndarray

    @property
    def covered(self) -> np.ndarray:
        """(H, W) bool: pixels covered by a triangle."""
        return self.triangle >= 0


@dataclass(frozen=True, eq=False)
class _Spans:
    """Row spans of triangles: the pixel columns ``c0 .. c0 + length - 1`` of ``row``.

    ``tri`` indexes the kept triangles (``ids`` maps them back); ``al`` and ``offset``
    (three arrays each, one a barycentric) give the barycentrics along the row,
    ``w_i = al[i] x + offset[i]``; depth is
    ``za x + zrow``.
    """

    ids: np.ndarray
    tri: np.ndarray
    row: np.ndarray
    c0: np.ndarray
    length: np.ndarray
    al: tuple[np.ndarray, ...]
    offset: tuple[np.ndarray, ...]
    za: np.ndarray
    zrow: np.ndarray


def _spans(screen: np.ndarray, triangles: np.ndarray, width: int, height: int,
           cull_back: bool, bands: tuple[np.ndarray, np.ndarray] | None = None
           ) -> _Spans | None:
    """Scan conversion by spans.

    For each triangle and each pixel row it crosses, the columns whose centres satisfy
    all three edge functions are found in closed form, so nothing outside a triangle
    is ever generated. None when nothing is covered. ``bands`` (first row, row past the
    last, one pair a triangle) clips each triangle to rows of its own (several images
    stacked in one); by default all of ``0 .. height - 1``.
    """
    v = np.asarray(screen, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    # Twice the signed area in the y-down screen: negative for faces towards the viewer.
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    ys = np.stack([a[:, 1], b[:, 1], c[:, 1]], axis=1)
    top, bottom = (0, height) if bands is None else bands
    y0 = np.clip(np.ceil(ys.min(axis=1) - 0.5), top, bottom).astype(np.int64)
    y1 = np.clip(np.floor(ys.max(axis=1) - 0.5), np.subtract(top, 1),
                 np.subtract(bottom, 1)).astype(np.int64)
    keep = (np.abs(area) > 1e-12) & (y1 >= y0) & np.isfinite(area)
    if cull_back:
        keep &= area < 0
    ids = np.flatnonzero(keep)
    if len(ids) == 0:
        return None
    a, b, c, inv = a[ids], b[ids], c[ids], 1.0 / area[ids]
    # w_i(x, y) = alpha_i x + beta_i y + gamma_i: the edge functions, normalised.
    alpha = np.stack([(b[:, 1] - c[:, 1]), (c[:, 1] - a[:, 1])], axis=1) * inv[:, None]
    beta = np.stack([(c[:, 0] - b[:, 0]), (a[:, 0] - c[:, 0])], axis=1) * inv[:, None]
    gamma = np.stack([b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0],
                      c[:, 0] * a[:, 1] - c[:, 1] * a[:, 0]], axis=1) * inv[:, None]
    alpha = np.column_stack([alpha, -alpha.sum(axis=1)])
    beta = np.column_stack([beta, -beta.sum(axis=1)])
    gamma = np.column_stack([gamma, 1.0 - gamma.sum(axis=1)])
    depth = np.stack([a[:, 2], b[:, 2], c[:, 2]], axis=1)
    za, zb, zg = ((m * depth).sum(axis=1) for m in (alpha, beta, gamma))
    # One entry per (triangle, row).
    rows = y1[ids] - y0[ids] + 1
    t = np.repeat(np.arange(len(ids)), rows)
    row = np.repeat(y0[ids], rows) + (np.arange(t.size) - np.repeat(np.cumsum(rows) - rows,
                                                                     rows))
    yc = row + 0.5
    # w_i = alpha_i x + offset_i along each row, column by column: gathers and
    # reductions over a short last axis are slow in numpy.
    al = tuple(alpha[:, i][t] for i in range(3))
    offset = tuple(beta[:, i][t] * yc + gamma[:, i][t] for i in range(3))
    lo = np.full(len(t), -np.inf)
    hi = np.full(len(t), np.inf)
    flat_ok = np.ones(len(t), bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for a_i, o_i in zip(al, offset, strict=True):
            bound = -o_i / a_i
            np.maximum(lo, np.where(a_i > 0, bound, -np.inf), out=lo)
            np.minimum(hi, np.where(a_i < 0, bound, np.inf), out=hi)
            flat_ok &= (a_i != 0) | (o_i >= 0)
    c0 = np.clip(np.ceil(lo - 0.5), 0, width).astype(np.int64)
    c1 = np.clip(np.floor(hi - 0.5), -1, width - 1).astype(np.int64)
    length = np.where(flat_ok, np.maximum(c1 - c0 + 1, 0), 0)
    if not length.any():
        return None
    return _Spans(ids, t, row, c0, length, al, offset, za[t], zb[t] * yc + zg[t])


def coverage_mask(screen: np.ndarray, triangles: np.ndarray, width: int, height: int,
                  *, cull_back: bool = True) -> np.ndarray:
    """(H, W) bool: pixel centres inside any (front-facing) triangle, no depth needed.

    Marks each span's ends in a difference image and sums along the rows, so the cost
    follows the number of spans, not of pixels.
    """
    return _span_mask(_spans(screen, triangles, width, height, cull_back), width, height)


def _span_mask(spans: _Spans | None, width: int, height: int) -> np.ndarray:
    if spans is None:
        return np.zeros((height, width), bool)
    size = height * (width + 1)
    used = spans.length > 0
    start = (spans.row * (width + 1) + spans.c0)[used]
    diff = np.bincount(start, minlength=size) - np.bincount(start + spans.length[used],
                                                            minlength=size)
    return np.cumsum(diff.reshape(height, width + 1), axis=1)[:, :width] > 0


def coverage_fraction(screen: np.ndarray, triangles: np.ndarray, width: int, height: int,
                      samples: tuple[tuple[float, float], ...], *, cull_back: bool = True
                      ) -> np.ndarray:
    """(H, W) float32: the share of each pixel's ``samples`` that (front-facing) triangles
    cover.

    The mean of :func:`coverage_mask` of the mesh shifted so that each sample (x, y in
    the pixel, 0..1, y down) falls on the pixel centres, in one scan: the shifted
    copies are stacked as images one above the other, each clipped to its own rows.
    """
    s = np.asarray(screen, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    n = len(samples)
    shifts = np.array([[0.5 - ox, 0.5 - oy + i * height, 0.0]
                       for i, (ox, oy) in enumerate(samples)])
    stacked = (s[None] + shifts[:, None]).reshape(-1, 3)
    tris = (tri[None] + (np.arange(n) * len(s))[:, None, None]).reshape(-1, 3)
    top = np.repeat(np.arange(n) * height, len(tri))
    spans = _spans(stacked, tris, width, n * height, cull_back, (top, top + height))
    mask = _span_mask(spans, width, n * height).reshape(n, height, width)
    return mask.sum(axis=0, dtype=np.float32) / np.float32(n)


def _fragments(screen: np.ndarray, triangles: np.ndarray, width: int, height: int,
               cull_back: bool, clip: tuple[int, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The visible fragment of every covered pixel: (pixel, triangle, w0, w1).

    Barycentrics and depth are linear along each span. Depth is resolved exactly, with
    a max-reduction only over the pixels that more than one fragment covers. With
    ``clip = (first, mask)``, the fragments of triangles ``first`` on are kept only on
    the pixels where the (height, width) ``mask`` is true, before depth is resolved.
    """
    empty = np.zeros(0, np.int64)
    spans = _spans(screen, triangles, width, height, cull_back)
    if spans is None:
        return empty, empty, np.zeros(0), np.zeros(0)
    length, c0, al, offset = spans.length, spans.c0, spans.al, spans.offset
    total = int(length.sum())
    # Per-span constants, expanded to fragments (x is the only thing that varies).
    first = np.repeat(np.cumsum(length) - length, length)
    px = np.repeat(c0, length) + (np.arange(total) - first)
    xc = (px + 0.5).astype(np.float32)
    w0 = np.repeat(al[0].astype(np.float32), length) * xc
    w0 += np.repeat(offset[0].astype(np.float32), length)
    w1 = np.repeat(al[1].astype(np.float32), length) * xc
    w1 += np.repeat(offset[1].astype(np.float32), length)
    z = np.repeat(spans.za.astype(np.float32), length) * xc
    z += np.repeat(spans.zrow.astype(np.float32), length)
    owner = np.repeat(spans.ids[spans.tri], length)
    pixel = np.repeat(spans.row * width, length) + px
    if clip is not None:
        keep = (owner < clip[0]) | clip[1].reshape(-1)[pixel]
        pixel, owner, w0, w1, z = pixel[keep], owner[keep], w0[keep], w1[keep], z[keep]
    # Depth: a pixel covered once keeps its fragment; contested pixels keep the nearest
    # (ties: the fragment listed last).
    count = np.bincount(pixel, minlength=width * height)
    contested = count[pixel] > 1
    win = ~contested
    if contested.any():
        depth = np.full(width * height, -np.inf)
        np.maximum.at(depth, pixel[contested], z[contested])
        near = z[contested] >= depth[pixel[contested]]
        win[np.flatnonzero(contested)[near]] = True
    if contested.any():
        # Several equal-depth winners on one pixel: the last one listed stays, as a
        # dense write would leave it.
        index = np.flatnonzero(win)
        slot = np.full(width * height, -1, dtype=np.int64)
        slot[pixel[index]] = index
        win[index[slot[pixel[index]] != index]] = False
    pixel, owner = pixel[win], owner[win]
    # Rounding can put a centre on an edge a hair outside: clamp into the triangle.
    w0 = np.clip(w0[win], 0.0, 1.0)
    w1 = np.clip(w1[win], 0.0, 1.0 - w0)
    return pixel, owner, w0, w1


def rasterize(screen: np.ndarray, triangles: np.ndarray, width: int, height: int,
              *, cull_back: bool = True) -> Raster:
    """Rasterize triangles with a z-buffer.

    Parameters
    ----------
    screen : (V, 3) array_like
        Vertex positions: x, y in pixels (y down), z towards the viewer.
    triangles : (T, 3) array_like of int
    width, height : int
        Image size in pixels.
    cull_back : bool, default True
        Skip triangles that face away from the viewer.

    Returns
    -------
    Raster
    """
    pixel, owner, w0, w1 = _fragments(screen, triangles, width, height, cull_back)
    out_tri = np.full(width * height, -1, dtype=np.int32)
    out_bary = np.zeros((width * height, 3))
    out_tri[pixel] = owner
    out_bary[pixel] = np.stack([w0, w1, 1.0 - w0 - w1], axis=1)
    return Raster(out_tri.reshape(height, width), out_bary.reshape(height, width, 3))


def owners_in_box(screen: np.ndarray, triangles: np.ndarray,
                  box: tuple[int, int, int, int]) -> np.ndarray:
    """Which triangle is nearest the viewer at each pixel centre of a box of a view.

    Parameters
    ----------
    screen : (V, 3) array_like
        Vertex positions in the view's pixels (y down, z towards the viewer).
    triangles : (T, 3) array_like of int
    box : (x0, y0, x1, y1)
        Pixels, ``x1 > x0`` and ``y1 > y0``.

    Returns
    -------
    (y1 - y0, x1 - x0) ndarray of int
        The index in ``triangles`` (-1 for none). Only the triangles that reach into the
        box are rasterized.
    """
    s = np.asarray(screen, dtype=np.float64)
    tri = np.asarray(triangles)
    x0, y0, x1, y1 = box
    corners = s[tri, :2]  # (T, 3, 2)
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    near = np.flatnonzero((hi[:, 0] >= x0) & (lo[:, 0] <= x1)
                          & (hi[:, 1] >= y0) & (lo[:, 1] <= y1))
    owner = rasterize(s - [x0, y0, 0.0], tri[near], x1 - x0, y1 - y0).triangle
    return np.where(owner >= 0, near[np.maximum(owner, 0)], -1)


def sample_bilinear(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample an image at pixel positions with bilinear interpolation, edges clamped.

    Parameters
    ----------
    texture : (H, W, C) array_like
    uv : (N, 2) array_like
        x, y in texture pixels (pixel centres at ``i + 0.5``).

    Returns
    -------
    (N, C) ndarray (float32 for a float32 texture, else float64)
    """
    tex = np.asarray(texture)
    if tex.dtype != np.float32:
        tex = tex.astype(np.float64)
    h, w, channels = tex.shape
    flat = tex.reshape(h * w, channels)
    uv = np.asarray(uv)
    x = np.clip(uv[:, 0] - 0.5, 0, w - 1)
    y = np.clip(uv[:, 1] - 0.5, 0, h - 1)
    xi, yi = x.astype(np.int64), y.astype(np.int64)  # floor: both are >= 0
    fx = (x - xi).astype(tex.dtype)[:, None]
    fy = (y - yi).astype(tex.dtype)[:, None]
    i00 = yi * w + xi
    dx = (xi < w - 1).astype(np.int64)
    dy = np.where(yi < h - 1, w, 0)
    top = flat.take(i00, axis=0)
    top += (flat.take(i00 + dx, axis=0) - top) * fx
    bottom = flat.take(i00 + dy, axis=0)
    bottom += (flat.take(i00 + dy + dx, axis=0) - bottom) * fx
    return top + (bottom - top) * fy


def sample_positions(k: int) -> tuple[tuple[float, float], ...]:
    """Where in a pixel (0..1, y down) the coverage samples lie, ``k * k`` of them.

    For ``k = 2``, the standard 4x multisample pattern of OpenGL and Direct3D (a rotated
    grid, better on near-horizontal and near-vertical edges than a square one), so the
    CPU and GL renderers measure the same coverage; otherwise a regular grid.
    """
    if k == 2:
        return ((0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875))
    return tuple(((i + 0.5) / k, (j + 0.5) / k) for j in range(k) for i in range(k))


def _fill_edges(colour: np.ndarray, has: np.ndarray, need: np.ndarray) -> np.ndarray:
    """Give pixels in ``need`` (partly covered, centre outside) a neighbour's colour."""
    need = need & ~has
    h, w = has.shape
    for dy, dx in ((0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1)):
        if not need.any():
            break
        src_y = slice(max(dy, 0), h + min(dy, 0))
        dst_y = slice(max(-dy, 0), h + min(-dy, 0))
        src_x = slice(max(dx, 0), w + min(dx, 0))
        dst_x = slice(max(-dx, 0), w + min(-dx, 0))
        take = need[dst_y, dst_x] & has[src_y, src_x]
        colour[dst_y, dst_x][take] = colour[src_y, src_x][take]
        need[dst_y, dst_x] &= ~take
        has[dst_y, dst_x] |= take
    return colour


def mesh_window(screen: np.ndarray, width: int, height: int) -> tuple[int, int, int, int]:
    """The pixel box ``(x0, y0, x1, y1)`` a mesh can touch: its bounds, one pixel wider.

    Rows ``y0 .. y1 - 1`` and columns ``x0 .. x1 - 1`` of a ``width x height`` image;
    empty (``x1 <= x0`` or ``y1 <= y0``) when no finite vertex falls near the image.
    Every pixel outside it has zero coverage, so renderers draw only inside it.
    """
    s = np.asarray(screen, dtype=np.float64)
    finite = np.isfinite(s).all(axis=1)
    if not finite.any():
        return 0, 0, 0, 0
    x0 = int(np.clip(np.floor(s[finite, 0].min()) - 1, 0, width))
    x1 = int(np.clip(np.ceil(s[finite, 0].max()) + 1, 0, width))
    y0 = int(np.clip(np.floor(s[finite, 1].min()) - 1, 0, height))
    y1 = int(np.clip(np.ceil(s[finite, 1].max()) + 1, 0, height))
    return x0, y0, x1, y1


def render_textured(
    screen: np.ndarray,
    triangles: np.ndarray,
    uv: np.ndarray,
    texture: np.ndarray,
    width: int,
    height: int,
    *,
    shading: np.ndarray | None = None,
    supersample: int = 2,
    clip: Clip | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Render a textured mesh; return colour and coverage for compositing.

    Colour is sampled once per pixel, at its centre, with the z-buffer; coverage is
    measured on ``supersample x supersample`` samples per pixel (see
    :func:`sample_positions`; no depth is needed, it is the union of the front faces),
    and edge pixels whose centre falls outside take the colour of a neighbour: the
    scheme of multisample antialiasing. Only the window around the mesh is
    rasterized (:func:`render_window`), so the cost follows the mesh's size on screen.

    Parameters
    ----------
    screen : (V, 3) array_like
        Vertex positions in output pixels (y down), z towards the viewer.
    triangles : (T, 3) array_like of int
    uv : (V, 2) array_like
        Texture coordinates in texture pixels.
    texture : (Ht, Wt, 3) array_like
    width, height : int
    shading : (V,) array_like, optional
        A brightness factor per vertex (lighting), interpolated across faces.
    supersample : int, default 2
        Coverage samples per pixel along each axis, for antialiased edges.
    clip : (first, polygon), optional
        Draw triangles ``first`` on only inside ``polygon`` ((k, 2) pixels, a fan from
        its centroid; :func:`polygon_mask` of the pixel centres): the mouth's inside,
        seen only through the opening (see :data:`Clip`).

    Returns
    -------
    colour : (height, width, 3) ndarray of float32
        Premultiplied by coverage, in [0, 255].
    coverage : (height, width) ndarray of float32
        Fraction of each pixel the mesh covers, in [0, 1].
    """
    return full_frame(render_window(screen, triangles, uv, texture, width, height,
                                    shading=shading, supersample=supersample, clip=clip),
                      width, height)


def full_frame(window: tuple[np.ndarray, np.ndarray, tuple[int, int]], width: int,
               height: int) -> tuple[np.ndarray, np.ndarray]:
    """Place a rendered window (see :func:`render_window`) in a ``width x height`` frame."""
    win_colour, win_coverage, (x0, y0) = window
    colour = np.zeros((height, width, 3), np.float32)
    coverage = np.zeros((height, width), np.float32)
    wh, ww = win_coverage.shape
    colour[y0:y0 + wh, x0:x0 + ww] = win_colour
    coverage[y0:y0 + wh, x0:x0 + ww] = win_coverage
    return colour, coverage


def render_window(
    screen: np.ndarray,
    triangles: np.ndarray,
    uv: np.ndarray,
    texture: np.ndarray,
    width: int,
    height: int,
    *,
    shading: np.ndarray | None = None,
    supersample: int = 2,
    clip: Clip | None = None,
) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """:func:`render_textured`, returning only the window the mesh can touch.

    Parameters are those of :func:`render_textured`.

    Returns
    -------
    colour : (h, w, 3) ndarray of float32
        Premultiplied by coverage, in [0, 255], for the pixels of the window.
    coverage : (h, w) ndarray of float32
    origin : (x0, y0)
        The window's top-left pixel in the ``width x height`` frame (see
        :func:`mesh_window`); everything outside the window has zero coverage.
    """
    k = int(supersample)
    s = np.asarray(screen, dtype=np.float64)
    x0, y0, x1, y1 = mesh_window(s, width, height)
    ww, wh = max(x1 - x0, 0), max(y1 - y0, 0)
    if ww == 0 or wh == 0:
        return (np.zeros((wh, ww, 3), np.float32), np.zeros((wh, ww), np.float32),
                (x0, y0))
    local = s.copy()
    local[:, 0] -= x0
    local[:, 1] -= y0
    tri = np.asarray(triangles, dtype=np.int64)
    inside = None
    if clip is None or clip[0] >= len(tri):
        cov = coverage_fraction(local, tri, ww, wh, sample_positions(k))
    else:
        # The clipped triangles cover a pixel where the mask holds its centre (as the GL
        # renderer discards their fragments by pixel), measured in the polygon's box
        # only; the rest as always.
        first = int(clip[0])
        cov = coverage_fraction(local, tri[:first], ww, wh, sample_positions(k))
        poly = np.asarray(clip[1], dtype=np.float64) - [x0, y0]
        bx0, by0 = (int(max(0, np.floor(poly[:, i].min()))) for i in (0, 1))
        bx1 = int(min(ww, np.ceil(poly[:, 0].max()) + 1))
        by1 = int(min(wh, np.ceil(poly[:, 1].max()) + 1))
        mask = np.zeros((wh, ww), bool)
        if bx1 > bx0 and by1 > by0:
            box = (slice(by0, by1), slice(bx0, bx1))
            mask[box] = polygon_mask(poly, (bx0, by0, bx1, by1))
            more = coverage_fraction(local - [bx0, by0, 0.0], tri[first:], bx1 - bx0,
                                     by1 - by0, sample_positions(k))
            cov[box] = np.where(mask[box], np.minimum(cov[box] + more, np.float32(1.0)),
                                cov[box])
        inside = (first, mask)

    pixel, ids, w0, w1 = _fragments(local, tri, ww, wh, True, inside)
    w2 = 1.0 - w0 - w1
    c0, c1, c2 = tri[ids, 0], tri[ids, 1], tri[ids, 2]
    uvs = np.asarray(uv, dtype=np.float64)

    def interpolate(values: np.ndarray) -> np.ndarray:
        return w0 * values[c0] + w1 * values[c1] + w2 * values[c2]

    p = np.stack([interpolate(uvs[:, 0]), interpolate(uvs[:, 1])], axis=1)
    rgb = sample_bilinear(texture, p)
    if shading is not None:
        rgb *= interpolate(np.asarray(shading, dtype=np.float64)).astype(rgb.dtype)[:, None]
    window = np.zeros((wh * ww, 3), np.float32)
    window[pixel] = rgb
    has = np.zeros(wh * ww, bool)
    has[pixel] = True
    window = _fill_edges(window.reshape(wh, ww, 3), has.reshape(wh, ww), cov > 0)
    window *= cov[..., None]
    return window, cov, (x0, y0)


class CPURenderer:
    """The numpy rasterizer as a :class:`~facemime.render.Renderer` (bit-for-bit
    repeatable; compositing in numpy)."""

    name = "cpu"
    composite_in_shaders = False

    render_textured = staticmethod(render_textured)
    render_window = staticmethod(render_window)

    def render_over(self, screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                    texture: np.ndarray, width: int, height: int, *,
                    background: tuple[int, int, int], shading: np.ndarray | None = None,
                    supersample: int = 2, clip: Clip | None = None
                    ) -> tuple[np.ndarray, tuple[int, int]]:
        """The mesh's window over a plain background: ``colour + background (1 -
        coverage)`` of :func:`render_window`, as uint8, and the window's origin."""
        colour, coverage, origin = render_window(screen, triangles, uv, texture, width,
                                                 height, shading=shading,
                                                 supersample=supersample, clip=clip)
        part = colour + np.array(background, dtype=np.float32) * (1 - coverage[..., None])
        return np.clip(np.rint(part), 0, 255).astype(np.uint8), origin


def grown_mask(mask: np.ndarray, pixels: int, *, square: bool = False) -> np.ndarray:
    """A (h, w) bool ``mask`` grown by ``pixels`` each way: by its 4 neighbours a step, or
    with ``square`` its 8 (a square's reach). A copy."""
    out = np.array(mask, dtype=bool, copy=True)
    for _ in range(pixels):
        grown = out.copy()
        grown[1:] |= out[:-1]
        grown[:-1] |= out[1:]
        across = grown if square else out
        grown[:, 1:] |= across[:, :-1].copy()
        grown[:, :-1] |= across[:, 1:].copy()
        out = grown
    return out


def polygon_mask(polygon: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """(h, w) bool: the pixel centres of a box ``(x0, y0, x1, y1)`` inside a polygon
    (k, 2), pixels (a fan from its centroid: star-shaped polygons, as eye openings and
    mouths are)."""
    x0, y0, x1, y1 = box
    pts = np.asarray(polygon, dtype=np.float64) - [x0, y0]
    centre = pts.mean(axis=0, keepdims=True)
    n = len(pts)
    tris = np.array([[n, i, (i + 1) % n] for i in range(n)])
    screen = np.column_stack([np.concatenate([pts, centre]), np.zeros(n + 1)])
    return coverage_mask(screen, tris, x1 - x0, y1 - y0, cull_back=False)


def box_blur(mask: np.ndarray, radius: int) -> np.ndarray:
    """(h, w) or (h, w, C) ``mask`` blurred over its first two axes by a separable box of
    ``2 radius + 1`` pixels, twice (close to a Gaussian), its edges padded."""
    out = mask
    n = 2 * radius + 1
    for _ in range(2):
        for axis in (0, 1):
            pad = [(0, 0)] * np.ndim(out)
            pad[axis] = (radius + 1, radius)
            c = np.cumsum(np.pad(out, pad, mode="edge"), axis=axis)
            if axis == 0:  # window sums: differences of the running sum n apart
                out = (c[n:] - c[:-n]) / n
            else:
                out = (c[:, n:] - c[:, :-n]) / n
    return out
