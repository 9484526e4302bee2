"""Export speed and size: a 10,000-frame performance as .glb, .gltf, CSV and onto a rig.

For each format (bare mask, with and without head motion; a textured .glb with a
synthetic photo), the seconds to export (best of ``--runs``; goal: under one second)
and the file size per frame. The performance is synthetic (seeded), with the report's
six action units and a full yaw/pitch/roll pose, 2% of the frames without a face. The
rig is the tests' ARKit head (``tests/rigs.py``: 52 ARKit-named morph targets and teeth),
read, animated by ARKit's channels with head motion and written (goal: under one second).

Usage::

    python benchmarks/bench_export.py [--frames 10000] [--runs 3]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from rigs import arkit_head  # noqa: E402
from test_export import make_performance, make_target  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()

    from facemime.export import export
    from facemime.model.files import load_candide

    model = load_candide()
    rng = np.random.default_rng(3)
    missing = rng.choice(np.arange(1, args.frames), args.frames // 50, replace=False)
    performance = make_performance(model, n=args.frames, failed=missing)
    print(f"{args.frames} frames, {len(performance.action_unit_ids)} action units, "
          f"{len(missing)} without a face; best of {args.runs} runs")
    target = make_target(model)
    cases = [("anim.glb", None, False), ("anim.glb", None, True), ("anim.gltf", None, True),
             ("anim.glb", target, True), ("perf.csv", None, False)]
    with tempfile.TemporaryDirectory() as folder:
        for name, tgt, head in cases:
            out = Path(folder) / name
            best = np.inf
            for _ in range(args.runs):
                start = time.perf_counter()
                files = export(performance, out, model=model, target=tgt, head_motion=head)
                best = min(best, time.perf_counter() - start)
            size = sum(f.stat().st_size for f in files)
            label = f"{name}{' textured' if tgt is not None else ''}" \
                    f"{' +head motion' if head else ''}"
            goal = "ok" if best < 1.0 else "SLOWER THAN THE 1 s GOAL"
            print(f"  {label:32s} {best:6.3f} s  {size / 1e6:7.3f} MB  "
                  f"{size / args.frames:7.1f} bytes/frame  ({goal})")
        _rig_case(performance, Path(folder), args.runs, args.frames)
    return 0


def _rig_case(performance, folder: Path, runs: int, frames: int) -> None:
    from facemime.export.rig import animate_rig, read_rig, write_rig

    head = arkit_head(folder / "head.glb")
    best = np.inf
    for _ in range(runs):
        start = time.perf_counter()
        rig = read_rig(head)
        animate_rig(rig, performance, head_motion=True)
        out = write_rig(rig, folder / "animated.glb")
        best = min(best, time.perf_counter() - start)
    size = out.stat().st_size - head.stat().st_size
    goal = "ok" if best < 1.0 else "SLOWER THAN THE 1 s GOAL"
    print(f"  {'onto a 52-target rig +head':32s} {best:6.3f} s  {size / 1e6:7.3f} MB  "
          f"{size / frames:7.1f} bytes/frame  ({goal})")


if __name__ == "__main__":
    sys.exit(main())
