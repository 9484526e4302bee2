"""Rendering speed: one target, front and profile views, for each renderer.

1. ``views``: frames per second of ``front_view`` + ``profile_view`` of one target (a
   shared photo) at 512x512, expression changing every frame, for the GL and the CPU
   renderer, one thread. Goals: GL at least 300 frames/s, CPU at least 20.
2. ``frames``: milliseconds per frame of ``animation_frames`` (driver cell with its
   mesh, front and profile, the labelled grid: everything but tracking and encoding)
   on the first frames of the video, on every core as ``animate`` does.
3. ``animate`` end to end on a video (tracking, fitting, rendering the driver, front
   and profile cells, H.264 encoding) against the bare FaceLandmarker loop of
   ``bench_track.py``. Goal: at least 0.6 of the bare loop's speed.

Every measurement runs in a fresh process, and the runs alternate, so that all of them
see the same load on a shared machine; printed are the median and range over the runs,
and ratios over adjacent runs. ``--baseline SRC`` measures another checkout's
``src`` folder (e.g. one made with ``git worktree add /tmp/base main``) in the same
alternation, for before/after figures from one run.

Usage::

    python benchmarks/bench_render.py [--size 512] [--frames 40] [--runs 3]
        [--only views,frames,animate] [--baseline SRC] [VIDEO]
"""

from __future__ import annotations

import argparse
import inspect
import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_track import DEFAULT_VIDEOS, bare_loop

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT.parent / "shared" / "data" / "images" / "audrey.jpg"
GOALS = {"views gl": ("frames/s", 300.0), "views cpu": ("frames/s", 20.0),
         "animate ratio": ("of the bare loop", 0.6)}


def measure_views(size: int, frames: int, renderer: str) -> float:
    """Frames per second of front + profile views of one target, one thread."""
    from facemime.model.files import load_candide
    from facemime.render.compose import ViewSettings, front_view, profile_frame, profile_view
    from facemime.retarget.target import Target

    model = load_candide()
    target = Target.from_photo(TARGET, model)
    tri = model.oriented_triangles()
    jaw = model.action_unit_index("AUV11")
    alphas = []
    for i in range(frames):
        a = target.rest_alpha.copy()
        a[jaw] += 0.5 + 0.4 * np.sin(i / 3)
        alphas.append(a)
    meshes = model.deform(sigma=target.shape_units, alpha=np.array(alphas))
    rest = model.deform(sigma=target.shape_units, alpha=target.rest_alpha)
    settings = ViewSettings(size=size, renderer=renderer)
    # As animate draws them: the rest mask (eyelids, the mouth's inside, the head) and,
    # where the code has it, a gaze moving every frame. A --baseline checkout without
    # these gets what it has.
    newer = "gaze" in inspect.signature(front_view).parameters
    framing = (profile_frame(rest, settings.yaw, size, triangles=tri) if newer
               else profile_frame(rest, settings.yaw, size))
    looks = [dict(gaze=np.array([[15 * np.sin(i / 5), 5 * np.cos(i / 7)]] * 2)) if newer
             else {} for i in range(frames)]
    front_view(target, meshes[0], tri, settings, rest=rest)  # warm up (textures, buffers)
    profile_view(target, meshes[0], tri, settings, framing, rest=rest)
    start = time.perf_counter()
    for g, look in zip(meshes, looks, strict=True):
        front_view(target, g, tri, settings, rest=rest, **look)
        profile_view(target, g, tri, settings, framing, rest=rest, **look)
    return frames / (time.perf_counter() - start)


def measure_frames(video: Path, size: int, frames: int, renderer: str) -> float:
    """Milliseconds per frame of ``animation_frames`` (driver, front, profile, grid)."""
    from facemime.fitting import fit
    from facemime.model.files import load_candide
    from facemime.render.compose import ViewSettings
    from facemime.retarget.animate import AnimationOptions, animation_frames
    from facemime.retarget.target import Target
    from facemime.tracking.frames import open_frames
    from facemime.tracking.tracker import track

    model = load_candide()
    target = Target.from_photo(TARGET, model)
    performance = fit(track(video), model, vertices=True)
    options = AnimationOptions(settings=ViewSettings(size=size, renderer=renderer))
    images = (f.image for f in open_frames(video))
    made = animation_frames(performance, [target], model, options, driver_images=images)
    next(made)  # warm up
    start = time.perf_counter()
    n = sum(1 for _ in itertools.islice(made, frames))
    return 1000 * (time.perf_counter() - start) / n


def measure_animate(video: Path, renderer: str) -> float:
    """Seconds of ``facemime animate VIDEO --target TARGET`` (a fresh process)."""
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, "-m", "facemime", "animate", str(video), "--target",
                   str(TARGET), "-o", str(Path(folder) / "a.mp4"), "-q", "--renderer",
                   renderer]
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        return time.perf_counter() - start


def measure_bare(video: Path) -> float:
    """Seconds of the bare detector loop over the video."""
    from facemime.model.files import resolve_landmarker

    landmarker = resolve_landmarker(download=False).path
    start = time.perf_counter()
    bare_loop(video, landmarker)
    return time.perf_counter() - start


def _in_process(src: Path | None, args: list[str]) -> float:
    """Run one measurement of this script in a fresh process, with ``src`` first on the path."""
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(src), env.get("PYTHONPATH")]))
    out = subprocess.run([sys.executable, __file__, "--measure", *args], check=True,
                         capture_output=True, text=True, env=env).stdout
    return float(json.loads(out.strip().splitlines()[-1]))


def _gl_available() -> bool:
    from facemime.render.gl import GLUnavailable, create_gl_renderer

    try:
        create_gl_renderer().release()
    except GLUnavailable as exc:
        print(f"GL renderer unavailable: {exc}")
        return False
    return True


def _summary(values: list[float]) -> str:
    return (f"median {statistics.median(values):7.2f} "
            f"(range {min(values):.2f}-{max(values):.2f})")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("video", nargs="?", type=Path, default=DEFAULT_VIDEOS[0])
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--only", default="views,frames,animate",
                        help="comma-separated: views, frames, animate")
    parser.add_argument("--renderers", default="gl,cpu")
    parser.add_argument("--baseline", type=Path, metavar="SRC",
                        help="another checkout's src folder, measured alternately")
    parser.add_argument("--measure", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:  # one measurement, in this fresh process
        what, *rest = args.measure
        if what == "views":
            value = measure_views(args.size, args.frames, rest[0])
        elif what == "frames":
            value = measure_frames(args.video, args.size, args.frames, rest[0])
        elif what == "animate":
            value = measure_animate(args.video, rest[0])
        else:
            value = measure_bare(args.video)
        print(json.dumps(value))
        return 0
    if not TARGET.is_file():
        print(f"{TARGET} not found (../shared/data/images)", file=sys.stderr)
        return 2
    only = set(args.only.split(","))
    renderers = [r for r in args.renderers.split(",") if r != "gl" or _gl_available()]
    variants = {"this": None}
    if args.baseline is not None:
        variants["baseline"] = args.baseline.resolve()
    video_ok = args.video.is_file()
    jobs = []  # (label, variant, measurement arguments)
    for renderer in renderers:
        if "views" in only:
            jobs += [(f"views {renderer}", v, ["views", renderer]) for v in variants]
        if "frames" in only and video_ok:
            jobs += [(f"frames {renderer}", v, ["frames", renderer]) for v in variants]
        if "animate" in only and video_ok:
            jobs += [(f"animate {renderer}", v, ["animate", renderer]) for v in variants]
    if "animate" in only and video_ok:
        jobs.append(("bare", "this", ["bare"]))
    flags = ["--size", str(args.size), "--frames", str(args.frames)]
    results: dict[tuple[str, str], list[float]] = {}
    for run in range(args.runs):  # alternate: every job once per run
        for label, variant, measure in jobs:
            value = _in_process(variants[variant], measure + flags + [str(args.video)])
            results.setdefault((label, variant), []).append(value)
        print(f"run {run + 1} of {args.runs} done", file=sys.stderr)

    frames = None
    if ("bare", "this") in results:
        import av

        with av.open(str(args.video)) as container:
            frames = container.streams.video[0].frames or None
    print(f"one target ({TARGET.name}), {args.size}x{args.size} views; {args.runs} "
          f"alternating runs, each in a fresh process; median (range)")
    for renderer in renderers:
        for kind, unit in (("views", "frames/s"), ("frames", "ms/frame")):
            label = f"{kind} {renderer}"
            if (label, "this") not in results:
                continue
            goal = GOALS.get(label)
            line = f"{label:12s} {_summary(results[label, 'this'])} {unit}"
            if goal:
                line += f"  (goal >= {goal[1]:g}; median / goal "
                line += f"{statistics.median(results[label, 'this']) / goal[1]:.2f})"
            print(line)
            if (label, "baseline") in results:
                base = results[label, "baseline"]
                ratios = [b / a if kind == "frames" else a / b
                          for a, b in zip(results[label, "this"], base, strict=True)]
                print(f"{'  baseline':12s} {_summary(base)} {unit}; speed-up over adjacent "
                      f"runs: {_summary(ratios)}")
        label = f"animate {renderer}"
        if (label, "this") in results:
            bare = results["bare", "this"]
            for variant in variants:
                seconds = results[label, variant]
                ratios = [b / s for b, s in zip(bare, seconds, strict=True)]
                fps = f", {frames / statistics.median(seconds):.1f} frames/s" if frames else ""
                print(f"{label + (' base' if variant != 'this' else ''):12s} "
                      f"{_summary(seconds)} s{fps}; speed / bare detector's: "
                      f"{_summary(ratios)} (goal >= 0.6)")
    if ("bare", "this") in results:
        fps = f", {frames / statistics.median(results['bare', 'this']):.1f} frames/s" \
            if frames else ""
        print(f"{'bare loop':12s} {_summary(results['bare', 'this'])} s{fps}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
