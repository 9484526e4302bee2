"""Rendering the animated mask: an OpenGL renderer and a CPU one with the same interface.

:func:`get_renderer` gives the renderer by name: ``gl`` (moderngl, headless EGL on
Linux), ``cpu`` (the numpy rasterizer, bit-for-bit repeatable) or ``auto`` (GL where a
context can be created, else CPU). Both are a :class:`Renderer`.

The modules, in the order a frame is made: :mod:`.cpu` and :mod:`.gl` rasterise;
:mod:`.eyes`, :mod:`.gaze`, :mod:`.mouth` and :mod:`.head` add the layers a face needs
(lids, irises, the mouth's inside, the head behind the mask); :mod:`.compose` composites
the views; :mod:`.draw` and :mod:`.overlay` draw landmarks and meshes over frames.
"""

from __future__ import annotations

import logging
from functools import lru_cache
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..errors import UsageError

if TYPE_CHECKING:
    from .cpu import Clip

__all__ = ["get_renderer", "Renderer", "RENDERERS"]

log = logging.getLogger(__name__)

RENDERERS = ("auto", "gl", "cpu")


class Renderer(Protocol):
    """What the views need of a renderer (:class:`~.cpu.CPURenderer`,
    :class:`~.gl.GLRenderer`).

    ``screen`` is (V, 3) pixel positions and depth, ``triangles`` (T, 3), ``uv`` (V, 2)
    texture pixels into ``texture`` (H, W, 3); ``shading`` an optional (V,) factor;
    ``clip`` an optional ``(first, polygon)``: the triangles from ``first`` on drawn only
    inside the polygon (:data:`~.cpu.Clip`).
    """

    #: ``cpu`` or ``gl``.
    name: str
    #: Whether the front view's compositing runs in the renderer's shaders
    #: (``render_front``, the GL renderer on a hardware GPU) rather than in numpy.
    composite_in_shaders: bool

    def render_textured(self, screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                        texture: np.ndarray, width: int, height: int, *,
                        shading: np.ndarray | None = None, supersample: int = 2,
                        clip: Clip | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) premultiplied colour and (H, W) coverage of the whole frame."""
        ...

    def render_window(self, screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                      texture: np.ndarray, width: int, height: int, *,
                      shading: np.ndarray | None = None, supersample: int = 2,
                      clip: Clip | None = None
                      ) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        """Colour and coverage of only the window the mesh can touch, and its origin."""
        ...

    def render_over(self, screen: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                    texture: np.ndarray, width: int, height: int, *,
                    background: tuple[int, int, int], shading: np.ndarray | None = None,
                    supersample: int = 2, clip: Clip | None = None
                    ) -> tuple[np.ndarray, tuple[int, int]]:
        """The mesh's window over a plain background, uint8, and its origin."""
        ...


@lru_cache(maxsize=1)
def _cpu() -> Renderer:
    from .cpu import CPURenderer

    return CPURenderer()


@lru_cache(maxsize=1)
def _gl():
    """The GL renderer, or the reason there is none (remembered: tried once)."""
    from .gl import GLUnavailable, create_gl_renderer

    try:
        return create_gl_renderer()
    except GLUnavailable as exc:
        log.info("rendering on the CPU: %s", exc)
        return exc


def get_renderer(name: str = "auto") -> Renderer:
    """The renderer called ``name`` (``auto``, ``gl`` or ``cpu``), created once.

    Raises
    ------
    UsageError
        For an unknown name, or ``gl`` where no OpenGL context can be created.
    """
    from .gl import GLUnavailable

    if name == "cpu":
        return _cpu()
    if name not in RENDERERS:
        raise UsageError(f"unknown renderer {name!r}; expected one of {', '.join(RENDERERS)}")
    renderer = _gl()
    if isinstance(renderer, GLUnavailable):
        if name == "gl":
            raise UsageError(f"the GL renderer is not available here: {renderer}")
        return _cpu()
    return renderer
