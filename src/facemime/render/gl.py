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
from typing import Any

import numpy as np

from .cpu import Clip, full_frame, mesh_window, polygon_mask

__all__ = ["GLRenderer", "GLUnavailable", "create_gl_renderer"]

_VERTEX = """
#version 330
uniform vec2 size;      // viewport size, pixels
uniform float depth;    // |z| bound
in vec3 position;       // pixels of the viewport, y down; z towards the viewer
in vec2 uv;             // normalised texture coordinates
in float shade;
in float clipped;       // 1: drawn only where the clip mask holds (the mouth's inside)
out vec2 v_uv;
out float v_shade;
out float v_clipped;
void main() {
    // Row 0 of the image at the bottom of the framebuffer, where reading starts: the
    // rows read back run top-down and need no flip (front faces then wind clockwise).
    vec2 ndc = vec2(2.0 * position.x / size.x - 1.0, 2.0 * position.y / size.y - 1.0);
    gl_Position = vec4(ndc, -position.z / depth, 1.0);
    v_uv = uv;
    v_shade = shade;
    v_clipped = clipped;
}
"""

_FRAGMENT = """
#version 330
uniform sampler2D tex;
uniform sampler2D clip;  // the clip mask, a texel per pixel of the window
in vec2 v_uv;
in float v_shade;
in float v_clipped;
out vec4 colour;
void main() {
    // By pixel, as the CPU renderer keeps a clipped triangle's fragments by pixel centre.
    if (v_clipped > 0.5 && texelFetch(clip, ivec2(gl_FragCoord.xy), 0).r < 0.5) discard;
    colour = vec4(texture(tex, v_uv).rgb * v_shade, 1.0);
}
"""

# The compositing passes draw one quad over the window and read the textures by texel.
_QUAD = """
#version 330
in vec2 corner;
void main() {
    gl_Position = vec4(corner, 0.0, 1.0);
}
"""

# The seam of the front view: twice a box blur of radius r is, along each axis, a
# triangle of half-width 2r with weights (2r + 1 - |j|) / (2r + 1)^2; edges clamped,
# as the CPU blur pads them.
_BLUR_ROWS = """
#version 330
uniform sampler2D resolved;   // rgba: colour premultiplied by coverage, coverage
uniform ivec2 size;           // the window, pixels
uniform int radius;
out float blurred;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    int n = 2 * radius + 1;
    float sum = 0.0;
    for (int j = 1 - n; j < n; ++j) {
        int x = clamp(p.x + j, 0, size.x - 1);
        sum += float(n - abs(j)) * texelFetch(resolved, ivec2(x, p.y), 0).a;
    }
    blurred = sum / float(n * n);
}
"""

# The front view's composite (see facemime.render.compose.front_view): the face over
# the photo with alpha = min(clip(2 (blur(coverage) - 0.5)), coverage), then the
# mouth's opening filled where the mask does not cover it.
_COMPOSITE = """
#version 330
uniform sampler2D resolved;   // rgba: colour premultiplied by coverage, coverage
uniform sampler2D rows;       // the coverage blurred along the rows
uniform sampler2D photo;      // the photo the window lies in
uniform sampler2D mouth;      // the mouth opening's coverage, in its box
uniform ivec2 size;
uniform int radius;
uniform ivec2 origin;         // the window's top-left pixel in the photo
uniform ivec4 mouth_box;      // x, y, width, height in the window
uniform vec3 mouth_colour;    // 0..1
out vec4 colour;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 face = texelFetch(resolved, p, 0);
    float cov = face.a;
    float alpha = 0.0;
    if (cov > 0.0) {  // elsewhere alpha is 0 whatever the blur
        int n = 2 * radius + 1;
        float sum = 0.0;
        for (int j = 1 - n; j < n; ++j) {
            int y = clamp(p.y + j, 0, size.y - 1);
            sum += float(n - abs(j)) * texelFetch(rows, ivec2(p.x, y), 0).r;
        }
        alpha = min(clamp((sum / float(n * n) - 0.5) * 2.0, 0.0, 1.0), cov);
    }
    vec3 rgb = cov > 0.0 ? face.rgb / cov : vec3(0.0);
    vec3 part = texelFetch(photo, origin + p, 0).rgb * (1.0 - alpha) + rgb * alpha;
    ivec2 q = p - mouth_box.xy;
    if (all(greaterThanEqual(q, ivec2(0))) && all(lessThan(q, mouth_box.zw))) {
        float m = texelFetch(mouth, q, 0).r * (1.0 - cov);
        part = part * (1.0 - m) + mouth_colour * m;
    }
    colour = vec4(part, 1.0);
}
"""


#: Words in GL_RENDERER that name a software rasteriser.
_SOFTWARE = ("llvmpipe", "softpipe", "swiftshader", "software", "swrast")


class GLUnavailable(RuntimeError):
    """No OpenGL context could be created (no moderngl, no EGL, no display)."""


class GLRenderer:
    """Textured mesh rendering into an offscreen framebuffer.

    Use :func:`create_gl_renderer`; call :meth:`render_textured` like the CPU
    function of that name. Built on the thread that made ``ctx``, which makes all
    later GL calls too (``gl_thread``).
    """

    name = "gl"

    def __init__(self, ctx, gl_thread: ThreadPoolExecutor):
        import moderngl

        self._moderngl = moderngl
        self.ctx = ctx
        self._gl_thread = gl_thread
        self._released = False
        #: Where the OpenGL implementation rasterises in software (Mesa's llvmpipe),
        #: the front view's compositing passes cost more than numpy's on the worker
        #: threads, and :func:`~facemime.render.compose.front_view` does them there.
        self.software = any(word in str(ctx.info.get("GL_RENDERER", "")).lower()
                            for word in _SOFTWARE)
        self.composite_in_shaders = not self.software
        self.program = ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self._blur = ctx.program(vertex_shader=_QUAD, fragment_shader=_BLUR_ROWS)
        self._composite = ctx.program(vertex_shader=_QUAD, fragment_shader=_COMPOSITE)
        self._quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], "f4").tobytes())
        self._quads = [ctx.vertex_array(prog, [(self._quad, "2f", "corner")])
                       for prog in (self._blur, self._composite)]
        self._targets: dict[tuple[int, int, int], tuple] = {}
        self._passes: dict[tuple[int, int], tuple] = {}
        self._textures: dict[int, tuple[np.ndarray, Any]] = {}  # id -> (image, texture)
        #: The clip mask bound when nothing is clipped (one texel, made once).
        self._no_clip = ctx.texture((1, 1), 1, bytes(1))

    def _framebuffers(self, width: int, height: int, k: int):
        """(multisampled, resolved) framebuffers at least ``width x height``, k x k samples.

        Sizes are rounded up to multiples of 64, so that the windows of a moving mesh
        reuse a few framebuffers; resolving costs in proportion to their area. The
        resolved one is a texture, for the compositing passes to read.
        """
        key = (-(-width // 64) * 64, -(-height // 64) * 64, k)
        if key not in self._targets:
            ctx = self.ctx
            size, samples = key[:2], k * k if k > 1 else 0
            resolved = ctx.texture(size, 4)
            self._targets[key] = (
                ctx.framebuffer(
                    color_attachments=[ctx.renderbuffer(size, 4, samples=samples)],
                    depth_attachment=ctx.depth_renderbuffer(size, samples=samples)),
                ctx.framebuffer(color_attachments=[resolved]),
                resolved,
            )
        return self._targets[key]

    def _pass_buffers(self, width: int, height: int):
        """(rows texture, its framebuffer, composite framebuffer) for the front view."""
        key = (-(-width // 64) * 64, -(-height // 64) * 64)
        if key not in self._passes:
            ctx = self.ctx
            rows = ctx.texture(key, 1, dtype="f4")
            self._passes[key] = (rows, ctx.framebuffer(color_attachments=[rows]),
                                 ctx.framebuffer(color_attachments=[ctx.renderbuffer(key, 4)]))
        return self._passes[key]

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
                        shading: np.ndarray | None = None, supersample: int = 2,
                        clip: Clip | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Render a textured mesh; see :func:`facemime.render.cpu.render_textured`."""
        return full_frame(self.render_window(screen, triangles, uv, texture, width, height,
                                             shading=shading, supersample=supersample,
                                             clip=clip),
                          width, height)

    def render_window(self, screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                      texture: np.ndarray, width: int, height: int, *,
                      shading: np.ndarray | None = None, supersample: int = 2,
                      clip: Clip | None = None
                      ) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        """Render only the window the mesh can touch; see
        :func:`facemime.render.cpu.render_window`."""
        x0, y0, x1, y1 = mesh_window(screen, width, height)
        ww, wh = max(x1 - x0, 0), max(y1 - y0, 0)
        if ww == 0 or wh == 0:
            return (np.zeros((wh, ww, 3), np.float32), np.zeros((wh, ww), np.float32),
                    (x0, y0))
        mesh = self._mesh_data(screen, triangles, uv, texture, shading, (x0, y0),
                               (x0, y0, x1, y1), clip)
        raw = self._on_gl_thread(self._render, mesh, ww, wh, int(supersample),
                                 (0.0, 0.0, 0.0, 0.0), None)
        rgba = raw.astype(np.float32)
        return rgba[..., :3], rgba[..., 3] / np.float32(255.0), (x0, y0)

    def render_over(self, screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                    texture: np.ndarray, width: int, height: int, *,
                    background: tuple[int, int, int], shading: np.ndarray | None = None,
                    supersample: int = 2, clip: Clip | None = None
                    ) -> tuple[np.ndarray, tuple[int, int]]:
        """The mesh's window drawn over a plain background, as 8-bit colour.

        What ``colour + background * (1 - coverage)`` of :meth:`render_window` gives,
        done by the multisample resolve itself (the samples the mesh leaves keep the
        background).

        Returns
        -------
        (h, w, 3) ndarray of uint8
            The window (outside it, only the background).
        origin : (x0, y0)
        """
        x0, y0, x1, y1 = mesh_window(screen, width, height)
        ww, wh = max(x1 - x0, 0), max(y1 - y0, 0)
        if ww == 0 or wh == 0:
            return np.zeros((wh, ww, 3), np.uint8), (x0, y0)
        mesh = self._mesh_data(screen, triangles, uv, texture, shading, (x0, y0),
                               (x0, y0, x1, y1), clip)
        clear = (*(c / 255.0 for c in background), 0.0)
        raw = self._on_gl_thread(self._render, mesh, ww, wh, int(supersample), clear, None)
        return raw[..., :3], (x0, y0)

    def render_front(self, screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                     photo: np.ndarray, window: tuple[int, int, int, int], *, radius: int,
                     mouth: np.ndarray, mouth_box: tuple[slice, slice],
                     mouth_colour: tuple[int, int, int], shading: np.ndarray | None = None,
                     supersample: int = 2, clip: Clip | None = None) -> np.ndarray:
        """The front view's composite of a window of the photo, in shaders.

        The face is rendered with the photo as its texture, then blended into the
        photo with a seam ``radius`` pixels soft and the mouth's opening filled, as
        :func:`facemime.render.compose.front_view` does with numpy, in two passes
        over the window: one multisample resolve and one read back.

        Parameters
        ----------
        screen : (V, 3) ndarray
            The mask in the photo's pixels (y down), z towards the viewer.
        triangles : (T, 3) ndarray of int
        uv : (V, 2) ndarray
            Texture coordinates in the photo's pixels.
        photo : (H, W, 3) ndarray
            The photo, 0..255.
        window : (x0, y0, x1, y1)
            The part of the photo to composite; it holds the mesh with a margin wider
            than the seam.
        radius : int
            Box blur radius of the seam, pixels.
        mouth : (h, w) ndarray
            Coverage of the mouth's opening in ``mouth_box`` (rows, columns slices of
            the window).
        mouth_colour : (3,) int
        shading : (V,) ndarray, optional
            Per-vertex factor on the texture's colour (default 1).
        clip : (first, polygon), optional
            As :func:`facemime.render.cpu.render_textured`'s.

        Returns
        -------
        (y1 - y0, x1 - x0, 3) ndarray of uint8
        """
        x0, y0, x1, y1 = window
        ww, wh = x1 - x0, y1 - y0
        mesh = self._mesh_data(screen, triangles, uv, photo, shading, (x0, y0), window, clip)
        rows, cols = mouth_box
        box = (cols.start, rows.start, mouth.shape[1], mouth.shape[0])
        front = dict(radius=int(radius), origin=(x0, y0), mouth=np.asarray(mouth, "f4"),
                     mouth_box=box, mouth_colour=tuple(c / 255.0 for c in mouth_colour),
                     photo=photo)
        raw = self._on_gl_thread(self._render, mesh, ww, wh, int(supersample),
                                 (0.0, 0.0, 0.0, 0.0), front)
        return raw[..., :3]

    @staticmethod
    def _mesh_data(screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                   texture: np.ndarray, shading: np.ndarray | None,
                   origin: tuple[int, int], window: tuple[int, int, int, int],
                   clip: Clip | None = None) -> tuple:
        """(vertex rows, triangles, texture, depth bound, clip mask or None) of a mesh in a
        window. The clipped triangles' vertices are flagged (they are the mouth's own,
        used by no other triangle); the mask is the polygon's by pixel centre, uint8."""
        s = np.asarray(screen, dtype=np.float64)
        tri = np.asarray(triangles, dtype=np.int64)
        th, tw = texture.shape[:2]
        shade = np.ones(len(s)) if shading is None else np.asarray(shading, dtype=np.float64)
        uvn = np.asarray(uv, dtype=np.float64) / [tw, th]
        flagged = np.zeros(len(s))
        mask = None
        if clip is not None and clip[0] < len(tri):
            flagged[np.unique(tri[clip[0]:])] = 1.0
            mask = polygon_mask(clip[1], window).astype(np.uint8) * np.uint8(255)
        data = np.column_stack([s[:, 0] - origin[0], s[:, 1] - origin[1], s[:, 2], uvn,
                                shade, flagged]).astype("f4")
        return (data, tri, texture, float(np.abs(s[:, 2]).max(initial=0.0) * 1.01 + 1.0),
                mask)

    def _on_gl_thread(self, call, *args):
        """Run ``call(*args)`` on the GL thread, with this context current; its result."""
        if self._released:
            raise RuntimeError("the GL renderer has been released")

        def run():
            with self.ctx:  # current on this thread (another renderer's may have been)
                return call(*args)

        return self._gl_thread.submit(run).result()

    def _render(self, mesh: tuple, width: int, height: int, k: int,
                clear: tuple[float, float, float, float], front: dict | None
                ) -> np.ndarray:
        """(height, width, 4) uint8: the resolved mesh (colour premultiplied by coverage
        where ``clear`` is transparent black), or with ``front`` the front composite."""
        data, tri, texture, depth, mask = mesh
        big, small, resolved = self._framebuffers(width, height, k)
        ctx = self.ctx
        vbo = ctx.buffer(data.tobytes())
        ibo = ctx.buffer(tri.astype("i4").tobytes())
        vao = ctx.vertex_array(self.program, [(vbo, "3f 2f 1f 1f", "position", "uv", "shade",
                                               "clipped")], index_buffer=ibo)
        clip_tex = self._no_clip  # nothing flagged: never read
        if mask is not None:
            clip_tex = ctx.texture((mask.shape[1], mask.shape[0]), 1,
                                   np.ascontiguousarray(mask).tobytes())
            clip_tex.filter = (self._moderngl.NEAREST, self._moderngl.NEAREST)
        raw = np.empty((height, width, 4), np.uint8)
        try:
            big.use()
            ctx.enable(self._moderngl.DEPTH_TEST | self._moderngl.CULL_FACE)
            ctx.front_face = "cw"  # the image's rows are flipped in the vertex shader
            ctx.cull_face = "back"
            big.clear(*clear, depth=1.0)
            big.viewport = (0, 0, width, height)
            self.program["size"].value = (width, height)
            self.program["depth"].value = depth
            self.program["tex"].value = 0
            self._texture(texture).use(0)
            self.program["clip"].value = 1
            clip_tex.use(1)
            vao.render(self._moderngl.TRIANGLES)
            # Resolving the samples averages them: colour premultiplied by coverage.
            ctx.copy_framebuffer(small, big)
            if front is None:
                small.read_into(raw, viewport=(0, 0, width, height), components=4)
            else:
                self._composite_front(resolved, width, height, front).read_into(
                    raw, viewport=(0, 0, width, height), components=4)
        finally:
            vao.release()
            vbo.release()
            ibo.release()
            if clip_tex is not self._no_clip:
                clip_tex.release()
        return raw

    def _composite_front(self, resolved, width: int, height: int, front: dict):
        """The two passes of the front view; returns the framebuffer that holds it."""
        ctx = self.ctx
        rows, rows_fbo, out_fbo = self._pass_buffers(width, height)
        ctx.disable(self._moderngl.DEPTH_TEST | self._moderngl.CULL_FACE)
        mouth = front["mouth"]
        mh, mw = mouth.shape
        mouth_tex = ctx.texture((max(mw, 1), max(mh, 1)), 1,
                                mouth.tobytes() if mouth.size else np.zeros(1, "f4").tobytes(),
                                dtype="f4")
        try:
            rows_fbo.use()
            rows_fbo.viewport = (0, 0, width, height)
            resolved.use(0)
            self._blur["resolved"].value = 0
            self._blur["size"].value = (width, height)
            self._blur["radius"].value = front["radius"]
            self._quads[0].render(self._moderngl.TRIANGLE_STRIP)
            out_fbo.use()
            out_fbo.viewport = (0, 0, width, height)
            rows.use(1)
            self._texture(front["photo"]).use(2)
            mouth_tex.use(3)
            program = self._composite
            for name, value in (("resolved", 0), ("rows", 1), ("photo", 2), ("mouth", 3),
                                ("size", (width, height)), ("radius", front["radius"]),
                                ("origin", front["origin"]),
                                ("mouth_box", front["mouth_box"]),
                                ("mouth_colour", front["mouth_colour"])):
                program[name].value = value
            self._quads[1].render(self._moderngl.TRIANGLE_STRIP)
        finally:
            mouth_tex.release()
        return out_fbo

    def release(self) -> None:
        """Free the GL objects and the context, and end the GL thread (idempotent)."""
        if self._released:
            return
        self._on_gl_thread(self._release)
        self._released = True
        self._gl_thread.submit(self.ctx.release).result()  # not current any more
        self._gl_thread.shutdown()

    def _release(self) -> None:
        for objects in (*self._targets.values(), *self._passes.values(), self._quads):
            for obj in objects:
                obj.release()
        self._targets.clear()
        self._passes.clear()
        self._quad.release()
        self._no_clip.release()
        self._blur.release()
        self._composite.release()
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
            # moderngl annotates backend as a dict; it is the name of the backend.
            ctx = moderngl.create_standalone_context(backend="egl")  # type: ignore[arg-type]
        else:
            ctx = moderngl.create_standalone_context()
    except Exception as exc:
        raise GLUnavailable(f"no OpenGL context: {exc}") from exc
    try:
        return GLRenderer(ctx, gl_thread)
    except Exception as exc:
        ctx.release()
        raise GLUnavailable(f"the OpenGL context cannot run the shaders: {exc}") from exc
