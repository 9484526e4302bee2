"""The live loop: the newest frame tracked, fitted, sent; latency and drops counted.

:func:`run_live` takes frames from a :class:`~facemime.live.source.LiveSource` (decoded
on its own thread; frames it had no time for are dropped and counted, never queued),
tracks each with MediaPipe in VIDEO mode, fits it (:class:`~facemime.live.fitter.
LiveFitter`) and hands the result to every output. Until a calibration is given it
first calibrates on the stream: the first ``calibrate_s`` seconds with a face are fitted
offline (:func:`~facemime.fitting.fit`, which judges how neutral they are) and give the
identity and the rests.
"""

from __future__ import annotations

import logging
import time
from array import array
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import NoFaceError
from .fitter import Calibration, LiveFitter
from .source import LiveSource

__all__ = ["LiveStats", "run_live", "calibrate_on_stream", "frames_in", "MIN_CALIBRATION_FRAMES"]

log = logging.getLogger(__name__)

#: Frames with a face a calibration on the stream needs at least.
MIN_CALIBRATION_FRAMES = 5


@dataclass
class LiveStats:
    """What a session measured.

    Attributes
    ----------
    processed, found : int
        Frames fitted and sent, and those with a face.
    latency_ms : array of float
        Each processed frame's time from decoded to its last packet sent (8 bytes a
        frame: a day at 30 fps is 21 MB).
    started : float
        ``time.perf_counter()`` at the first processed frame.
    """

    processed: int = 0
    found: int = 0
    latency_ms: array = field(default_factory=lambda: array("d"))
    started: float = 0.0
    decoded: int = 0
    dropped: int = 0

    def summary(self) -> str:
        """``N frames, F with a face, latency p50/p95, D dropped``."""
        lat = np.asarray(self.latency_ms) if len(self.latency_ms) else np.zeros(1)
        return (f"{self.processed} frames sent ({self.found} with a face), latency "
                f"p50 {np.percentile(lat, 50):.1f} ms, p95 {np.percentile(lat, 95):.1f} ms, "
                f"{self.dropped} of {self.decoded} decoded frames dropped")


def calibrate_on_stream(frames, landmarker, model, seconds: float,
                        status: Callable[[str], None] | None = None) -> Calibration:
    """Fit the first ``seconds`` with a face of ``frames`` offline: their calibration.

    Raises
    ------
    NoFaceError
        If the stream ends before :data:`MIN_CALIBRATION_FRAMES` frames with a face.
    """
    from ..fitting import fit
    from ..tracking.track import Track

    rows: list = []
    first = None
    for frame in frames:
        faces = landmarker.detect(frame.image, frame.time)
        face = faces[0] if faces else None
        if face is not None:
            rows.append((frame.time, face))
            first = frame.time if first is None else first
        if status is not None:
            left = seconds - (frame.time - first) if first is not None else seconds
            status(f"calibrating: hold a neutral face, looking at the camera "
                   f"({max(left, 0):.1f} s left{'' if face else ', no face yet'})")
        if first is not None and frame.time - first >= seconds and \
                len(rows) >= MIN_CALIBRATION_FRAMES:
            break
    if len(rows) < MIN_CALIBRATION_FRAMES:
        raise NoFaceError(f"the stream ended before {MIN_CALIBRATION_FRAMES} frames with a "
                          "face to calibrate on")
    image = frame.image
    track = Track(
        landmarks=np.stack([f.landmarks for _, f in rows]),
        success=np.ones(len(rows), bool),
        blendshapes=np.stack([f.blendshapes for _, f in rows]),
        blendshape_names=landmarker.blendshape_names or (),
        transform=np.stack([f.transform for _, f in rows]),
        time=np.array([t for t, _ in rows]) - rows[0][0],
        fps=len(rows) / max(rows[-1][0] - rows[0][0], 1e-3),
        width=image.shape[1], height=image.shape[0], source="live calibration",
        mode="video", decode_failures=0)
    performance = fit(track, model)
    return Calibration.from_performance(performance, f"first {seconds:g} s")


def frames_in(arrived: Sequence[tuple[float, int]]) -> float:
    """Frames decoded a second over ``arrived``, ``(time, frames decoded so far)`` pairs
    in time order (0 with fewer than two)."""
    if len(arrived) < 2 or arrived[-1][0] <= arrived[0][0]:
        return 0.0
    (t0, n0), (t1, n1) = arrived[0], arrived[-1]
    return (n1 - n0) / (t1 - t0)


def run_live(source: LiveSource, landmarker, fitter: LiveFitter, outputs: Sequence,
             *, duration_s: float | None = None,
             status: Callable[[str], None] | None = None,
             stats: LiveStats | None = None, preview=None, face=None) -> LiveStats:
    """Fit and send every frame ``source`` delivers until it ends (or ``duration_s``).

    Parameters
    ----------
    source : LiveSource
    landmarker : Landmarker
        MediaPipe in VIDEO mode (:class:`~facemime.tracking.tracker.Landmarker`).
    fitter : LiveFitter
    outputs : sequence
        Each with ``send(frame)``.
    duration_s : float, optional
        Stop after this many seconds of the source.
    status : callable, optional
        ``status(line)`` about twice a second.
    stats : LiveStats, optional
        Filled as the loop goes (so that a caller interrupted still has them).
    preview : PreviewServer, optional
        Offered each frame after its packets are sent (:mod:`.preview`), with ``face``
        (a :class:`~.preview.PreviewFace`) for the mesh and the morph weights.

    Returns
    -------
    LiveStats
    """
    stats = stats or LiveStats()
    fitter.blendshape_names = tuple(landmarker.blendshape_names or ())
    last_status = 0.0
    # The last second's send times and the frames decoded by then, for the status line.
    arrived: deque[tuple[float, int]] = deque()
    start_time = None
    for frame in source:
        if stats.processed == 0:
            stats.started = time.perf_counter()
        start_time = frame.time if start_time is None else start_time
        faces = landmarker.detect(frame.image, frame.time)
        if not fitter.blendshape_names and landmarker.blendshape_names:
            fitter.blendshape_names = tuple(landmarker.blendshape_names)
        result = fitter.step(faces[0] if faces else None, frame.time)
        for output in outputs:
            output.send(result)
        done = time.perf_counter()
        stats.latency_ms.append(1000.0 * (done - frame.decoded))
        if preview is not None and face is not None:
            preview.offer(frame.image, result, face.mesh(result), face.weights(result),
                          stats.latency_ms[-1])
        stats.processed += 1
        stats.found += bool(faces)
        stats.decoded, stats.dropped = source.decoded, source.dropped
        arrived.append((done, source.decoded))
        while arrived[0][0] <= done - 1.0:
            arrived.popleft()
        if status is not None and done - last_status >= 0.5:
            last_status = done
            recent = stats.latency_ms[-len(arrived):]
            status(f"live: {frames_in(arrived):.0f} fps in, {len(arrived):d} fps out, latency "
                   f"{np.median(recent):.0f} ms "
                   f"(p95 {np.percentile(recent, 95):.0f}), {stats.dropped} dropped, "
                   f"face {'found' if faces else 'lost'}")
        if duration_s is not None and frame.time - start_time >= duration_s:
            break
    stats.decoded, stats.dropped = source.decoded, source.dropped
    return stats
