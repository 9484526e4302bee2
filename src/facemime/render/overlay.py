"""``facemime overlay``: tracked landmarks drawn over the frames, as a PNG or an MP4."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .._checks import frame_number
from ..errors import InputError, NoFaceError, UsageError
from ..io import atomic_output, check_writable
from ..io.video import VideoWriter
from ..model.candide import CandideModel
from ..tracking.frames import FrameReader, open_frames
from ..tracking.track import Track
from ..tracking.tracker import ProgressCallback
from .draw import draw_label, draw_landmarks, draw_mesh

__all__ = ["overlay_images", "write_overlay", "check_overlay", "check_track_of", "fitted_mesh",
           "reader_for",
           "OVERLAY_SUFFIXES"]

#: An overlay's outputs: one frame as a PNG, or every frame as an MP4.
OVERLAY_SUFFIXES = (".png", ".mp4")


def check_overlay(output: str | os.PathLike[str], *, frame: int | None = None,
                  source: str | os.PathLike[str] | None = None) -> Path:
    """Check, before any work, an overlay's output and the frame a PNG shows.

    ``source``, the video or photo drawn over, must not be the output.

    Returns
    -------
    Path

    Raises
    ------
    OutputError
        If the output cannot be written.
    UsageError
        If it does not end in one of :data:`OVERLAY_SUFFIXES`, or (an
        :class:`~facemime.errors.OptionError`) ``frame`` is not a frame number.
    """
    output = check_writable(output)
    if output.suffix.lower() not in OVERLAY_SUFFIXES:
        raise UsageError(f"overlay output must end in {' or '.join(OVERLAY_SUFFIXES)}, "
                         f"got {str(output)!r}")
    if frame is not None:
        frame_number(frame, "frame")
    if source is not None and Path(source).exists() and output.exists() \
            and output.samefile(source):
        raise UsageError(f"the overlay would replace its own input {str(source)!r}: "
                         "choose another output")
    return output


def check_track_of(track: Track, reader: FrameReader) -> None:
    """Check that ``track`` was made from ``reader``'s frames: the same frame size, and as
    many frames where the source counts them.

    Raises
    ------
    InputError
        Naming what differs.
    """
    info = reader.info
    where = f"the track of {Path(track.source).name or 'a source'!r}"
    if (track.width, track.height) != (info.width, info.height):
        raise InputError(f"{where} is of {track.width}x{track.height} frames, "
                         f"{info.path!r} has {info.width}x{info.height}: it is not this "
                         "video's track")
    if info.counted and info.n_frames and info.kind != "image" \
            and track.n_frames != info.n_frames - track.decode_failures:
        raise InputError(f"{where} has {track.n_frames} frames, {info.path!r} has "
                         f"{info.n_frames}: it is not this video's track")


def overlay_images(reader: FrameReader, track: Track,
                   mesh: tuple[np.ndarray, np.ndarray] | None = None) -> Iterator[np.ndarray]:
    """Each frame of ``reader`` with the landmarks of ``track`` (and a mesh) drawn over it.

    Parameters
    ----------
    reader : FrameReader
        The frames the track was made from.
    track : Track
    mesh : ((n, V, 2) ndarray, (T, 3) ndarray), optional
        Fitted vertices in pixels for every frame (NaN where not fitted) and the
        triangles, e.g. ``(performance.vertices_2d, model.triangles)``.

    Yields
    ------
    (H, W, 3) ndarray of uint8
    """
    for frame in reader:
        if frame.index >= track.n_frames:
            break
        if not track.success[frame.index]:
            yield draw_label(frame.image, "no face")
            continue
        image = frame.image
        if mesh is not None and np.isfinite(mesh[0][frame.index]).all():
            image = draw_mesh(image, mesh[0][frame.index], mesh[1])
        yield draw_landmarks(image, track.landmarks[frame.index])


def _default_frame(track: Track) -> int:
    found = np.flatnonzero(track.success)
    return int(found[0]) if len(found) else 0


def write_overlay(
    reader: FrameReader,
    track: Track,
    output: str | os.PathLike[str],
    *,
    frame: int | None = None,
    progress: ProgressCallback | None = None,
    mesh: tuple[np.ndarray, np.ndarray] | None = None,
) -> Path:
    """Write the landmark overlay of ``track`` over ``reader``'s frames.

    Parameters
    ----------
    reader : FrameReader
    track : Track
    output : path-like
        ``.png``: one frame (``frame``, default the first with a face); ``.mp4``: every
        frame, at the source's frame rate.
    frame : int, optional
        Which frame a PNG shows.
    progress : callable, optional
        ``progress(done, total)`` after each video frame.
    mesh : ((n, V, 2) ndarray, (T, 3) ndarray), optional
        A fitted mesh to draw under the landmarks; see :func:`overlay_images`.

    Returns
    -------
    Path
    """
    output = check_overlay(output, frame=frame, source=reader.info.path)
    check_track_of(track, reader)
    if output.suffix.lower() == ".png":
        from PIL import Image

        index = _default_frame(track) if frame is None else frame
        if not 0 <= index < track.n_frames:
            raise UsageError(f"frame {index} is out of range: "
                             f"the track has {track.n_frames} frames")
        for i, image in enumerate(overlay_images(reader, track, mesh)):
            if i == index:
                with atomic_output(output) as tmp:
                    Image.fromarray(image).save(tmp, format="PNG")
                return output
        raise InputError(f"frame {index} could not be decoded from {reader.info.path!r}")
    fps = track.fps or reader.info.fps or 25.0
    with VideoWriter(output, fps=fps) as video:
        for i, image in enumerate(overlay_images(reader, track, mesh)):
            video.write(image)
            if progress is not None:
                progress(i + 1, track.n_frames)
    return output


def fitted_mesh(track: Track, model: CandideModel) -> tuple[np.ndarray, np.ndarray] | None:
    """The CANDIDE-3 mesh fitted to a track, to draw under its landmarks.

    Returns
    -------
    ((n, V, 2) ndarray, (T, 3) ndarray) or None
        Every frame's fitted vertices in the image and the model's triangles, as
        :func:`write_overlay` takes them; None where no frame has a face.
    """
    from ..fitting import fit

    try:
        performance = fit(track, model, vertices=True)
    except NoFaceError:
        return None
    if performance.vertices_2d is None:
        return None
    return performance.vertices_2d, model.triangles


def reader_for(track: Track, source: str | os.PathLike[str] | None = None,
               *, fps: float | None = None) -> FrameReader:
    """The frames a track was made from (its recorded source, unless one is given)."""
    return open_frames(source if source is not None else track.source,
                       fps=fps or (track.fps or None))
