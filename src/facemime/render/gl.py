"""The OpenGL renderer (moderngl): the same textured, z-buffered mesh as the CPU one.

It draws what :func:`facemime.render.cpu.render_textured` draws, with the same
conventions (screen pixels with y down, z towards the viewer, back faces culled,
bilinear texture sampling with clamped edges, colour shaded once a pixel and coverage
from k x k samples: multisampling), so that the two agree to within a few grey
levels. On Linux the context is headless,
through EGL (Mesa's llvmpipe where there is no GPU); elsewhere moderngl's standalone
context. :func:`create_gl_renderer` raises :class:`GLUnavailable` when no context can
be made, and :mod:`facemime.render` then falls back to the CPU renderer.

A context is current in one thread at a time, so each renderer owns a thread that
creates its context and makes every GL call; its methods may be called from any
thread (they queue on it), and the numpy work around them runs in parallel.
"""

from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .cpu import full_frame, mesh_window

__all__ = ["GLRenderer", "GLUnavailable", "create_gl_renderer"]

_VERTEX = """
#version 330
uniform vec2 size;      // viewport size, pixels
uniform float depth;    // |z| bound
in vec3 position;       // pixels of the viewport, y down; z towards the viewer
in vec2 uv;             // normalised texture coordinates
in float shade;
out vec2 v_uv;
out float v_shade;
void main() {
    // Row 0 of the image at the bottom of the framebuffer, where reading starts: the
    // rows read back run top-down and need no flip (front faces then wind clockwise).
    vec2 ndc = vec2(2.0 * position.x / size.x - 1.0, 2.0 * position.y / size.y - 1.0);
    gl_Position = vec4(ndc, -position.z / depth, 1.0);
    v_uv = uv;
    v_shade = shade;
}
"""

_FRAGMENT = """
#version 330
uniform sampler2D tex;
in vec2 v_uv;
in float v_shade;
out vec4 colour;
void main() {
    colour = vec4(texture(tex, v_uv).rgb * v_shade, 1.0);
}
"""


class GLUnavailable(RuntimeError):
    """No OpenGL context could be created (no moderngl, no EGL, no display)."""


class GLRenderer:
    """Textured mesh rendering into an offscreen framebuffer.

    Use :func:`create_gl_renderer`; call :meth:`render_textured` like the CPU
    function of that name. Built on the thread that made ``ctx``, which makes all
    later GL calls too (``gl_thread``).
    """

    name = "gl"

    def __init__(self, ctx, gl_thread: ThreadPoolExecutor):  # noqa: ANN001 - moderngl.Context
        import moderngl

        self._moderngl = moderngl
        self.ctx = ctx
        self._gl_thread = gl_thread
        self._released = False
        self.program = ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self._targets: dict[tuple[int, int], tuple] = {}
        self._textures: dict[int, tuple[np.ndarray, object]] = {}

    def _framebuffers(self, width: int, height: int, k: int):
        """(multisampled, output) framebuffers at least ``width x height``, k x k samples.

        Sizes are rounded up to multiples of 64, so that the windows of a moving mesh
        reuse a few framebuffers; resolving costs in proportion to their area.
        """
        key = (-(-width // 64) * 64, -(-height // 64) * 64, k)
        if key not in self._targets:
            ctx = self.ctx
            size, samples = key[:2], k * k if k > 1 else 0
            self._targets[key] = (
                ctx.framebuffer(
                    color_attachments=[ctx.renderbuffer(size, 4, samples=samples)],
                    depth_attachment=ctx.depth_renderbuffer(size, samples=samples)),
                ctx.framebuffer(color_attachments=[ctx.renderbuffer(size, 4)]),
            )
        return self._targets[key]

    def _texture(self, image: np.ndarray):
        key = id(image)
        held = self._textures.get(key)
        if held is not None and held[0] is image:
            return held[1]
        data = np.ascontiguousarray(np.clip(np.rint(image), 0, 255).astype(np.uint8))
        tex = self.ctx.texture((data.shape[1], data.shape[0]), 3, data.tobytes())
        tex.filter = (self._moderngl.LINEAR, self._moderngl.LINEAR)
        tex.repeat_x = tex.repeat_y = False
        if len(self._textures) > 8:
            for old in list(self._textures)[:4]:
                self._textures.pop(old)[1].release()
        self._textures[key] = (image, tex)
        return tex

    def render_textured(self, screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                        texture: np.ndarray, width: int, height: int, *,
                        shading: np.ndarray | None = None, supersample: int = 2
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Render a textured mesh; see :func:`facemime.render.cpu.render_textured`."""
        return full_frame(self.render_window(screen, triangles, uv, texture, width, height,
                                             shading=shading, supersample=supersample),
                          width, height)

    def render_window(self, screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                      texture: np.ndarray, width: int, height: int, *,
                      shading: np.ndarray | None = None, supersample: int = 2
                      ) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        """Render only the window the mesh can touch; see
        :func:`facemime.render.cpu.render_window`."""
        k = int(supersample)
        s = np.asarray(screen, dtype=np.float64)
        x0, y0, x1, y1 = mesh_window(s, width, height)
        ww, wh = max(x1 - x0, 0), max(y1 - y0, 0)
        if ww == 0 or wh == 0:
            return (np.zeros((wh, ww, 3), np.float32), np.zeros((wh, ww), np.float32),
                    (x0, y0))
        tri = np.asarray(triangles, dtype=np.int64)
        th, tw = texture.shape[:2]
        n = len(s)
        shade = np.ones(n) if shading is None else np.asarray(shading, dtype=np.float64)
        uvn = np.asarray(uv, dtype=np.float64) / [tw, th]
        data = np.column_stack([s[:, 0] - x0, s[:, 1] - y0, s[:, 2], uvn, shade]).astype("f4")
        raw = self._on_gl_thread(self._render, data, tri, texture, ww, wh, k,
                                 float(np.abs(s[:, 2]).max(initial=0.0) * 1.01 + 1.0))
        rgba = raw.astype(np.float32)
        return rgba[..., :3], rgba[..., 3] / np.float32(255.0), (x0, y0)

    def _on_gl_thread(self, call, *args):  # noqa: ANN001, ANN202
        """Run ``call(*args)`` on the GL thread, with this context current; its result."""
        if self._released:
            raise RuntimeError("the GL renderer has been released")

        def run():  # noqa: ANN202
            with self.ctx:  # current on this thread (another renderer's may have been)
                return call(*args)

        return self._gl_thread.submit(run).result()

    def _render(self, data: np.ndarray, tri: np.ndarray, texture: np.ndarray, width: int,
                height: int, k: int, depth: float) -> np.ndarray:
        """(height, width, 4) uint8: resolved colour (premultiplied) and coverage."""
        big, small = self._framebuffers(width, height, k)
        ctx = self.ctx
        vbo = ctx.buffer(data.tobytes())
        ibo = ctx.buffer(tri.astype("i4").tobytes())
        vao = ctx.vertex_array(self.program, [(vbo, "3f 2f 1f", "position", "uv", "shade")],
                               index_buffer=ibo)
        raw = np.empty((height, width, 4), np.uint8)
        try:
            big.use()
            ctx.enable(self._moderngl.DEPTH_TEST | self._moderngl.CULL_FACE)
            ctx.front_face = "cw"  # the image's rows are flipped in the vertex shader
            ctx.cull_face = "back"
            big.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            big.viewport = (0, 0, width, height)
            self.program["size"].value = (width, height)
            self.program["depth"].value = depth
            self.program["tex"].value = 0
            self._texture(texture).use(0)
            vao.render(self._moderngl.TRIANGLES)
            # Resolving the samples averages them: colour premultiplied by coverage.
            ctx.copy_framebuffer(small, big)
            small.read_into(raw, viewport=(0, 0, width, height), components=4, dtype="f1")
        finally:
            vao.release()
            vbo.release()
            ibo.release()
        return raw

    def release(self) -> None:
        """Free the GL objects and the context, and end the GL thread (idempotent)."""
        if self._released:
            return
        self._on_gl_thread(self._release)
        self._released = True
        self._gl_thread.submit(self.ctx.release).result()  # not current any more
        self._gl_thread.shutdown()

    def _release(self) -> None:
        for big, small in self._targets.values():
            big.release()
            small.release()
        self._targets.clear()
        for _, tex in self._textures.values():
            tex.release()
        self._textures.clear()
        self.program.release()


def create_gl_renderer() -> GLRenderer:
    """A renderer on a headless context: EGL on Linux, the standalone one elsewhere.

    The context is made, and used, on a thread of the renderer's own.

    Raises
    ------
    GLUnavailable
        If moderngl is missing or no context can be created.
    """
    try:
        import moderngl  # noqa: F401 - checked here, used on the GL thread
    except ImportError as exc:
        raise GLUnavailable(f"moderngl is not installed: {exc}") from exc
    gl_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="facemime-gl")
    try:
        return gl_thread.submit(_make_renderer, gl_thread).result()
    except GLUnavailable:
        gl_thread.shutdown()
        raise


def _make_renderer(gl_thread: ThreadPoolExecutor) -> GLRenderer:
    import moderngl

    try:
        if sys.platform.startswith("linux"):
            ctx = moderngl.create_standalone_context(backend="egl")
        else:
            ctx = moderngl.create_standalone_context()
    except Exception as exc:  # noqa: BLE001 - moderngl raises bare Exceptions here
        raise GLUnavailable(f"no OpenGL context: {exc}") from exc
    try:
        return GLRenderer(ctx, gl_thread)
    except Exception as exc:  # noqa: BLE001 - e.g. no GLSL 3.30: the context is unusable
        ctx.release()
        raise GLUnavailable(f"the OpenGL context cannot run the shaders: {exc}") from exc
