"""Peak memory against video length: does a command's memory stay flat as videos grow?

Builds videos of several lengths by looping one shared talking clip (GRID's
``bbaf2n.mpg``, 360x288 at 25 fps; re-encoded, so every length has the same frames), runs
each command on each in a fresh process and prints its peak resident memory (``ru_maxrss``
of that process alone, from ``os.wait4``) and the growth from the shortest video.

Goal (issue 13): growth from 10 s to the longest video at most 30 MB for ``track``, ``fit
VIDEO`` and ``animate VIDEO``.

Usage::

    python benchmarks/bench_memory.py [--lengths 10,60,200] [--commands track,fit,animate]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared"
CLIP = SHARED / "data" / "videos" / "grid" / "bbaf2n.mpg"
TARGET = SHARED / "data" / "images" / "audrey.jpg"


def looped_video(clip: Path, seconds: float, out: Path) -> Path:
    """``clip`` repeated until ``seconds`` long, as H.264 (the frames decoded once)."""
    import av
    import numpy as np

    with av.open(str(clip)) as src:
        stream = src.streams.video[0]
        fps = float(stream.average_rate or 25)
        frames = [f.to_ndarray(format="rgb24") for f in src.decode(stream)]
    n = int(round(seconds * fps))
    with av.open(str(out), "w") as dst:
        video = dst.add_stream("libx264", rate=int(round(fps)))
        h, w = frames[0].shape[:2]
        video.width, video.height, video.pix_fmt = w - w % 2, h - h % 2, "yuv420p"
        video.options = {"preset": "ultrafast", "crf": "23"}
        for i in range(n):
            image = np.ascontiguousarray(frames[i % len(frames)][:video.height, :video.width])
            for packet in video.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                dst.mux(packet)
        for packet in video.encode():
            dst.mux(packet)
    return out


def peak_rss_mb(argv: list[str]) -> float:
    """Run ``argv`` and return its peak resident set size in MB (Linux: ru_maxrss in KB)."""
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {proc.returncode}: {err[-500:]}")
    return usage.ru_maxrss / 1024.0


def command(name: str, video: Path, work: Path) -> list[str]:
    run = [sys.executable, "-m", "facemime"]
    if name == "track":
        return [*run, "track", str(video), "-o", str(work / "t.npz"), "-q"]
    if name == "fit":
        return [*run, "fit", str(video), "-o", str(work / "p.json"), "-q"]
    if name == "animate":
        return [*run, "animate", str(video), "--target", str(TARGET), "--views", "front",
                "--size", "128", "--renderer", "cpu", "-o", str(work / "a.mp4"), "-q"]
    raise ValueError(f"unknown command {name!r}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", default="10,60,200", help="video lengths, seconds")
    parser.add_argument("--commands", default="track,fit,animate")
    args = parser.parse_args()
    if not CLIP.is_file():
        print(f"skipped: {CLIP} is missing")
        return 0
    lengths = [float(x) for x in args.lengths.split(",")]
    commands = [c.strip() for c in args.commands.split(",") if c.strip()]
    with tempfile.TemporaryDirectory(prefix="facemime-memory-") as tmp:
        work = Path(tmp)
        videos = {s: looped_video(CLIP, s, work / f"loop_{int(s)}s.mp4") for s in lengths}
        print(f"clip {CLIP.name} looped to {', '.join(f'{s:g} s' for s in lengths)}")
        for name in commands:
            peaks = [peak_rss_mb(command(name, videos[s], work)) for s in lengths]
            cells = ", ".join(f"{s:g} s: {p:,.0f} MB" for s, p in zip(lengths, peaks, strict=True))
            growth = peaks[-1] - peaks[0]
            print(f"{name:8s} peak RSS {cells}; growth {growth:+,.0f} MB "
                  f"({'meets' if growth <= 30 else 'misses'} the goal <= 30 MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
