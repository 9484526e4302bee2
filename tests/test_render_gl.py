"""The GL renderer agrees with the CPU one; renderer selection."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_file
from facemime.errors import UsageError
from facemime.render import get_renderer
from facemime.render.cpu import render_textured
from test_render_cpu import _bumpy_grid, _checker, _screen


@pytest.fixture(scope="module")
def gl():
    try:
        return get_renderer("gl")
    except UsageError as exc:
        pytest.skip(f"no OpenGL context here ({exc}); .ci/run installs Mesa's EGL")


@pytest.mark.parametrize("yaw", [0, 35, 60])
def test_gl_matches_cpu_on_a_textured_scene(gl, yaw):
    """Same scene, both renderers: colours within a grey level or two, same coverage."""
    v, tri, uv = _bumpy_grid(13)
    c1, a1 = render_textured(_screen(v, 160, yaw), tri, uv, _checker(), 160, 160)
    c2, a2 = gl.render_textured(_screen(v, 160, yaw), tri, uv, _checker(), 160, 160)
    d = np.abs(c1 - c2)
    assert d.mean() < 0.2 and np.percentile(d, 99) <= 2.0
    assert np.abs(a1 - a2).mean() < 1e-3


def test_gl_matches_cpu_on_the_views(gl, candide, landmarker_path):
    """Front and profile views of a real target: the two renderers agree closely."""
    from facemime.render.compose import ViewSettings, front_view, profile_frame, profile_view
    from facemime.retarget.target import Target

    target = Target.from_photo(shared_file("data", "images", "audrey.jpg"), candide,
                               landmarker=landmarker_path)
    alpha = target.rest_alpha.copy()
    alpha[candide.action_unit_index("AUV11")] += 0.6
    g = candide.deform(sigma=target.shape_units, alpha=alpha)
    tri = candide.oriented_triangles()
    framing = profile_frame(candide.deform(sigma=target.shape_units, alpha=target.rest_alpha),
                            70, 256)
    views = {}
    for name in ("cpu", "gl"):
        settings = ViewSettings(size=256, renderer=name)
        views[name] = (front_view(target, g, tri, settings).astype(int),
                       profile_view(target, g, tri, settings, framing).astype(int))
    for cpu_view, gl_view in zip(views["cpu"], views["gl"], strict=True):
        d = np.abs(cpu_view - gl_view)
        assert d.mean() < 0.5 and np.percentile(d, 99) <= 2


def test_two_contexts_do_not_mix(gl):
    """A second GL renderer (its own context) and the shared one both render right."""
    from facemime.render.gl import create_gl_renderer

    other = create_gl_renderer()
    try:
        v, tri, uv = _bumpy_grid(9)
        a = other.render_textured(_screen(v, 96, 30), tri, uv, _checker(), 96, 96)
        b = gl.render_textured(_screen(v, 96, 30), tri, uv, _checker(), 96, 96)
        c = other.render_textured(_screen(v, 96, 30), tri, uv, _checker(), 96, 96)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[0], c[0])
    finally:
        other.release()


def test_renderer_selection(gl):
    """auto picks GL where it works; cpu is always there; unknown names are refused."""
    assert get_renderer("auto").name == "gl"
    assert get_renderer("gl").name == "gl"
    assert get_renderer("cpu").name == "cpu"
    with pytest.raises(UsageError, match="unknown renderer"):
        get_renderer("vulkan")


def test_auto_falls_back_to_cpu_once_when_gl_fails(monkeypatch):
    """No usable GL context: auto gives the CPU renderer, trying GL only once; gl refuses."""
    import moderngl

    import facemime.render as render

    calls = []

    def broken(**kwargs):
        calls.append(kwargs)
        raise RuntimeError("no EGL display")

    monkeypatch.setattr(moderngl, "create_standalone_context", broken)
    render._gl.cache_clear()
    try:
        for _ in range(5):
            assert get_renderer("auto").name == "cpu"
        assert len(calls) == 1
        with pytest.raises(UsageError, match="not available"):
            get_renderer("gl")
    finally:
        render._gl.cache_clear()


def _open_mouth(candide, target, jaw=0.7):
    alpha = target.rest_alpha.copy()
    alpha[candide.action_unit_index("AUV11")] += jaw
    return candide.deform(sigma=target.shape_units, alpha=alpha)


@pytest.mark.parametrize("pose", [None, "moved"])
def test_shader_composite_matches_the_numpy_one(gl, candide, audrey, pose, monkeypatch):
    """The front view composited in shaders (seam, mouth) equals numpy's composite of
    the same GL render, but for a few pixels one grey level off (float rounding)."""
    import facemime.render.compose as compose

    g = _open_mouth(candide, audrey)
    tri = candide.oriented_triangles()
    settings = compose.ViewSettings(size=320, renderer="gl")
    head = None if pose is None else (audrey.scale * 1.15, audrey.rotation + [0.0, 0.0, 0.12],
                                      audrey.translation + [9.0, -6.0])
    monkeypatch.setattr(gl, "composite_in_shaders", True)  # on llvmpipe too
    shader = compose.front_view(audrey, g, tri, settings, pose=head).astype(int)
    monkeypatch.setattr(gl, "composite_in_shaders", False)  # numpy's composite
    by_numpy = compose.front_view(audrey, g, tri, settings, pose=head).astype(int)
    d = np.abs(shader - by_numpy)
    assert d.max() <= 1 and (d > 0).mean() < 1e-3
    # The mouth is open and filled: the dark fill is there in both.
    dark = (np.abs(by_numpy - compose.MOUTH_COLOUR).max(axis=2) <= 2).sum()
    assert dark > 30 and abs(int((np.abs(shader - compose.MOUTH_COLOUR).max(axis=2) <= 2)
                                 .sum()) - dark) <= 3


def test_shader_composite_matches_the_numpy_one_with_the_mouths_inside(gl, candide, audrey,
                                                                      monkeypatch):
    """With the synthetic inside, clipped to the opening (its fragments discarded
    against a mask texture), the shader composite equals numpy's composite of the same
    GL render, the head turned; both draw the inside in the opening."""
    import facemime.render.compose as compose

    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    g = _open_mouth(candide, audrey, jaw=0.5)
    tri = candide.oriented_triangles()
    settings = compose.ViewSettings(size=320, renderer="gl")
    head = (audrey.scale, audrey.rotation + [0.0, 20.0, 0.0], audrey.translation)
    monkeypatch.setattr(gl, "composite_in_shaders", True)
    shader = compose.front_view(audrey, g, tri, settings, pose=head, rest=rest).astype(int)
    monkeypatch.setattr(gl, "composite_in_shaders", False)  # numpy's composite
    by_numpy = compose.front_view(audrey, g, tri, settings, pose=head, rest=rest).astype(int)
    d = np.abs(shader - by_numpy)
    assert d.max() <= 1 and (d > 0).mean() < 1e-3
    plain = compose.front_view(audrey, g, tri, compose.ViewSettings(
        size=320, renderer="gl", mouth="dark"), pose=head, rest=rest).astype(int)
    assert (np.abs(by_numpy - plain).max(axis=2) > 30).sum() > 100  # the inside is drawn


def test_resolve_over_the_background_matches_blending_after(gl):
    """render_over (the background kept by the resolve) equals colour + bg (1 - cov)."""
    v, tri, uv = _bumpy_grid(13)
    bg = (38, 40, 46)
    over, (x0, y0) = gl.render_over(_screen(v, 160, 40), tri, uv, _checker(), 160, 160,
                                    background=bg)
    colour, coverage, origin = gl.render_window(_screen(v, 160, 40), tri, uv, _checker(),
                                                160, 160)
    assert origin == (x0, y0) and over.shape[:2] == coverage.shape and over.dtype == np.uint8
    blended = np.rint(colour + np.array(bg, np.float32) * (1 - coverage[..., None]))
    d = np.abs(over.astype(int) - blended.astype(int))
    assert d.max() <= 1 and d.mean() < 0.1
    assert (over[coverage == 0] == bg).all()


def test_gl_calls_from_several_threads_give_the_same_images(gl, candide, audrey):
    """The GL renderer may be called from worker threads (it queues on its own)."""
    from concurrent.futures import ThreadPoolExecutor

    from facemime.render.compose import ViewSettings, front_view

    tri = candide.oriented_triangles()
    settings = ViewSettings(size=192, renderer="gl")
    meshes = [_open_mouth(candide, audrey, jaw) for jaw in np.linspace(0, 0.8, 6)]
    alone = [front_view(audrey, g, tri, settings) for g in meshes]
    with ThreadPoolExecutor(max_workers=3) as pool:
        together = list(pool.map(lambda g: front_view(audrey, g, tri, settings), meshes))
    for a, b in zip(alone, together, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(alone[0], alone[-1])  # the mouth moved


def test_released_renderer_refuses_work(gl):
    """release() is idempotent; a released renderer says so instead of crashing."""
    from facemime.render.gl import create_gl_renderer

    other = create_gl_renderer()
    v, tri, uv = _bumpy_grid(5)
    assert other.render_window(_screen(v, 64), tri, uv, _checker(), 64, 64)[1].any()
    other.release()
    other.release()
    with pytest.raises(RuntimeError, match="released"):
        other.render_window(_screen(v, 64), tri, uv, _checker(), 64, 64)


def _shut(candide, target, amount=1.2):
    alpha = target.rest_alpha.copy()
    alpha[candide.action_unit_index("AUV6")] += amount
    return candide.deform(sigma=target.shape_units, alpha=alpha)


@pytest.mark.parametrize("amount", [0.6, 1.2])
def test_gl_matches_cpu_on_closing_eyes(gl, candide, audrey, amount):
    """Eyes half and fully shut (the eyeball layer under the lids, the lash line): the two
    renderers agree as closely as on the plain views, in both views."""
    from facemime.render.compose import ViewSettings, front_view, profile_frame, profile_view

    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    g = _shut(candide, audrey, amount)
    tri = candide.oriented_triangles()
    framing = profile_frame(rest, 70, 256)
    views = {}
    for name in ("cpu", "gl"):
        settings = ViewSettings(size=256, renderer=name)
        views[name] = (front_view(audrey, g, tri, settings, rest=rest).astype(int),
                       profile_view(audrey, g, tri, settings, framing, rest=rest).astype(int))
    for cpu_view, gl_view in zip(views["cpu"], views["gl"], strict=True):
        d = np.abs(cpu_view - gl_view)
        assert d.mean() < 0.5 and np.percentile(d, 99) <= 2


def test_shader_composite_matches_the_numpy_one_with_closing_eyes(gl, candide, audrey,
                                                                  monkeypatch):
    """The layered eyes and lash lines come out the same through the shader composite as
    through numpy's (the lash lines are blended after either)."""
    import facemime.render.compose as compose

    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    g = _shut(candide, audrey, 0.9)
    tri = candide.oriented_triangles()
    settings = compose.ViewSettings(size=320, renderer="gl")
    monkeypatch.setattr(gl, "composite_in_shaders", True)
    shader = compose.front_view(audrey, g, tri, settings, rest=rest).astype(int)
    monkeypatch.setattr(gl, "composite_in_shaders", False)  # numpy's composite
    by_numpy = compose.front_view(audrey, g, tri, settings, rest=rest).astype(int)
    d = np.abs(shader - by_numpy)
    assert d.max() <= 1 and (d > 0).mean() < 1e-3
