"""Memory against the number of inputs: does a batch stay flat over a long corpus?

Builds corpora of N inputs (links, under distinct names, to GRID's ``bbaf2n.mpg``: 75
frames each), runs ``facemime batch --jobs 2`` (and ``--ray auto --jobs 2`` where Ray is
installed) on each in a fresh process, and samples every 0.2 s the resident memory of
the command's whole process tree (the driver, its workers, Ray's servers). Prints for
each N the tree's peak, the level it holds (its median over the run's second half), the
peak of its largest process, and each one's growth from the smallest N. The workers
are replaced every 50 inputs, so a corpus past 50 shows what the replacement costs and
saves.

Goal (issue 16): memory flat in the number of inputs.

Usage::

    python benchmarks/bench_batch_memory.py [--counts 20,150] [--runs local,ray]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared"
CLIP = SHARED / "data" / "videos" / "grid" / "bbaf2n.mpg"
PAGE = os.sysconf("SC_PAGE_SIZE")


def tree(pid: int) -> list[int]:
    found, todo = [pid], [pid]
    while todo:
        p = todo.pop()
        try:
            kids = [int(k) for k in Path(f"/proc/{p}/task/{p}/children").read_text().split()]
        except OSError:
            continue
        found += kids
        todo += kids
    return found


def rss_mb(pid: int) -> float:
    try:
        return int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * PAGE / 2**20
    except OSError:
        return 0.0


def peak(argv: list[str]) -> tuple[float, float, float, float]:
    """Peak MB of the process tree, its median over the run's second half (the level it
    holds, without the moments a replaced worker and its successor overlap), the peak of
    its largest process, and the seconds it ran."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    largest, totals = 0.0, []
    while proc.poll() is None:
        sizes = [rss_mb(p) for p in tree(proc.pid)]
        totals.append(sum(sizes))
        largest = max(largest, max(sizes, default=0.0))
        time.sleep(0.2)
    held = statistics.median(totals[len(totals) // 2:]) if totals else 0.0
    return max(totals, default=0.0), held, largest, time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="20,150", help="corpus sizes (default 20,150)")
    parser.add_argument("--runs", default="local,ray", help="local, ray or both")
    args = parser.parse_args()
    counts = [int(c) for c in args.counts.split(",")]
    runs = [r for r in args.runs.split(",") if r != "ray" or importlib.util.find_spec("ray")]
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        for n in counts:
            corpus = work / f"corpus{n}"
            corpus.mkdir()
            for k in range(n):
                (corpus / f"take{k:04d}.mpg").symlink_to(CLIP)
            for run in runs:
                extra = ["--ray", "auto"] if run == "ray" else []
                results[run, n] = peak([sys.executable, "-m", "facemime", "batch",
                                        str(corpus), "-o", str(work / f"out-{run}-{n}"),
                                        "--jobs", "2", "-q", *extra])
    print(f"track and fit of N copies of {CLIP.name} (75 frames each), --jobs 2")
    for run in runs:
        base = results[run, counts[0]]
        for n in counts:
            total, held, largest, seconds = results[run, n]
            print(f"  {run:5s} N={n:4d}: tree peak {total:6.0f} MB (+{total - base[0]:.0f}), "
                  f"held {held:6.0f} MB (+{held - base[1]:.0f}), largest process "
                  f"{largest:5.0f} MB (+{largest - base[2]:.0f}), {seconds:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
