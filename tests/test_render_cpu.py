"""The CPU rasterizer: coverage, depth, culling, texture sampling, repeatability, occlusion."""

from __future__ import annotations

import numpy as np
import pytest

from facemime.model.candide import vertex_normals
from facemime.render.cpu import (
    coverage_fraction,
    coverage_mask,
    rasterize,
    render_textured,
    sample_bilinear,
    sample_positions,
)


def _triangle(z: float = 0.0) -> np.ndarray:
    # Clockwise on the y-down screen = counter-clockwise seen by the viewer: front-facing.
    return np.array([[10.0, 10.0, z], [10.0, 50.0, z], [50.0, 10.0, z]])


def test_coverage_matches_area_and_barycentrics_sum_to_one():
    """A right triangle of legs 40 px covers about 800 pixel centres; weights sum to 1."""
    r = rasterize(_triangle(), [[0, 1, 2]], 64, 64)
    assert abs(int(r.covered.sum()) - 800) <= 40
    np.testing.assert_allclose(r.bary[r.covered].sum(axis=1), 1.0, atol=1e-12)
    assert (r.bary[r.covered] >= 0).all()
    ys, xs = np.nonzero(r.covered)
    assert ((xs + 0.5) + (ys + 0.5) <= 60.0 + 1e-9).all()  # inside the hypotenuse


def test_back_faces_are_culled_unless_asked():
    """The same triangle wound the other way faces away: culled, or drawn without culling."""
    assert not rasterize(_triangle(), [[0, 2, 1]], 64, 64).covered.any()
    assert rasterize(_triangle(), [[0, 2, 1]], 64, 64, cull_back=False).covered.sum() > 700


def test_depth_test_keeps_the_nearest():
    """Two overlapping triangles: the one with the larger z (nearer) wins everywhere."""
    far, near = _triangle(0.0), _triangle(5.0) + [4.0, 4.0, 0.0]
    screen = np.concatenate([far, near])
    for order in ([[0, 1, 2], [3, 4, 5]], [[3, 4, 5], [0, 1, 2]]):
        r = rasterize(screen, order, 64, 64)
        near_id = order.index([3, 4, 5])
        both = rasterize(near, [[0, 1, 2]], 64, 64).covered
        assert (r.triangle[both] == near_id).all()


def test_sample_bilinear_is_exact_on_a_linear_ramp():
    """Bilinear sampling of a linear image gives the linear function back."""
    yy, xx = np.mgrid[0:20, 0:30]
    ramp = (2.0 * xx + 3.0 * yy)[..., None].astype(np.float64)
    rng = np.random.default_rng(11)
    uv = rng.uniform(0.5, [29.5, 19.5], (200, 2))
    got = sample_bilinear(ramp, uv)[:, 0]
    np.testing.assert_allclose(got, 2.0 * (uv[:, 0] - 0.5) + 3.0 * (uv[:, 1] - 0.5), atol=1e-9)


def _checker(n: int = 64, square: int = 8) -> np.ndarray:
    yy, xx = np.mgrid[0:n, 0:n]
    board = ((xx // square + yy // square) % 2).astype(np.float32)
    return np.stack([board * 255, 128 + 0 * board, 255 - board * 255], axis=-1)


def _bumpy_grid(n: int = 9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A square grid with a bump in the middle, wound to face +z, with uv over [0, 64]."""
    t = np.linspace(-1, 1, n)
    x, y = np.meshgrid(t, t)
    z = 0.6 * np.exp(-3 * (x ** 2 + y ** 2))
    vertices = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            tris += [[a, b, d], [a, d, c]]
    uv = (vertices[:, :2] + 1) * 32
    return vertices, np.array(tris), uv


def _screen(vertices: np.ndarray, size: int, yaw: float = 0.0) -> np.ndarray:
    c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
    x = c * vertices[:, 0] + s * vertices[:, 2]
    z = -s * vertices[:, 0] + c * vertices[:, 2]
    return np.stack([(x + 1.2) * size / 2.4, (1.2 - vertices[:, 1]) * size / 2.4, z], axis=1)


def test_render_is_repeatable_bit_for_bit():
    """Two renders of the same scene are identical, byte for byte."""
    v, tri, uv = _bumpy_grid()
    a = render_textured(_screen(v, 96, 30), tri, uv, _checker(), 96, 96)
    b = render_textured(_screen(v, 96, 30), tri, uv, _checker(), 96, 96)
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()


def test_render_frontal_grid_reproduces_the_texture():
    """A flat-on view of the grid, uv = screen position: the texture comes back."""
    v, tri, _ = _bumpy_grid()
    screen = _screen(v, 96)
    uv = screen[:, :2] * (64 / 96)
    colour, coverage = render_textured(screen, tri, uv, _checker(64, 8), 96, 96, supersample=1)
    inside = coverage > 0.99
    assert inside.sum() > 0.6 * 80 * 80
    yy, xx = np.nonzero(inside)
    expected = sample_bilinear(_checker(64, 8), np.stack([xx + 0.5, yy + 0.5], 1) * (64 / 96))
    assert np.mean(np.abs(colour[inside] - expected) < 1.0) > 0.97


def test_antialiased_edges_have_partial_coverage():
    """With 4 coverage samples the silhouette has pixels between empty and full."""
    v, tri, uv = _bumpy_grid()
    _, coverage = render_textured(_screen(v, 96, 20), tri, uv, _checker(), 96, 96, supersample=2)
    partial = (coverage > 0.05) & (coverage < 0.95)
    assert partial.sum() > 50
    assert set(np.unique(coverage * 4).astype(int)) <= {0, 1, 2, 3, 4}


def test_occlusion_in_profile_the_bump_hides_the_far_side():
    """Turned by 60 degrees, the bump hides part of the far side of the grid.

    Far-side triangles lose pixels they would cover on their own, and the pixels they
    lose are owned by triangles nearer the viewer.
    """
    v, tri, uv = _bumpy_grid(13)
    screen = _screen(v, 128, 60)
    r = rasterize(screen, tri, 128, 128)
    alone = np.array([rasterize(screen, tri[[k]], 128, 128).covered.sum()
                      for k in range(len(tri))])
    shown = np.bincount(r.triangle[r.covered], minlength=len(tri))
    hidden = alone - shown
    assert hidden.sum() > 50
    centroid_z = screen[tri, 2].mean(axis=1)
    # Those who lose pixels are on average farther than those who keep them.
    assert centroid_z[hidden > 0].mean() < centroid_z[(hidden == 0) & (alone > 0)].mean()


def test_coverage_matches_the_multisample_pattern():
    """A vertical edge through a pixel column: coverage counts the samples left of it."""
    from facemime.render.cpu import sample_positions

    # A big quad whose right edge is at x = 10.5 (the middle of column 10).
    screen = np.array([[-5.0, -5.0, 0], [-5.0, 30.0, 0], [10.5, 30.0, 0], [10.5, -5.0, 0]])
    quad = np.array([[0, 1, 2], [0, 2, 3]])
    _, coverage = render_textured(screen, quad, screen[:, :2], _checker(), 20, 20)
    inside = sum(1 for x, _ in sample_positions(2) if x < 0.5) / 4
    np.testing.assert_allclose(coverage[:, 10], inside)
    assert (coverage[:, :10] == 1).all() and (coverage[:, 11:] == 0).all()


def test_vertex_normals_of_a_flat_grid_point_to_the_viewer():
    """Normals of the flat rim of the grid are +z, unit length."""
    v, tri, _ = _bumpy_grid()
    v = v.copy()
    v[:, 2] = 0
    n = vertex_normals(v, tri)
    np.testing.assert_allclose(n, np.tile([0, 0, 1.0], (len(v), 1)), atol=1e-12)


@pytest.mark.parametrize("size", [64, 97])
def test_golden_checksum_of_a_textured_scene(size):
    """A fixed scene renders to fixed statistics (a golden check, robust to the last bit)."""
    v, tri, uv = _bumpy_grid()
    colour, coverage = render_textured(_screen(v, size, 35), tri, uv, _checker(), size, size)
    # Recorded from this renderer; any change to coverage, depth or sampling moves them.
    golden = {64: (2338.75, 895741.25), 97: (5365.0, 2054795.0)}
    assert coverage.sum() == pytest.approx(golden[size][0], abs=0.01)
    assert colour.sum(dtype=np.float64) == pytest.approx(golden[size][1], rel=1e-5)


def test_window_holds_everything_the_mesh_covers():
    """render_window is render_textured cut to mesh_window: nothing is lost outside it."""
    from facemime.render.cpu import full_frame, mesh_window, render_window

    v, tri, uv = _bumpy_grid()
    screen = _screen(v, 96, 30) * [0.6, 0.6, 1.0] + [30.0, 20.0, 0.0]  # off-centre
    colour, coverage, (x0, y0) = render_window(screen, tri, uv, _checker(), 96, 96)
    x0_, y0_, x1, y1 = mesh_window(screen, 96, 96)
    assert (x0, y0) == (x0_, y0_) and coverage.shape == (y1 - y0, x1 - x0)
    assert 0 < x0 and 0 < y0 and x1 < 96 and y1 < 96  # a real window, not the frame
    # Its border pixels are uncovered: the window is one pixel wider than the mesh.
    assert not coverage[[0, -1]].any() and not coverage[:, [0, -1]].any()
    # Against the whole frame drawn without a window: the coverage of every pixel, and
    # the colour of every pixel whose centre the mesh covers (raster, barycentrics,
    # texture), are the window's; outside it nothing is covered.
    placed_colour, placed_coverage = full_frame((colour, coverage, (x0, y0)), 96, 96)
    np.testing.assert_array_equal(
        placed_coverage, coverage_fraction(screen, tri, 96, 96, sample_positions(2)))
    raster = rasterize(screen, tri, 96, 96)
    inside = raster.covered
    corners = np.asarray(tri)[raster.triangle[inside]]
    at = np.einsum("pk,pkc->pc", raster.bary[inside], np.asarray(uv)[corners])
    want = sample_bilinear(_checker(), at) * placed_coverage[inside][:, None]
    np.testing.assert_allclose(placed_colour[inside], want, atol=0.01)  # float32 weights
    assert inside.sum() > 1000 and not placed_coverage[:y0].any() and not placed_coverage[y1:].any()


def test_window_of_an_offscreen_mesh_is_empty():
    """A mesh wholly outside the image renders an empty window, and zeros in full."""
    from facemime.render.cpu import render_window

    v, tri, uv = _bumpy_grid()
    screen = _screen(v, 96) + [500.0, 0.0, 0.0]
    colour, coverage, _ = render_window(screen, tri, uv, _checker(), 96, 96)
    assert coverage.size == 0 and colour.shape[2] == 3
    assert not render_textured(screen, tri, uv, _checker(), 96, 96)[1].any()


def test_coverage_fraction_is_the_mean_of_shifted_masks():
    """One stacked scan gives exactly what a coverage mask a sample gives, averaged: with
    triangles that cross the image's edges (each stacked copy clipped to its own rows, so
    none spills into its neighbour's), flat edges on pixel centres, both windings."""
    rng = np.random.default_rng(7)
    width, height = 90, 70
    for cull_back in (True, False):
        for _ in range(10):
            centre = np.repeat(rng.uniform(-10, 100, (40, 2)), 3, axis=0)
            v = np.column_stack([centre + rng.normal(0, 8, (120, 2)), rng.normal(size=120)])
            v[:9, 1] = np.round(v[:9, 1]) + 0.5
            tri = np.arange(120).reshape(40, 3)
            samples = sample_positions(2)
            want = np.zeros((height, width), np.float32)
            for ox, oy in samples:
                want += coverage_mask(v + [0.5 - ox, 0.5 - oy, 0.0], tri, width, height,
                                      cull_back=cull_back)
            want /= np.float32(len(samples))
            got = coverage_fraction(v, tri, width, height, samples, cull_back=cull_back)
            assert got.dtype == np.float32 and got.shape == (height, width)
            np.testing.assert_array_equal(got, want)
            assert 0 < (got > 0).mean() < 1


def test_owners_in_a_box_are_those_of_the_whole_view(candide):
    """owners_in_box rasterizes only the triangles reaching its box, and gives each pixel
    the triangle the whole view's rasterization gives it."""
    from facemime.model.candide import model_to_image
    from facemime.render.cpu import owners_in_box, rasterize

    tri = candide.oriented_triangles()
    screen = model_to_image(candide.vertices, 150.0, np.array([20.0, -10.0, 5.0]),
                            [160.0, 170.0])
    whole = rasterize(screen, tri, 320, 320).triangle
    for box in ((100, 120, 180, 160), (0, 0, 320, 320), (150, 200, 151, 201)):
        x0, y0, x1, y1 = box
        np.testing.assert_array_equal(owners_in_box(screen, tri, box), whole[y0:y1, x0:x1])
    assert (whole[120:160, 100:180] >= 0).mean() > 0.9  # the box is on the face
