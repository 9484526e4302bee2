"""Batch throughput: ``facemime batch --jobs 2`` against the same videos one by one.

Runs track and fit over the shared videos (``../shared/data/videos``, their files and the
GRID clips) three ways, side by side in one run: one ``facemime fit`` process a video,
one after the other (what a user does without ``batch``); ``facemime batch --jobs 1``;
and ``facemime batch --jobs 2``. Prints the seconds, the frames a second, the speed-up
of ``--jobs 2`` over one by one (goal at least 1.6x on a 2-core machine), and the
scheduling overhead per input of ``--jobs 1`` against one by one.

Usage::

    python benchmarks/bench_batch.py [--limit N]
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared"
VIDEOS = SHARED / "data" / "videos"


def videos(limit: int | None) -> list[Path]:
    found = sorted(p for p in [*VIDEOS.glob("*"), *(VIDEOS / "grid").glob("*.mpg")]
                   if p.suffix.lower() in {".avi", ".mp4", ".wmv", ".mov", ".mpg"})
    return found[:limit] if limit else found


def run(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", type=int, default=None, help="only the first N videos")
    args = parser.parse_args()
    clips = videos(args.limit)
    facemime = [sys.executable, "-m", "facemime"]
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        one_by_one = sum(run([*facemime, "fit", str(v), "-o", str(work / f"{v.stem}.json"),
                              "-q"]) for v in clips)
        jobs1 = run([*facemime, "batch", *map(str, clips), "-o", str(work / "b1"), "--jobs",
                     "1", "-q"])
        jobs2 = run([*facemime, "batch", *map(str, clips), "-o", str(work / "b2"), "--jobs",
                     "2", "-q"])
        with open(work / "b2" / "manifest.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    frames = sum(int(r["frames"] or 0) for r in rows if r["status"] == "done")
    done = sum(r["status"] == "done" for r in rows)
    print(f"{len(clips)} videos ({done} done), {frames} frames, track and fit")
    for label, seconds in (("one 'facemime fit' a video", one_by_one),
                           ("batch --jobs 1", jobs1), ("batch --jobs 2", jobs2)):
        print(f"  {label:28s} {seconds:7.1f} s  {frames / seconds:6.1f} frames/s")
    print(f"  batch --jobs 2 vs one by one: {one_by_one / jobs2:.2f}x (goal >= 1.6x)")
    print(f"  batch --jobs 1 vs one by one: {(jobs1 - one_by_one) / len(clips):+.2f} s an "
          "input (the workers started once, not a process a video)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
