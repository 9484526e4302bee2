"""Batch throughput: ``facemime batch`` locally and on Ray against the same videos one by one.

Runs track and fit over the shared videos (``../shared/data/videos``, their files and the
GRID clips), side by side in one run: one ``facemime fit`` process a video, one after the
other (what a user does without ``batch``); ``facemime batch --jobs 1``; ``--jobs 2``; and
``--ray auto --jobs 2`` (a local Ray cluster of 2 CPUs, started and stopped by the
command, both counted). Prints the seconds and frames a second of each, the speed-ups
(goals: ``--jobs 2`` at least 1.6x one by one; ``--ray auto`` at least 0.85x ``--jobs
2``), and from the manifests' ``started``/``ended`` stamps the scheduling overhead of each
batch: its fixed cost (from the command's start to its first input's, and from its last
input's end to the command's), and per input the gap between one input's end and the
next one's start on the same worker plus the input's time outside its steps (hashing,
the models), against 1% of 30 s.

Usage::

    python benchmarks/bench_batch.py [--limit N] [--runs one,jobs1,jobs2,ray]
"""

from __future__ import annotations

import argparse
import csv
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared"
VIDEOS = SHARED / "data" / "videos"
RUNS = ("one", "jobs1", "jobs2", "ray")


def videos(limit: int | None) -> list[Path]:
    found = sorted(p for p in [*VIDEOS.glob("*"), *(VIDEOS / "grid").glob("*.mpg")]
                   if p.suffix.lower() in {".avi", ".mp4", ".wmv", ".mov", ".mpg"})
    return found[:limit] if limit else found


def run(argv: list[str]) -> tuple[float, float, float]:
    """Seconds the command took, and its start and end (seconds since the epoch)."""
    began, start = time.time(), time.perf_counter()
    subprocess.run(argv, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seconds = time.perf_counter() - start
    return seconds, began, began + seconds


def _stamp(text: str) -> float:
    return datetime.fromisoformat(text).timestamp()


def overhead(manifest: Path, began: float, ended: float) -> dict:
    """A batch's scheduling overhead from its manifest (see the module's documentation)."""
    with open(manifest, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["started"]]
    spans = sorted((_stamp(r["started"]), _stamp(r["ended"]), f"{r['host']}/{r['pid']}",
                    sum(float(r[c] or 0) for c in ("seconds_track", "seconds_fit",
                                                   "seconds_export")))
                   for r in rows)
    gaps, last_end = [], {}
    for start, end, worker, _ in spans:
        if worker in last_end:
            gaps.append(start - last_end[worker])
        last_end[worker] = end
    outside = [end - start - steps for start, end, _, steps in spans]
    return {"start": spans[0][0] - began, "end": ended - max(s[1] for s in spans),
            "gap": statistics.median(gaps) if gaps else float("nan"),
            "outside": statistics.median(outside), "frames_per_worker_s":
            sum(int(r["frames"] or 0) for r in rows) / sum(e - s for s, e, _, _ in spans)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", type=int, default=None, help="only the first N videos")
    parser.add_argument("--runs", default=",".join(RUNS),
                        help=f"which of {','.join(RUNS)} (default all)")
    args = parser.parse_args()
    wanted = [r for r in args.runs.split(",") if r]
    clips = videos(args.limit)
    facemime = [sys.executable, "-m", "facemime"]
    batch = [*facemime, "batch", *map(str, clips), "-q"]
    commands = {"jobs1": ["--jobs", "1"], "jobs2": ["--jobs", "2"],
                "ray": ["--ray", "auto", "--jobs", "2"]}
    labels = {"one": "one 'facemime fit' a video", "jobs1": "batch --jobs 1",
              "jobs2": "batch --jobs 2", "ray": "batch --ray auto --jobs 2"}
    seconds, costs, frames = {}, {}, 0
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        for name in wanted:
            if name == "one":
                seconds[name] = sum(run([*facemime, "fit", str(v), "-o",
                                         str(work / f"{v.stem}.json"), "-q"])[0]
                                    for v in clips)
                continue
            out = work / name
            seconds[name], began, ended = run([*batch, "-o", str(out), *commands[name]])
            costs[name] = overhead(out / "manifest.csv", began, ended)
            with open(out / "manifest.csv", newline="") as f:
                frames = sum(int(r["frames"] or 0) for r in csv.DictReader(f)
                             if r["status"] == "done")
    print(f"{len(clips)} videos, {frames} frames, track and fit")
    for name in wanted:
        print(f"  {labels[name]:28s} {seconds[name]:7.1f} s  {frames / seconds[name]:6.1f} "
              "frames/s")
    if {"one", "jobs2"} <= seconds.keys():
        print(f"  batch --jobs 2 vs one by one: {seconds['one'] / seconds['jobs2']:.2f}x "
              "(goal >= 1.6x)")
    if {"one", "jobs1"} <= seconds.keys():
        print(f"  batch --jobs 1 vs one by one: "
              f"{(seconds['jobs1'] - seconds['one']) / len(clips):+.2f} s an input")
    if {"jobs2", "ray"} <= seconds.keys():
        print(f"  batch --ray auto vs --jobs 2: {seconds['jobs2'] / seconds['ray']:.2f}x "
              "(goal >= 0.85x)")
    for name, c in costs.items():
        video30 = 900 / c["frames_per_worker_s"]  # a 30 s video at 30 frames/s, one worker
        per_input = c["gap"] + c["outside"]
        print(f"  overhead, {labels[name]}: fixed {c['start']:.2f} s to the first input + "
              f"{c['end']:.2f} s after the last; per input {per_input * 1000:.0f} ms "
              f"(gap {c['gap'] * 1000:.0f} ms + outside the steps {c['outside'] * 1000:.0f} "
              f"ms) = {per_input / 30 * 100:.2f}% of 30 s, {per_input / video30 * 100:.2f}% "
              f"of a 30 s video's {video30:.1f} s on one worker")
    return 0


if __name__ == "__main__":
    sys.exit(main())
