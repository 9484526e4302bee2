"""Video out: H.264 MP4 files that browsers and editors play.

:class:`VideoWriter` encodes RGB frames with libx264 in ``yuv420p`` (the pixel format
every player decodes) into an MP4 whose index sits at the front (``+faststart``), so a
browser can start playing before the file has arrived. Odd frame sizes are padded to
even ones, as yuv420p requires. The file is written to a temporary name and renamed
when the writer closes without error.
"""

from __future__ import annotations

import os
import queue
import threading
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from ..errors import OutputError
from .files import FULL, PendingFile, disk_full

__all__ = ["VideoWriter", "fps_fraction"]


def fps_fraction(fps: float) -> Fraction:
    """A frame rate as an exact fraction: 25 -> 25/1, 29.97 -> 30000/1001."""
    if not fps > 0:
        raise ValueError(f"frame rate must be positive, got {fps}")
    return Fraction(fps).limit_denominator(1001)


class VideoWriter:
    """Write RGB frames to an H.264 / yuv420p / faststart MP4.

    Parameters
    ----------
    path : path-like
        The ``.mp4`` file to create.
    fps : float
        Frames per second.
    crf : int, default 20
        x264 constant rate factor (lower is better quality, larger files).
    preset : str, default "veryfast"
        x264 speed preset.
    background : bool, default True
        Encode in a thread of its own, so that making the next frame and encoding this
        one overlap (the encoder releases the GIL). Frames are copied when written.

    Examples
    --------
    >>> with VideoWriter("out.mp4", fps=25) as video:     # doctest: +SKIP
    ...     for image in images:
    ...         video.write(image)
    """

    def __init__(self, path: str | os.PathLike[str], *, fps: float, crf: int = 20,
                 preset: str = "veryfast", background: bool = True):
        self.path = Path(path)
        self.fps = fps_fraction(fps)
        self.crf = crf
        self.preset = preset
        self.frames_written = 0
        self._pending = PendingFile(self.path)
        self._tmp = self._pending.tmp
        self._container: Any = None  # av's OutputContainer once the first frame came
        self._stream: Any = None
        self._size: tuple[int, int] = (0, 0)
        self._queue: queue.Queue | None = queue.Queue(maxsize=4) if background else None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def _open(self, width: int, height: int) -> None:
        import av

        try:
            self._container = av.open(self._tmp, mode="w", format="mp4",
                                      options={"movflags": "+faststart"})
        except (av.error.FFmpegError, OSError) as exc:
            raise OutputError(f"cannot write video {str(self.path)!r}: {exc}") from exc
        stream = self._container.add_stream("libx264", rate=self.fps)
        stream.width, stream.height = width + width % 2, height + height % 2
        stream.pix_fmt = "yuv420p"
        stream.codec_context.time_base = 1 / self.fps
        stream.options = {"crf": str(self.crf), "preset": self.preset}
        self._stream = stream
        self._size = (width, height)

    def write(self, image: np.ndarray) -> None:
        """Append one frame.

        Parameters
        ----------
        image : (H, W, 3) ndarray of uint8
            RGB; every frame must have the size of the first.
        """
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
        height, width = image.shape[:2]
        if self._container is None:
            self._open(width, height)
        if (width, height) != self._size:
            raise ValueError(f"frame {self.frames_written} is {width}x{height}, "
                             f"expected {self._size[0]}x{self._size[1]}")
        if width % 2 or height % 2:
            image = np.pad(image, ((0, height % 2), (0, width % 2), (0, 0)), mode="edge")
        if self._queue is None:
            try:
                self._encode(image, self.frames_written)
            except OSError as exc:  # PyAV's errors are OSErrors too
                raise self._failed(exc) from exc
        else:
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name="facemime-encoder",
                                                daemon=True)
                self._thread.start()
            self._raise_worker_error()
            self._queue.put((np.array(image, copy=True), self.frames_written))
        self.frames_written += 1

    def _encode(self, image: np.ndarray, index: int) -> None:
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts = index
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def _work(self) -> None:
        """The encoder thread: frames from the queue to the file, until None."""
        assert self._queue is not None
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    self._encode(*item)
                except BaseException as exc:
                    self._error = exc

    def _failed(self, exc: BaseException) -> OutputError:
        """The error to raise for ``exc``, raised while encoding or writing the file."""
        if isinstance(exc, OSError) and exc.errno in FULL:
            return disk_full(self.path)
        return OutputError(f"cannot write video {str(self.path)!r}: {exc}")

    def _raise_worker_error(self) -> None:
        if self._error is not None:
            raise self._failed(self._error) from self._error

    def _join(self) -> None:
        if self._thread is not None and self._queue is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None

    def close(self, *, discard: bool = False) -> None:
        """Finish the file, or throw it away with ``discard=True``.

        Raises
        ------
        OutputError
            If no frame was written (the temporary file is removed).
        """
        try:
            self._join()
            if not discard:
                self._raise_worker_error()
            if self._container is not None:
                try:
                    if not discard:
                        for packet in self._stream.encode():
                            self._container.mux(packet)
                    self._container.close()
                except OSError as exc:
                    if discard:
                        raise
                    raise self._failed(exc) from exc
                finally:
                    self._container = None
            if discard:
                self._pending.discard()
                return
            if self.frames_written == 0:
                raise OutputError(f"no frames to write to {str(self.path)!r}")
            self._pending.commit()
        except BaseException:
            self._pending.discard()
            raise

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(discard=exc_type is not None)
