"""The web viewer: a folder that plays the driver video beside the animated face.

:func:`build_view` writes the folder: ``index.html`` and ``viewer.js`` (three.js and the
page's code, bundled by ``make viewer`` from ``js/viewer.js`` and the project's
``package.json`` into this package's ``static/``), ``face.glb`` (the glTF export),
``data.json`` (times and action-unit curves for the plot) and ``driver.mp4`` (the driver
video, transcoded to H.264 where a browser could not play it). :func:`serve` serves it
on 127.0.0.1 with byte ranges, which a browser needs to seek in a video. Nothing is
fetched from elsewhere: the page works offline.
"""

from __future__ import annotations

import errno
import http.server
import json
import logging
import os
import shutil
import tempfile
import threading
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import FacemimeError, InputError, OptionError, OutputError, UsageError
from ..io.files import _umask
from ..model.candide import CandideModel
from ..performance import Performance, find_source
from ..retarget.target import Target

__all__ = ["VIEW_FORMAT", "build_view", "serve", "ViewServer", "viewer_script",
           "browser_playable", "driver_video", "find_driver", "ViewerNotBuiltError"]

log = logging.getLogger(__name__)

VIEW_FORMAT = "facemime.view/1"
#: A file in the folder that says it was made by :func:`build_view` (and may be replaced).
MARKER = ".facemime-view"


class ViewerNotBuiltError(FacemimeError):
    """The viewer's JavaScript bundle is not in the package (``make viewer`` builds it)."""


def viewer_script() -> Path:
    """The bundled ``viewer.js`` in the package's static files.

    Raises
    ------
    ViewerNotBuiltError
        If it has not been built (it needs npm: ``make viewer``).
    """
    path = Path(str(resources.files(__package__) / "static" / "viewer.js"))
    if not path.is_file():
        raise ViewerNotBuiltError(
            f"this facemime has no viewer JavaScript ({path} is missing): it was built "
            "without npm; install a wheel made by 'make dist', or run 'make viewer' in a "
            "source folder")
    return path


def driver_video(path: str | os.PathLike[str]) -> Path:
    """``path`` of a driver video to show, checked before any work: it must be a file.

    Raises
    ------
    InputError
        If there is no such file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"driver video {str(path)!r} does not exist")
    return path


def find_driver(performance: Performance, beside: str | os.PathLike[str],
                driver: str | os.PathLike[str] | None = None) -> Path | None:
    """The driver video to show beside a performance.

    Parameters
    ----------
    performance : Performance
    beside : path-like
        The performance's ``PERF.json``: its source video is looked for as written,
        then beside it (:func:`~facemime.performance.find_source`).
    driver : path-like, optional
        The video to show instead (checked by :func:`driver_video`).

    Returns
    -------
    Path or None
        None where the source video is in neither place (with a warning).
    """
    if driver is not None:
        return driver_video(driver)
    found = find_source(performance.source, beside=beside)
    if found is None and performance.source.get("path"):
        log.warning("the driver video %s is not there (nor beside %s): showing the face "
                    "only (--driver VIDEO names it)", performance.source["path"],
                    os.fspath(beside))
    return found


def browser_playable(path: str | os.PathLike[str]) -> bool:
    """Whether a browser plays ``path`` as it is: an MP4 of H.264 in yuv420p (or none)."""
    import av

    if Path(path).suffix.lower() not in (".mp4", ".m4v"):
        return False
    try:
        with av.open(str(path)) as container:
            streams = container.streams.video
            if not streams:
                return False
            context = streams[0].codec_context
            return context.name == "h264" and str(context.pix_fmt) == "yuv420p"
    except (av.error.FFmpegError, OSError):
        return False


def _transcode(source: Path, out: Path, fps: float) -> None:
    """Re-encode a video as H.264 / yuv420p / faststart MP4 (every frame, in order)."""
    from ..io.video import VideoWriter
    from ..tracking.frames import open_frames

    with VideoWriter(out, fps=fps, crf=23) as video:
        for frame in open_frames(source):
            video.write(frame.image)


def view_data(performance: Performance, *, video: str | None, title: str,
              relative: bool = False) -> dict:
    """The ``data.json`` of the page: times, the morph weights and the unit names."""
    from ..export.gltf import weight_track

    weights = np.round(weight_track(performance, relative=relative), 5) + 0.0
    return {
        "format": VIEW_FORMAT,
        "title": title,
        "fps": float(performance.source.get("fps") or 25.0),
        "time": np.round(performance.time, 6).tolist(),
        "offset": float(performance.time[0]),
        "success": np.asarray(performance.success, bool).tolist(),
        "units": [{"id": u, "name": n} for u, n in
                  zip(performance.action_unit_ids, performance.action_unit_names, strict=True)],
        "weights": weights.tolist(),
        "glb": "face.glb",
        "video": video,
    }


def build_view(folder: str | os.PathLike[str] | None, performance: Performance,
               model: CandideModel, *, target: Target | None = None,
               driver: str | os.PathLike[str] | None = None, head_motion: bool = False,
               relative: bool = False) -> Path:
    """Write the viewer's folder for a performance.

    Parameters
    ----------
    folder : path-like or None
        Where to put it: a new folder, or one a previous call made (it is replaced).
        None: a new temporary folder (the caller removes it).
    performance : Performance
    model : CandideModel
    target : Target, optional
        The face to animate (default: the bare mask).
    driver : path-like, optional
        The driver video, shown beside the face; copied if a browser plays it,
        transcoded to H.264 MP4 otherwise.
    head_motion : bool, default False
        Move the face's head as the driver's moves.
    relative : bool, default False
        Action units relative to the driver's neutral frame, as ``animate`` uses them.

    Returns
    -------
    Path
        The folder, complete: it is built beside under a temporary name and renamed.

    Raises
    ------
    ViewerNotBuiltError
        If the viewer's JavaScript has not been built.
    InputError
        If the driver video is missing.
    OutputError
        If ``folder`` exists and was not made by this function.
    """
    from ..export.gltf import write_gltf

    script = viewer_script()
    if driver is not None:
        driver = driver_video(driver)
    final = None if folder is None else Path(folder)
    if final is not None:
        if final.exists() and not (final / MARKER).is_file():
            if not final.is_dir() or any(final.iterdir()):
                raise OutputError(f"{str(final)!r} exists and is not a facemime view folder: "
                                  "choose a new folder")
        parent = final.parent if str(final.parent) else Path(".")
        if not parent.is_dir():
            raise OutputError(f"output folder {str(parent)!r} does not exist")
        work = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".part", dir=parent))
    else:
        work = Path(tempfile.mkdtemp(prefix="facemime-view-"))
    try:
        shutil.copyfile(Path(str(resources.files(__package__) / "index.html")),
                        work / "index.html")
        shutil.copyfile(script, work / "viewer.js")
        legal = script.with_name("viewer.js.LEGAL.txt")
        if legal.is_file():  # the licences of what the bundle holds (three.js)
            shutil.copyfile(legal, work / "viewer.js.LEGAL.txt")
        write_gltf(work / "face.glb", performance, model, target=target,
                   head_motion=head_motion, relative=relative)
        video = None
        if driver is not None:
            video = "driver.mp4"
            if browser_playable(driver):
                shutil.copyfile(driver, work / video)
            else:
                log.info("transcoding %s to H.264 for the browser", driver)
                _transcode(Path(driver), work / video,
                           float(performance.source.get("fps") or 25.0))
        name = Path(str(performance.source.get("path") or "performance")).name
        title = name + (f" \u2192 {target.name}" if target is not None else "")
        with open(work / "data.json", "w", encoding="utf-8") as f:
            json.dump(view_data(performance, video=video, title=title, relative=relative), f,
                      separators=(",", ":"), allow_nan=False)
        (work / MARKER).write_text("made by facemime view; may be replaced by it\n")
        os.chmod(work, 0o777 & ~_umask())  # mkdtemp made it private
        if final is None:
            return work
        if final.exists():
            shutil.rmtree(final)
        os.replace(work, final)
        return final
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise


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
