"""Serving a viewer folder on 127.0.0.1, with the byte ranges a browser needs to seek in a
video (:func:`serve`, :class:`ViewServer`)."""

from __future__ import annotations

import errno
import http.server
import logging
import os
import threading
from pathlib import Path

from ..errors import OptionError, UsageError

__all__ = ["serve", "ViewServer"]

log = logging.getLogger(__name__)


class _Handler(http.server.SimpleHTTPRequestHandler):
    """Static files with single byte ranges (``Range: bytes=a-b``), quietly."""

    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map,
                      ".js": "text/javascript", ".glb": "model/gltf-binary",
                      ".json": "application/json", ".mp4": "video/mp4"}

    def log_message(self, format: str, *args) -> None:
        log.debug("%s - %s", self.address_string(), format % args)

    def end_headers(self) -> None:
        self.send_header("Cache-Control", "no-store")
        self.send_header("Accept-Ranges", "bytes")
        super().end_headers()

    def send_head(self):  # type: ignore[override]
        spec = self.headers.get("Range")
        path = Path(self.translate_path(self.path))
        if not spec or not path.is_file():
            return super().send_head()
        size = path.stat().st_size
        try:
            unit, _, ranges = spec.partition("=")
            first, _, last = ranges.split(",")[0].strip().partition("-")
            if unit.strip() != "bytes":
                raise ValueError(spec)
            if first:
                start, end = int(first), int(last) if last else size - 1
            else:
                start, end = max(0, size - int(last)), size - 1
        except ValueError:
            return super().send_head()
        if start >= size or start > end:
            self.send_response(416)
            self.send_header("Content-Range", f"bytes */{size}")
            self.end_headers()
            return None
        end = min(end, size - 1)
        f = open(path, "rb")
        f.seek(start)
        self.send_response(206)
        self.send_header("Content-Type", self.guess_type(str(path)))
        self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
        self.send_header("Content-Length", str(end - start + 1))
        self.end_headers()
        self._remaining = end - start + 1
        return f

    def copyfile(self, source, outputfile) -> None:  # type: ignore[override]
        remaining = getattr(self, "_remaining", None)
        if remaining is None:
            return super().copyfile(source, outputfile)
        self._remaining = None
        while remaining > 0:
            chunk = source.read(min(65536, remaining))
            if not chunk:
                break
            outputfile.write(chunk)
            remaining -= len(chunk)


class ViewServer:
    """An HTTP server of one folder on 127.0.0.1, in a thread of its own.

    The port is taken when the server is made, so that a port in use is known before
    any work; the folder may be set (:attr:`folder`) until :meth:`start`.

    Parameters
    ----------
    folder : path-like or None
    port : int, default 0
        0: a free port.

    Raises
    ------
    OptionError
        If the port is not a port number, 0 to 65535.
    UsageError
        If the port is in use (or not allowed).
    """

    def __init__(self, folder: str | os.PathLike[str] | None, *, port: int = 0):
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise OptionError("{0} must be a port number 0..65535, got {value!r}", "port",
                              value=port)
        self.folder = None if folder is None else Path(folder)

        def handler(*args, **kwargs):
            return _Handler(*args, directory=str(self.folder), **kwargs)

        try:
            self._server = http.server.ThreadingHTTPServer(("127.0.0.1", port), handler)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise UsageError(f"port {port} on 127.0.0.1 is in use: choose another with "
                                 "--port, or leave --port out for a free one") from None
            raise UsageError(f"cannot serve on 127.0.0.1 port {port}: {exc.strerror}") from None
        self._server.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        """The port it listens on."""
        return int(self._server.server_address[1])

    @property
    def url(self) -> str:
        """``http://127.0.0.1:PORT/``."""
        return f"http://127.0.0.1:{self.port}/"

    def start(self) -> ViewServer:
        """Serve in a background thread; returns self."""
        if self.folder is None:
            raise ValueError("set the folder to serve before starting")
        self._thread = threading.Thread(target=self._server.serve_forever, name="facemime-view",
                                        daemon=True)
        self._thread.start()
        return self

    def wait(self) -> None:
        """Block until the server stops (Ctrl-C in the foreground)."""
        if self._thread is not None:
            self._thread.join()

    def close(self) -> None:
        """Stop serving and free the port."""
        if self._thread is not None:
            self._server.shutdown()
            self._thread.join()
            self._thread = None
        self._server.server_close()

    def __enter__(self) -> ViewServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve(folder: str | os.PathLike[str], *, port: int = 0) -> ViewServer:
    """Start serving ``folder`` on 127.0.0.1 (a free port by default); see :class:`ViewServer`."""
    return ViewServer(folder, port=port).start()
