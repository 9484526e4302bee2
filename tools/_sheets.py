"""Laying pictures out for the tools' sheets."""

from __future__ import annotations

from PIL import Image


def stack(images: list[Image.Image], *, across: bool = False) -> Image.Image:
    """The images one under the other (or, ``across``, side by side), on black."""
    if across:
        out = Image.new("RGB", (sum(i.width for i in images), max(i.height for i in images)))
    else:
        out = Image.new("RGB", (max(i.width for i in images), sum(i.height for i in images)))
    at = 0
    for image in images:
        out.paste(image, (at, 0) if across else (0, at))
        at += image.width if across else image.height
    return out
