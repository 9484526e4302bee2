"""Speed of the fitting methods.

1. Throughput of :func:`facemime.fitting.fit_points` on a synthetic 10,000-frame track
   (the report's 24 points, six action units), batched: all frames are solved in one
   least-squares call. Goal: at least 100,000 frames/s.
2. The pose method on one core (a child process with ``OPENBLAS_NUM_THREADS``,
   ``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS`` set to 1 before numpy loads, pinned to
   one CPU where the system allows): :func:`facemime.fitting.pose.solve_pose` on
   ``--pose-frames`` (5,000) synthetic frames at the dense table's 78 points with the
   default unit set, started from the true rotation turned by about 3 degrees (as
   MediaPipe's matrix starts it). Goal: at least 2,000 frames/s. Then the whole
   ``fit(track, model)`` (pose method: neutral frames, identity, solve, confidence,
   smoothing) and, for scale, ``method="paper"`` on the video's track, frames/s.
3. ``fit`` of a video end to end (tracking included) against the bare FaceLandmarker
   loop of ``bench_track.py`` on the same video, runs alternating, for each method.
   Goal: at most 10% slower than the detector alone (ratio >= 0.90).

Usage::

    python benchmarks/bench_fit.py [--frames N] [--pose-frames N] [--runs N] [VIDEO]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_track import DEFAULT_VIDEOS, bare_loop, paired_runs


def synthetic_points(model, table, n: int, seed: int = 5) -> np.ndarray:
    """(n, P, 2) image points of random poses and expressions, 0.5 px noise."""
    from facemime.fitting import PAPER_ACTION_UNITS, paper_shape_units
    from facemime.fitting.paper import rotate_points

    rng = np.random.default_rng(seed)
    sigma = np.zeros(model.n_shape_units)
    keep = paper_shape_units(model, table)
    sigma[keep] = rng.uniform(-0.3, 0.3, keep.sum())
    alpha = np.zeros((n, model.n_action_units))
    au = [model.action_unit_index(u) for u in PAPER_ACTION_UNITS]
    alpha[1:, au] = rng.uniform(-0.5, 0.8, (n - 1, len(au)))
    g = model.deform(sigma=sigma, alpha=alpha)[:, table.vertices]
    scale = rng.uniform(80, 120, n)
    image = np.stack([g[..., 0], -g[..., 1]], axis=-1) * scale[:, None, None]
    image = rotate_points(image, np.radians(rng.uniform(-20, 20, n)), np.zeros((n, 2)))
    return image + rng.uniform(150, 450, (n, 1, 2)) + rng.normal(0, 0.5, image.shape)


def bench_throughput(n: int, runs: int) -> None:
    from facemime.fitting import fit_points
    from facemime.fitting.correspondence import load_correspondences
    from facemime.model.files import load_candide

    model = load_candide()
    table = load_correspondences("mediapipe_candide_paper")
    points = synthetic_points(model, table, n)
    fit_points(points[:100], model)  # warm up
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fit_points(points, model)
        times.append(time.perf_counter() - start)
    print(f"fit_points, {n} synthetic frames: best {n / min(times):,.0f} frames/s, "
          f"median {n / statistics.median(times):,.0f} frames/s (goal >= 100,000)")


POSE_GOAL = 2000.0
ONE_CORE = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def synthetic_pose(model, table, units, n: int, seed: int = 7, start_deg: float = 3.0):
    """Observed (n, P, 3) points of random poses and units; start and true rotations.

    Yaw within 45 degrees, pitch 25, roll 30; units uniform within their bounds (at most
    0.6); 0.5 px noise in x, y and 1.5 px in depth; each start is the true rotation
    turned about a random axis by ``start_deg`` degrees RMS per axis.
    """
    from facemime.fitting.pose import rotate_small
    from facemime.model.candide import rotation_matrix

    rng = np.random.default_rng(seed)
    angles = np.radians(np.stack([rng.uniform(-45, 45, n), rng.uniform(-25, 25, n),
                                  rng.uniform(-30, 30, n)], axis=1))
    truth = rotation_matrix(angles[:, 0], angles[:, 1], angles[:, 2])
    alpha = rng.uniform(np.maximum(units.lower, -0.3), np.maximum(
        np.minimum(units.upper, 0.6), np.maximum(units.lower, -0.3)), (n, len(units.ids)))
    sigma = np.zeros(model.n_shape_units)
    g = model.deform(sigma=sigma, alpha=model.full_alpha(units.ids, alpha))[:, table.vertices]
    scale = rng.uniform(150, 250, n)
    t = np.column_stack([rng.uniform(200, 400, (n, 2)), rng.uniform(-20, 20, n)])
    observed = scale[:, None, None] * (g @ truth.transpose(0, 2, 1)) * np.array([1, -1, 1]) \
        + t[:, None]
    observed += rng.normal(0.0, 0.5, observed.shape) * np.array([1.0, 1.0, 3.0])
    start = rotate_small(np.radians(rng.normal(0.0, start_deg, (n, 3))), truth)
    return observed, start, truth, sigma


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) angle in degrees of the rotation between a and b."""
    cos = (np.trace(a @ b.transpose(0, 2, 1), axis1=1, axis2=2) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def pose_one_core(n: int, runs: int, track_path: Path | None) -> None:
    """The child process of :func:`bench_pose`: numpy here loads single-threaded."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    from facemime.fitting import fit
    from facemime.fitting.correspondence import load_correspondences
    from facemime.fitting.pose import PoseProblem, load_unit_set, solve_pose
    from facemime.model.files import load_candide
    from facemime.tracking.track import Track

    model = load_candide()
    table = load_correspondences("mediapipe_candide_dense")
    units = load_unit_set()
    observed, start, truth, sigma = synthetic_pose(model, table, units, n)
    problem = PoseProblem.build(model, table.vertices, sigma, units)
    solve_pose(observed[:200], problem, start[:200])  # warm up
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        result = solve_pose(observed, problem, start)
        times.append(time.perf_counter() - t0)
    best, median = n / min(times), n / statistics.median(times)
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    print(f"solve_pose, {n} synthetic frames, {table.name} ({len(table)} points), "
          f"{len(units.ids)} units, one core (CPUs {cpus}, BLAS threads 1): best "
          f"{best:,.0f} frames/s, median {median:,.0f} frames/s; median / goal "
          f"{POSE_GOAL:,.0f} = {median / POSE_GOAL:.2f}; Gauss-Newton steps per frame "
          f"mean {result.iterations.mean():.1f}, max {result.iterations.max()}; rotation "
          f"error median {np.median(_angle_deg(result.rotation, truth)):.2f} deg "
          f"(start {np.median(_angle_deg(start, truth)):.2f})")
    if track_path is None:
        return
    tracked = Track.load(track_path)
    fit(tracked, model)  # warm up
    for method in ("pose", "paper"):
        times = []
        for _ in range(runs):
            t0 = time.perf_counter()
            fit(tracked, model, method=method)
            times.append(time.perf_counter() - t0)
        m = tracked.n_frames
        print(f"fit(track, model, method={method!r}), {Path(tracked.source).name} track, "
              f"{m} frames, one core: best {m / min(times):,.0f} frames/s, median "
              f"{m / statistics.median(times):,.0f} frames/s")


def bench_pose(n: int, runs: int, video: Path) -> None:
    """Run :func:`pose_one_core` in a child process with single-threaded BLAS."""
    with tempfile.TemporaryDirectory() as tmp:
        args = [sys.executable, __file__, "--pose-child", "--pose-frames", str(n),
                "--runs", str(runs)]
        if video.is_file():
            from facemime.model.files import resolve_landmarker
            from facemime.tracking.tracker import track

            path = track(video, landmarker=resolve_landmarker(download=False).path).save(
                Path(tmp) / "track.npz")
            args += ["--track", str(path)]
        subprocess.run(args, check=True, env={**os.environ, **ONE_CORE})


def bench_video(video: Path, runs: int) -> None:
    from facemime.fitting import fit
    from facemime.model.files import load_candide, resolve_landmarker
    from facemime.tracking.tracker import track

    model = load_candide()
    landmarker = resolve_landmarker(download=False).path
    bare_loop(video, landmarker)  # warm caches
    for method in ("paper", "pose"):
        result = paired_runs(
            lambda: bare_loop(video, landmarker),
            lambda m=method: fit(track(video, landmarker=landmarker), model, method=m), runs)
        bare, fitted = result.best
        print(f"{video.name}, {result.frames} frames, method {method}: bare detector "
              f"{bare:.1f} frames/s, track + fit {fitted:.1f} frames/s (best runs); ratio "
              f"over adjacent pairs of runs: {result.ratio_text()} (goal >= 0.90)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("video", nargs="?", type=Path, default=DEFAULT_VIDEOS[0])
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--pose-frames", type=int, default=5_000)
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--pose-child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--track", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.pose_child:
        pose_one_core(args.pose_frames, args.runs, args.track)
        return 0
    bench_throughput(args.frames, args.runs)
    bench_pose(args.pose_frames, args.runs, args.video)
    if args.video.is_file():
        bench_video(args.video, args.runs)
    else:
        print(f"{args.video} not found: skipping the video benchmark", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
