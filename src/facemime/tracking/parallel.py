"""One video on every core: segments tracked in parallel and stitched (``track --jobs``).

MediaPipe's VIDEO mode follows a face from frame to frame, so a video cannot simply be
cut: the tracker would start cold at every cut. :func:`track_parallel` splits the frames
into ``jobs`` segments and tracks each in a worker process starting :data:`WARM_S`
seconds early, so that the tracker is warm when its own frames begin; the early frames
are dropped and the segments joined. The subject must not switch at a cut: where a
segment's warm-up frames show another face than the segment before shows on the same
frames (noses further apart than half the eye-corner distance), the video is tracked
again in one pass, which the follower's rules keep on one subject, with a warning.
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing
from collections.abc import Iterator

import numpy as np

from ..errors import InputError
from .frames import Frame, FrameReader, open_frames
from .track import Track

__all__ = ["WARM_S", "SegmentReader", "segments", "track_parallel"]

log = logging.getLogger(__name__)

#: Seconds a segment's tracker runs before its own first frame.
WARM_S = 1.0
_END = 1 << 62


class SegmentReader(FrameReader):
    """The frames ``start`` (inclusive) to ``stop`` (exclusive) of another reader; those
    before ``start`` are decoded (a video decodes in order) but not yielded."""

    def __init__(self, reader: FrameReader, start: int, stop: int) -> None:
        whole = reader.info.n_frames
        end = stop if whole is None else min(stop, whole)
        info = dataclasses.replace(reader.info, n_frames=max(0, end - start),
                                   counted=reader.info.counted and end == stop)
        super().__init__(info)
        self.reader, self.start, self.stop = reader, start, stop

    def __iter__(self) -> Iterator[Frame]:
        self.decoded = 0
        for frame in self.reader:
            if frame.index >= self.stop:
                break
            if frame.index >= self.start:
                self.decoded += 1
                yield frame
        self.failed = self.reader.failed


def segments(n_frames: int, jobs: int, warm: int) -> list[tuple[int, int, int]]:
    """``(first tracked, first kept, stop)`` of each segment of ``n_frames``."""
    edges = np.linspace(0, n_frames, jobs + 1).round().astype(int)
    return [(max(0, int(a) - warm), int(a), int(b))
            for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def _segment(args: tuple) -> dict:
    """A worker: track one segment; its arrays."""
    from .tracker import track

    path, first, stop, options, landmarker = args
    reader = SegmentReader(open_frames(path, fps=options.fps), first, stop)
    tracked = track(reader, options, landmarker=landmarker, require_face=False)
    return {k: getattr(tracked, k) for k in ("landmarks", "success", "blendshapes",
                                              "transform", "time", "blendshape_names",
                                              "decode_failures")}


def _indexed(item: tuple[int, tuple]) -> tuple[int, dict]:
    k, args = item
    return k, _segment(args)


def _same_subject(before: dict, after: dict, offset: int, count: int) -> bool:
    """Whether two segments show the same face on ``count`` shared frames: ``before``'s
    frames from ``offset`` on, ``after``'s first ones."""
    count = min(count, len(after["landmarks"]), max(0, len(before["landmarks"]) - offset))
    if count == 0:
        return True
    a = before["landmarks"][offset:offset + count]
    b = after["landmarks"][:count]
    both = before["success"][offset:offset + count] & after["success"][:count]
    if not both.any():
        return True
    eyes = np.linalg.norm(a[both, 33, :2] - a[both, 263, :2], axis=-1)
    nose = np.linalg.norm(a[both, 1, :2] - b[both, 1, :2], axis=-1)
    return bool(np.median(nose / np.maximum(eyes, 1e-6)) < 0.5)


def track_parallel(source, options, *, landmarker=None, progress=None) -> Track:
    """Track a video in ``jobs`` segments at once (see the module's documentation).

    Parameters
    ----------
    source : path-like
        A video file whose frames can be counted.
    options : TrackOptions
        ``options.jobs`` segments; each worker tracks with the rest of the options.
    landmarker : path-like, optional
    progress : callable, optional
        ``progress(done, total)`` as segments finish (in frames).

    A segment whose frames run out before its start (the container's frame count being an
    estimate) adds none.

    Returns
    -------
    Track
        As :func:`~facemime.tracking.tracker.track` gives, frame for frame.

    Raises
    ------
    InputError
        If the source is not a video with a known number of frames.
    NoFaceError
        If no frame holds a face.
    """
    from ..errors import NoFaceError
    from ..model.files import resolve_landmarker
    from .tracker import track

    reader = open_frames(source, fps=options.fps)
    info = reader.info
    single = dataclasses.replace(options, jobs=1)
    if info.is_still or info.kind == "sequence" or not info.n_frames:
        if info.is_still or info.kind == "sequence":  # nothing to split: one pass
            return track(source, single, landmarker=landmarker, progress=progress)
        raise InputError(f"{info.path!r}: --jobs splits a video whose length is known")
    model = str(resolve_landmarker(landmarker).path)
    warm = max(1, int(round(WARM_S * (info.fps or 25))))
    # The cuts from the container's frame count (an estimate where it is not counted:
    # the last segment then runs to the end, however long that is).
    parts = segments(info.n_frames, options.jobs, warm)
    parts[-1] = (parts[-1][0], parts[-1][1], _END)
    context = multiprocessing.get_context("spawn")
    results: list = [None] * len(parts)
    done = 0
    with context.Pool(len(parts)) as pool:
        jobs = [(info.path, first, stop, single, model) for first, _, stop in parts]
        for k, result in pool.imap_unordered(_indexed, list(enumerate(jobs))):
            results[k] = result
            done += len(result["time"])
            if progress is not None:
                progress(min(done, info.n_frames), info.n_frames)
    for k in range(1, len(parts)):
        first, kept, _ = parts[k]
        before_first = parts[k - 1][0]
        if not _same_subject(results[k - 1], results[k], first - before_first, kept - first):
            log.warning("%s: another face at a segment's start; tracking it in one pass",
                        info.path)
            return track(source, single, landmarker=landmarker)
    keep = [slice(kept - first, None) for first, kept, _ in parts]
    joined = {key: np.concatenate([r[key][s] for r, s in zip(results, keep, strict=True)])
              for key in ("landmarks", "success", "blendshapes", "transform", "time")}
    if len(joined["time"]) > 1 and not (np.diff(joined["time"]) > 0).all():
        raise InputError(f"{info.path!r}: its segments do not join (frame times out of "
                         "order): track it with --jobs 1")
    if not joined["success"].any():
        raise NoFaceError(f"no face found in any of the {len(joined['time'])} frames of "
                          f"{info.path!r}")
    names = next((r["blendshape_names"] for r in results if r["success"].any()),
                 results[0]["blendshape_names"])
    return Track(**joined, blendshape_names=names, fps=info.fps, width=info.width,
                 height=info.height, source=info.path, mode="video",
                 decode_failures=max(r["decode_failures"] for r in results))
