"""Frames in: RGB images with timestamps from videos, photos and image sequences.

One entry point, :func:`open_frames`, takes

- any video PyAV decodes (mp4, avi, wmv, mpg, mov, webm, mkv, ...),
- a single image (png, jpg, ppm, bmp, tiff, webp, ...),
- a folder of images, or a glob pattern (``shots/*.png``), in natural order
  (``frame2`` before ``frame10``),

and returns a :class:`FrameReader`: iterate it for :class:`Frame` objects, streamed
one at a time, so memory does not grow with the length of a video. A partly corrupt
video yields every frame that decodes; :attr:`FrameReader.failed` then counts what
did not.
"""

from __future__ import annotations

import contextlib
import dataclasses
import glob
import logging
import os
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import frame_rate
from ..errors import InputError

__all__ = ["Frame", "SourceInfo", "FrameReader", "open_frames", "natural_key", "IMAGE_SUFFIXES"]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = frozenset(
    {".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".pbm", ".pnm", ".bmp", ".tif", ".tiff", ".webp"}
)
#: Frame rate given to image sequences unless the caller says otherwise.
DEFAULT_SEQUENCE_FPS = 25.0


@dataclass(frozen=True, eq=False)
class Frame:
    """One decoded frame.

    Attributes
    ----------
    index : int
        0-based position among the frames yielded.
    time : float
        Presentation time in seconds from the start of the source.
    image : (H, W, 3) ndarray of uint8
        RGB pixels.
    """

    index: int
    time: float
    image: np.ndarray


@dataclass(frozen=True)
class SourceInfo:
    """What is known about a source before decoding it.

    Attributes
    ----------
    path : str
        The video, image, folder or pattern as given.
    kind : str
        ``video``, ``image`` (a single still) or ``sequence`` (several images).
    width, height : int
        Frame size in pixels.
    fps : float
        Frames per second (nominal for videos; as chosen for sequences; 0 for a still).
    n_frames : int or None
        Number of frames, if the container says or the source is a list of images (for
        a video without a count, estimated from its duration).
    rotation : int
        Degrees counter-clockwise that a video's display matrix turns its stored frames
        (a phone's portrait video: 90 or -90); the frames come turned, and ``width`` and
        ``height`` are those of the displayed frames.
    counted : bool
        Whether ``n_frames`` is a count (not an estimate), so that fewer frames decoded
        means frames were lost.
    """

    path: str
    kind: str
    width: int
    height: int
    fps: float
    n_frames: int | None
    rotation: int = 0
    counted: bool = True

    @property
    def is_still(self) -> bool:
        """True for a single image (tracked in IMAGE mode)."""
        return self.kind == "image"


def natural_key(name: str) -> list[object]:
    """Sort key that orders embedded numbers by value: ``img2`` < ``img10``."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _rgb(im) -> np.ndarray:
    """(H, W, 3) uint8 of a PIL image; 16- and 32-bit grey scaled down, not clipped."""
    if im.mode.startswith("I"):  # I;16, I;16B, I;16L, I: integers beyond 8 bits
        grey = np.asarray(im, dtype=np.float64)
        top = 65535.0 if im.mode.startswith("I;16") or grey.max(initial=0) <= 65535 \
            else float(grey.max())
        grey = np.rint(np.clip(grey, 0, top) * (255.0 / top)).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=2)
    return np.asarray(im.convert("RGB"))


@contextlib.contextmanager
def _opened(path: Path) -> Iterator[Any]:
    """A PIL image of ``path`` in its displayed orientation, or an InputError: unreadable,
    or larger than PIL's limit on pixels (``Image.MAX_IMAGE_PIXELS``, 89 million)."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    bombs = (Image.DecompressionBombError, Image.DecompressionBombWarning)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                yield ImageOps.exif_transpose(im)
    except bombs as exc:
        raise InputError(f"image {str(path)!r} is too large: {exc}") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise InputError(f"cannot read image {str(path)!r}: {exc}") from exc


def _read_image(path: Path) -> np.ndarray:
    with _opened(path) as im:
        return _rgb(im)


def _image_size(path: Path) -> tuple[int, int]:
    with _opened(path) as im:
        return im.size


class FrameReader:
    """Iterable over the frames of one source; see :func:`open_frames`.

    Use it as a context manager, or iterate it to the end, so that a video file is
    closed. Iterating a second time starts again from the first frame.

    Attributes
    ----------
    info : SourceInfo
    decoded : int
        Frames yielded by the last iteration.
    failed : int
        Frames (or packets) that could not be decoded in the last iteration.
    """

    def __init__(self, info: SourceInfo, *, images: list[Path] | None = None):
        self.info = info
        self._images = images
        self.decoded = 0
        self.failed = 0

    def __enter__(self) -> FrameReader:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def __len__(self) -> int:
        if self.info.n_frames is None:
            raise TypeError("the number of frames of this video is not known in advance")
        return self.info.n_frames

    def __iter__(self) -> Iterator[Frame]:
        self.decoded = 0
        self.failed = 0
        if self._images is not None:
            yield from self._iter_images()
        else:
            yield from self._iter_video()

    def _iter_images(self) -> Iterator[Frame]:
        assert self._images is not None
        fps = self.info.fps or DEFAULT_SEQUENCE_FPS
        for i, path in enumerate(self._images):
            image = _read_image(path)
            if image.shape[:2] != (self.info.height, self.info.width):
                raise InputError(
                    f"image {str(path)!r} is {image.shape[1]}x{image.shape[0]}, expected "
                    f"{self.info.width}x{self.info.height} like the first image of the sequence"
                )
            self.decoded += 1
            yield Frame(i, i / fps if self.info.kind == "sequence" else 0.0, image)

    def _iter_video(self) -> Iterator[Frame]:
        import av

        try:
            container = av.open(self.info.path)
        except (av.error.FFmpegError, OSError) as exc:
            raise InputError(f"cannot open video {self.info.path!r}: {exc}") from exc
        try:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            fps = self.info.fps or DEFAULT_SEQUENCE_FPS
            start: float | None = None
            last_time = -np.inf
            turns = _quarter_turns(self.info.rotation)
            packets = container.demux(stream)
            while True:
                try:
                    packet = next(packets)
                except StopIteration:
                    break
                except av.error.FFmpegError as exc:
                    # A damaged container: count what is lost and stop reading.
                    log.warning("stopped reading %s: %s", self.info.path, exc)
                    self.failed += 1
                    break
                try:
                    decoded = packet.decode()
                except av.error.FFmpegError:
                    self.failed += 1
                    continue
                for frame in decoded:
                    if frame.pts is not None and frame.time_base is not None:
                        t = float(frame.pts * frame.time_base)
                        if start is None:
                            start = t
                        t -= start
                    else:
                        t = self.decoded / fps
                    if t <= last_time:  # repeated or missing timestamps: keep order
                        t = last_time + 1.0 / fps
                    last_time = t
                    stored = frame.to_ndarray(format="rgb24")
                    image = np.ascontiguousarray(np.rot90(stored, turns)) if turns else stored
                    yield Frame(self.decoded, t, image)
                    self.decoded += 1
            expected = self.info.n_frames if self.info.counted else None
            if expected and self.decoded < expected:
                self.failed = max(self.failed, expected - self.decoded)
            if self.failed:
                log.warning("%s: %d frames did not decode", self.info.path, self.failed)
        finally:
            container.close()


class _NotAContainer(InputError):
    """PyAV cannot open the file at all (it may still be an image)."""


def _probe_video(path: Path) -> SourceInfo:
    import av

    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError, ValueError) as exc:
        raise _NotAContainer(f"{str(path)!r} is not an image or a video PyAV can read: "
                             f"{exc}") from exc
    with container:
        if not container.streams.video:
            raise InputError(f"{str(path)!r} has no video stream")
        stream = container.streams.video[0]
        ctx = stream.codec_context
        width, height = int(ctx.width or 0), int(ctx.height or 0)
        if width <= 0 or height <= 0:
            raise InputError(f"{str(path)!r}: its video stream has no frame size")
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        fps = float(rate) if rate else 0.0
        n = int(stream.frames or 0)
        counted = n > 0
        if n <= 0 and stream.duration is not None and stream.time_base is not None and fps:
            n = int(round(float(stream.duration * stream.time_base) * fps))
        elif n <= 0 and container.duration and fps:
            n = int(round(container.duration / 1e6 * fps))
        rotation = _display_rotation(container)
    if _quarter_turns(rotation) % 2:
        width, height = height, width
    return SourceInfo(str(path), "video", width, height, fps or DEFAULT_SEQUENCE_FPS, n or None,
                      rotation=rotation, counted=counted)


def _display_rotation(container) -> int:
    """Degrees counter-clockwise the first frame's display matrix turns it (0: none, or
    a first frame that does not decode)."""
    import av

    try:
        frame = next(container.decode(video=0))
    except (StopIteration, av.error.FFmpegError, ValueError):
        return 0
    return int(round(frame.rotation or 0))


def _quarter_turns(rotation: int) -> int:
    """``rotation`` (degrees) as quarter turns counter-clockwise, 0 to 3."""
    return int(round(rotation / 90.0)) % 4


def _image_files(folder: Path) -> list[Path]:
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    return sorted(files, key=lambda p: natural_key(p.name))


def open_frames(source: str | os.PathLike[str], *, fps: float | None = None) -> FrameReader:
    """Open a video, an image, a folder of images or a glob pattern.

    Parameters
    ----------
    source : path-like
        What to read. A string holding ``*``, ``?`` or ``[`` that names no existing file
        is taken as a glob pattern.
    fps : float, optional
        Frame rate to give an image sequence (default 25); ignored for videos.

    Returns
    -------
    FrameReader

    Raises
    ------
    OptionError
        If ``fps`` is not a positive number.
    InputError
        If the source does not exist, holds no images, or is neither image nor video.
    """
    text = os.fspath(source)
    path = Path(text).expanduser()
    if fps is not None:
        fps = frame_rate(fps, "fps")
    if path.is_dir():
        images = _image_files(path)
        if not images:
            kinds = ", ".join(sorted(IMAGE_SUFFIXES))
            raise InputError(f"folder {text!r} holds no images ({kinds})")
        return _sequence(text, images, fps)
    if not path.exists() and any(c in text for c in "*?["):
        matches = [Path(p) for p in glob.glob(os.path.expanduser(text))]
        images = sorted((p for p in matches if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
                        key=lambda p: natural_key(str(p)))
        if not images:
            raise InputError(f"pattern {text!r} matches no images")
        return _sequence(text, images, fps)
    if not path.exists():
        raise InputError(f"input {text!r} does not exist")
    if not path.is_file():
        raise InputError(f"input {text!r} is not a file")
    if path.suffix.lower() in IMAGE_SUFFIXES:
        width, height = _image_size(path)
        return FrameReader(SourceInfo(text, "image", width, height, 0.0, 1), images=[path])
    try:
        info = _probe_video(path)
    except _NotAContainer:
        # Maybe an image with an unusual name.
        try:
            width, height = _image_size(path)
        except InputError:
            raise InputError(f"{text!r} is neither an image nor a video") from None
        return FrameReader(SourceInfo(text, "image", width, height, 0.0, 1), images=[path])
    return FrameReader(dataclasses.replace(info, path=text))


def _sequence(text: str, images: list[Path], fps: float | None) -> FrameReader:
    width, height = _image_size(images[0])
    if len(images) == 1:
        return FrameReader(SourceInfo(text, "image", width, height, 0.0, 1), images=images)
    info = SourceInfo(text, "sequence", width, height, fps or DEFAULT_SEQUENCE_FPS, len(images))
    return FrameReader(info, images=images)
