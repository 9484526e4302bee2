"""Frames per second of ``facemime.track`` against the bare FaceLandmarker loop.

Both decode the same video with PyAV and run the same MediaPipe model with the same
options (VIDEO mode, blendshapes and transformation matrices on). The bare loop does
nothing else; ``track`` also converts results to arrays in pixels, follows the
subject, and builds the Track. Runs alternate (bare, track, bare, track, ...) so both
see the same machine load. Wall time includes the landmarker's start-up. Printed:
frames per second of the best run of each (the least disturbed by other load on the
machine), and the ratio track/bare as the median over the adjacent pairs of runs,
which cancels the slow drifts of a shared machine's speed.

Usage::

    python benchmarks/bench_track.py [VIDEO ...] [--runs N] [--jobs N]

Goal: ``track`` costs at most 5% more than the bare loop (ratio >= 0.95). With
``--jobs N``, ``track`` splits each video into N segments tracked at once
(:mod:`facemime.tracking.parallel`); goal for ``--jobs 2`` on 2 cores: ratio >= 1.6.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_VIDEOS = [ROOT.parent / "shared" / "data" / "videos" / "default.wmv",
                  ROOT.parent / "shared" / "data" / "videos" / "2015-10-15-15-14.avi"]


def bare_loop(video: Path, model: Path) -> int:
    """Decode every frame and run the landmarker on it; return the frame count."""
    import av
    import mediapipe as mp
    from mediapipe.tasks.python import BaseOptions, vision

    options = vision.FaceLandmarkerOptions(
        base_options=BaseOptions(model_asset_path=str(model)),
        running_mode=vision.RunningMode.VIDEO, num_faces=1,
        output_face_blendshapes=True, output_facial_transformation_matrixes=True)
    n = 0
    with vision.FaceLandmarker.create_from_options(options) as landmarker, \
            av.open(str(video)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        last = -1
        for frame in container.decode(stream):
            image = mp.Image(image_format=mp.ImageFormat.SRGB,
                             data=frame.to_ndarray(format="rgb24"))
            ms = max(int(round(float(frame.time or 0) * 1000)), last + 1)
            last = ms
            landmarker.detect_for_video(image, ms)
            n += 1
    return n


def facemime_track(video: Path, model: Path, jobs: int = 1) -> int:
    from facemime.tracking.tracker import track

    return track(video, landmarker=model, jobs=jobs).n_frames


@dataclass(frozen=True)
class Paired:
    """Frames per second of a baseline and a candidate timed in alternating runs."""

    frames: int
    base: list[float]  # seconds per run
    other: list[float]

    @property
    def best(self) -> tuple[float, float]:
        """Frames per second of the best run of each."""
        return self.frames / min(self.base), self.frames / min(self.other)

    @property
    def ratios(self) -> list[float]:
        """Speed of the candidate over the baseline, per adjacent pair of runs."""
        return [b / o for b, o in zip(self.base, self.other, strict=True)]

    def ratio_text(self) -> str:
        r = self.ratios
        return f"median {statistics.median(r):.3f}, range {min(r):.3f}-{max(r):.3f}"


def paired_runs(base: Callable[[], int], other: Callable[[], object], runs: int) -> Paired:
    """Time ``base`` (which returns its frame count) and ``other`` alternately."""
    frames, times_base, times_other = 0, [], []
    for _ in range(runs):
        start = time.perf_counter()
        frames = base()
        times_base.append(time.perf_counter() - start)
        start = time.perf_counter()
        other()
        times_other.append(time.perf_counter() - start)
    return Paired(frames, times_base, times_other)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("videos", nargs="*", type=Path, default=DEFAULT_VIDEOS)
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--jobs", type=int, default=1, help="track's --jobs")
    args = parser.parse_args()

    from facemime.model.files import resolve_landmarker

    model = resolve_landmarker(download=False).path
    videos = [v for v in args.videos if v.is_file()]
    if not videos:
        print("no video found (the defaults live in ../shared/data/videos)", file=sys.stderr)
        return 2
    bare_loop(videos[0], model)  # warm caches and the model file
    print(f"track --jobs {args.jobs} against the bare single-stream loop")
    print(f"{'video':24s} {'frames':>6s} {'bare fps':>9s} {'track fps':>9s} "
          f"{'ratio (paired median, min-max)':>31s}")
    for video in videos:
        result = paired_runs(lambda v=video: bare_loop(v, model),
                             lambda v=video: facemime_track(v, model, args.jobs), args.runs)
        bare, tracked = result.best
        r = result.ratios
        print(f"{video.name:24s} {result.frames:6d} {bare:9.1f} {tracked:9.1f} "
              f"{statistics.median(r):17.3f} ({min(r):.3f}-{max(r):.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
