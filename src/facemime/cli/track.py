"""``facemime track`` and ``facemime overlay``: landmarks, and landmarks drawn over frames."""

from __future__ import annotations

import argparse
import time

from .common import (
    EXIT_OK,
    log,
    output_file,
    progress,
    track_options,
    tracking_options,
)


def add_parsers(sub, common: argparse.ArgumentParser) -> None:
    """Register ``track`` and ``overlay``."""
    p = sub.add_parser("track", parents=[common], help="MediaPipe face landmarks for every frame",
                       description="Track one face through a video, photo, folder or glob of "
                                   "images and write its landmarks, blendshapes and head pose "
                                   "to an .npz file.")
    p.add_argument("input", help="video, image, folder of images, or a quoted glob pattern")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npz", help="track file to write")
    tracking_options(p)
    p.set_defaults(run=run_track)

    p = sub.add_parser("overlay", parents=[common], help="draw tracked landmarks over the frames",
                       description="Draw the tracked landmarks over the frames of INPUT, as one "
                                   "PNG frame or a whole MP4 video.")
    p.add_argument("input", help="video, image, folder, glob, or a track .npz from 'track'")
    p.add_argument("-o", "--output", required=True, metavar="OUT.png|OUT.mp4")
    p.add_argument("--track", metavar="TRACK.npz",
                   help="landmarks from 'facemime track' (default: track INPUT now)")
    p.add_argument("--frame", type=int, metavar="N",
                   help="frame to draw into a PNG (default: the first with a face)")
    p.add_argument("--no-mesh", action="store_true",
                   help="draw only the landmarks, not the fitted CANDIDE-3 mesh")
    tracking_options(p)
    p.set_defaults(run=run_overlay)


def run_track(args: argparse.Namespace) -> int:
    from ..tracking.tracker import track

    options = track_options(args)
    out = output_file(args.output, (".npz",), "track output")
    start = time.perf_counter()
    with progress("tracking", args) as bar:
        result = track(args.input, options, landmarker=args.landmarker, progress=bar)
    elapsed = time.perf_counter() - start
    result.save(out)
    n, found = result.n_frames, result.n_found
    rate = f"{result.fps:.2f} fps" if result.fps else "still"
    lost = f", {result.decode_failures} did not decode" if result.decode_failures else ""
    print(f"{args.input}: face in {found} of {n} frames ({100.0 * found / n:.1f}%){lost}, "
          f"{result.width}x{result.height}, {rate}, {elapsed:.1f} s "
          f"({n / max(elapsed, 1e-9):.0f} frames/s) -> {out}")
    return EXIT_OK


def run_overlay(args: argparse.Namespace) -> int:
    from ..render.overlay import check_overlay, check_track_of, reader_for, write_overlay
    from ..tracking.track import Track
    from ..tracking.tracker import load_or_track

    options = track_options(args)
    out = check_overlay(args.output, frame=args.frame, source=args.input)
    if args.track:
        result, source = Track.load(args.track), args.input
    else:
        with progress("tracking", args) as bar:
            result = load_or_track(args.input, options, landmarker=args.landmarker,
                                   progress=bar)
        source = None if args.input.lower().endswith(".npz") else args.input
    reader = reader_for(result, source, fps=options.fps)
    check_track_of(result, reader)  # before the mesh is fitted
    mesh = None if args.no_mesh else _fitted_mesh(args, result)
    with progress("drawing", args) as bar:
        write_overlay(reader, result, out, frame=args.frame, progress=bar, mesh=mesh)
    print(f"{reader.info.path}: landmarks over {'frame' if out.suffix == '.png' else 'frames'} "
          f"-> {out}")
    return EXIT_OK


def _fitted_mesh(args: argparse.Namespace, result):
    """The fitted CANDIDE-3 mesh of a track, or None (with a warning) without the model."""
    from ..errors import ModelNotFoundError
    from ..model.files import load_candide
    from ..render.overlay import fitted_mesh

    try:
        model = load_candide(args.candide)
    except ModelNotFoundError as exc:
        log.warning("drawing the landmarks only: %s", exc)
        return None
    return fitted_mesh(result, model)
