"""The web viewer: a folder that plays the driver video beside the animated face.

Building the folder (:mod:`.build`: :func:`build_view`) and serving it (:mod:`.serve`:
:func:`serve` on 127.0.0.1 with byte ranges) are apart: a folder once built can be
served, copied or opened by any static server.
"""

from __future__ import annotations

from .build import (
    VIEW_FORMAT,
    ViewerNotBuiltError,
    browser_playable,
    build_view,
    driver_video,
    find_driver,
    viewer_script,
)
from .serve import ViewServer, serve

__all__ = ["VIEW_FORMAT", "build_view", "serve", "ViewServer", "viewer_script",
           "browser_playable", "driver_video", "find_driver", "ViewerNotBuiltError"]
