"""Live frames: a camera, a network stream, or a file played at its own pace.

A :class:`LiveSource` decodes on a thread of its own (PyAV) into a one-frame slot
(:class:`NewestFrame`): the consumer always takes the newest frame, and a frame it had
no time for is replaced and counted as dropped, never queued, so latency cannot grow.
A file with ``realtime`` is paced to its timestamps, as a camera delivers frames; that
is how the tests and benchmarks play a camera.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["LiveInput", "LiveFrameIn", "NewestFrame", "LiveSource", "camera_input",
           "StreamStalled", "STALL_S"]

#: A source that delivers no frame for this long (seconds) has stalled.
STALL_S = 5.0


class StreamStalled(InputError):
    """The live source stopped delivering frames."""


@dataclass(frozen=True)
class LiveInput:
    """Where live frames come from.

    Attributes
    ----------
    url : str
        What PyAV opens: a file, ``rtsp://``/``http://`` address, or a device.
    format : str or None
        PyAV's input format (``v4l2``, ``avfoundation``, ``dshow`` for cameras).
    realtime : bool
        Pace a file to its timestamps (a camera or stream is paced by itself).
    label : str
        For messages.
    every_frame : bool
        A file not paced: every frame is fitted, the decoder waiting for the fit (no
        frame is dropped; it runs as fast as the fit).
    """

    url: str
    format: str | None = None
    realtime: bool = False
    label: str = ""
    every_frame: bool = False


def camera_input(index: str) -> LiveInput:
    """The input of camera ``index`` (``0``; on Windows a DirectShow device name)."""
    if sys.platform.startswith("linux"):
        device = index if index.startswith("/dev/") else f"/dev/video{int(index)}"
        return LiveInput(device, "v4l2", label=f"camera {index}")
    if sys.platform == "darwin":
        return LiveInput(f"{index}:none", "avfoundation", label=f"camera {index}")
    return LiveInput(f"video={index}", "dshow", label=f"camera {index}")


@dataclass(frozen=True)
class LiveFrameIn:
    """A decoded frame and when it was decoded.

    Attributes
    ----------
    index : int
        Its number among the frames decoded.
    time : float
        Its timestamp, seconds from the source's start.
    image : (H, W, 3) ndarray of uint8
    decoded : float
        ``time.perf_counter()`` when it was ready: latency is measured from here.
    """

    index: int
    time: float
    image: np.ndarray
    decoded: float


class NewestFrame:
    """A one-frame slot: ``put`` replaces, ``take`` waits for a frame not taken yet."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._frame: LiveFrameIn | None = None
        self._closed = False
        self._error: BaseException | None = None
        self.dropped = 0
        self.put_count = 0

    def put(self, frame: LiveFrameIn, *, wait: bool = False,
            stop: threading.Event | None = None) -> None:
        """Put ``frame`` in the slot, replacing (and counting as dropped) one not taken;
        with ``wait``, first wait until the last one is taken (or ``stop`` is set)."""
        with self._cond:
            while wait and self._frame is not None and not (stop and stop.is_set()):
                self._cond.wait(0.1)
            if self._frame is not None:
                self.dropped += 1  # never taken: replaced by a newer one
            self._frame = frame
            self.put_count += 1
            self._cond.notify_all()

    @property
    def error(self) -> BaseException | None:
        """What the producer closed the slot with, if anything."""
        return self._error

    def close(self, error: BaseException | None = None) -> None:
        """No more frames (``error``: why, raised by :meth:`take` once the slot is empty)."""
        with self._cond:
            self._closed = True
            self._error = error
            self._cond.notify_all()

    def take(self, timeout: float) -> LiveFrameIn | None:
        """The newest frame not yet taken; None once closed and empty.

        Raises
        ------
        StreamStalled
            If no frame arrives within ``timeout`` seconds.
        BaseException
            What the producer closed the slot with.
        """
        with self._cond:
            end = time.monotonic() + timeout
            while self._frame is None and not self._closed:
                left = end - time.monotonic()
                if left <= 0:
                    raise StreamStalled(f"no frame for {timeout:g} s: the source stalled")
                self._cond.wait(left)
            frame, self._frame = self._frame, None
            self._cond.notify_all()
            if frame is None and self._error is not None:
                raise self._error
            return frame


class LiveSource:
    """Decodes a :class:`LiveInput` on a thread into a :class:`NewestFrame`.

    Use as an iterator of :class:`LiveFrameIn` (the newest each time); ``close()`` stops
    the thread. ``decoded`` and ``dropped`` count frames.

    Raises
    ------
    InputError
        (when iterated) If the input cannot be opened or holds no video.
    StreamStalled
        If no frame arrives for ``stall_s`` seconds.
    """

    def __init__(self, source: LiveInput, *, stall_s: float = STALL_S) -> None:
        self.source = source
        self.stall_s = stall_s
        self.slot = NewestFrame()
        self._stop = threading.Event()
        self.width = self.height = 0
        self.fps = 0.0
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="facemime-decode", daemon=True)
        self._thread.start()
        self._ready.wait(timeout=30.0)
        if self.slot.error is not None and self.slot.put_count == 0:
            raise self.slot.error

    @property
    def decoded(self) -> int:
        return self.slot.put_count

    @property
    def dropped(self) -> int:
        return self.slot.dropped

    def _open(self):
        import av

        s = self.source
        options = {"rtsp_transport": "tcp"} if s.url.startswith("rtsp://") else {}
        try:
            container = av.open(s.url, format=s.format, options=options, timeout=10.0)
        except (av.FFmpegError, OSError) as exc:
            raise InputError(f"cannot open {s.label or s.url!r}: {exc}") from exc
        if not container.streams.video:
            container.close()
            raise InputError(f"{s.label or s.url!r} holds no video")
        return container

    def _run(self) -> None:
        try:
            container = self._open()
        except BaseException as exc:
            self.slot.close(exc)
            self._ready.set()
            return
        try:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            self.width, self.height = stream.codec_context.width, stream.codec_context.height
            self.fps = float(stream.average_rate or stream.guessed_rate or 30)
            self._ready.set()
            self._decode(container, stream)
            self.slot.close()
        except BaseException as exc:  # a broken stream: what was decoded stays
            import av

            if isinstance(exc, av.FFmpegError):
                exc = InputError(f"{self.source.label or self.source.url!r}: {exc}")
            self.slot.close(exc)
        finally:
            self._ready.set()
            container.close()

    def _decode(self, container, stream) -> None:
        start_wall: float | None = None
        first: float | None = None
        index = 0
        for frame in container.decode(stream):
            if self._stop.is_set():
                return
            stamp = float(frame.time) if frame.time is not None else index / (self.fps or 30)
            first = stamp if first is None else first
            t = stamp - first  # from the first frame, as facemime's tracks count time
            if self.source.realtime:
                if start_wall is None:
                    start_wall = time.perf_counter()
                delay = start_wall + t - time.perf_counter()
                if delay > 0 and self._stop.wait(delay):
                    return
            image = frame.to_ndarray(format="rgb24")
            self.slot.put(LiveFrameIn(index, t, image, time.perf_counter()),
                          wait=self.source.every_frame, stop=self._stop)
            index += 1

    def __iter__(self) -> Iterator[LiveFrameIn]:
        while True:
            frame = self.slot.take(self.stall_s)
            if frame is None:
                return
            yield frame

    def close(self) -> None:
        """Stop decoding (idempotent)."""
        self._stop.set()
        self._thread.join(timeout=5.0)


def input_of(path_or_url: str, *, realtime: bool) -> LiveInput:
    """The :class:`LiveInput` of ``--input``: a file (checked here) or a stream address."""
    if "://" in path_or_url:
        return LiveInput(path_or_url, label=path_or_url)
    path = Path(path_or_url)
    if not path.exists() or path.is_dir():  # a file, or a pipe another program writes
        raise InputError(f"no such video: {path_or_url!r}")
    return LiveInput(str(path), realtime=realtime, label=path.name, every_frame=not realtime)
