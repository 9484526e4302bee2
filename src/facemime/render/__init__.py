"""Rendering the animated mask: an OpenGL renderer and a CPU one with the same interface.

:func:`get_renderer` gives the renderer by name: ``gl`` (moderngl, headless EGL on
Linux), ``cpu`` (the numpy rasterizer, bit-for-bit repeatable) or ``auto`` (GL where a
context can be created, else CPU). Both have ``name``, ``render_textured(screen,
triangles, uv, texture, width, height, *, shading=None, supersample=2) -> (colour,
coverage)`` and ``render_window`` (the same arguments), which returns only the window
the mesh can touch and its origin: ``(colour, coverage, (x0, y0))``.
"""

from __future__ import annotations

import logging
from functools import lru_cache
from types import SimpleNamespace

from ..errors import UsageError

__all__ = ["get_renderer", "RENDERERS"]

log = logging.getLogger(__name__)

RENDERERS = ("auto", "gl", "cpu")


@lru_cache(maxsize=1)
def _cpu():
    from .cpu import render_textured, render_window

    return SimpleNamespace(name="cpu", render_textured=render_textured,
                           render_window=render_window)


@lru_cache(maxsize=1)
def _gl():
    """The GL renderer, or the reason there is none (remembered: tried once)."""
    from .gl import GLUnavailable, create_gl_renderer

    try:
        return create_gl_renderer()
    except GLUnavailable as exc:
        log.info("rendering on the CPU: %s", exc)
        return exc


def get_renderer(name: str = "auto"):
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
