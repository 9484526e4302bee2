"""``facemime fit``: CANDIDE-3 fitted to a video, photo or track, written as PERF.json."""

from __future__ import annotations

import argparse
import time

import numpy as np

from .common import (
    EXIT_OK,
    neutral_from_option,
    output_file,
    progress,
    track_options,
    tracking_options,
)


def add_parsers(sub, common: argparse.ArgumentParser) -> None:
    """Register ``fit``."""
    from ..fitting import METHODS, FitOptions
    from ..fitting.smoothing import MODES

    defaults = FitOptions()
    p = sub.add_parser("fit", parents=[common], help="fit CANDIDE-3: shape once, action units "
                                                     "and pose every frame",
                       description="Fit the CANDIDE-3 mask to a video, photo or track file: "
                                   "the person's shape units on a neutral frame, then scale, "
                                   "pose and action units on every frame. Writes PERF.json.")
    p.add_argument("input", help="video, image, folder, glob, or a track .npz from 'track'")
    p.add_argument("-o", "--output", required=True, metavar="PERF.json")
    p.add_argument("--method", choices=METHODS, default=defaults.method,
                   help="pose: full 3D head pose and every action unit, smoothed (default); "
                        "paper: the report's frontal 2D least-squares method")
    p.add_argument("--neutral-frame", default=defaults.neutral_frame, metavar="N|auto",
                   help="frame for the shape units and the neutral reference (default auto: "
                        "for pose, up to --neutral-count frontal frames at rest in every "
                        "region of the face, and each region's reference from its own rest "
                        "frames; for paper, the frame with the least expression)")
    p.add_argument("--neutral-count", type=int, default=defaults.neutral_count, metavar="N",
                   help="pose method: most neutral frames to fit the shape units on "
                        f"(default {defaults.neutral_count})")
    neutral_from_option(p)
    p.add_argument("--actions", metavar="IDS",
                   help="comma-separated action unit ids (default: pose, the 25 units of "
                        "docs/performance.md; paper, AUV0,AUV11,AUV2,AUV3,AUV14,AUV5)")
    p.add_argument("--smooth", choices=MODES, default=None,
                   help="pose method: offline zero-lag smoothing (default for video), causal "
                        "One-Euro (as live), or none (default for a photo)")
    p.add_argument("--csv", metavar="PERF.csv", help="also write one row a frame as CSV")
    p.add_argument("--vertices", action="store_true",
                   help="also store every fitted vertex in the image (large)")
    tracking_options(p)
    p.set_defaults(run=run_fit)


def _unit_list(text: str | None) -> tuple[str, ...] | None:
    """The ids of ``--actions`` (comma-separated), or None for the method's own."""
    if not text:
        return None
    return tuple(a.strip() for a in text.split(",") if a.strip())


def run_fit(args: argparse.Namespace) -> int:
    from ..fitting import FitOptions, fit_source
    from ..model.files import load_candide

    out = output_file(args.output, (".json",), "fit output")
    csv_out = output_file(args.csv, (".csv",), "--csv output") if args.csv else None
    options = FitOptions(method=args.method, neutral_frame=args.neutral_frame,
                         action_units=_unit_list(args.actions), vertices=args.vertices,
                         smoothing=args.smooth, neutral_count=args.neutral_count,
                         neutral=args.neutral_from)
    tracking = track_options(args)
    model = load_candide(args.candide)
    start = time.perf_counter()
    with progress("tracking", args) as bar:
        _, performance = fit_source(args.input, model, options, tracking=tracking,
                                    landmarker=args.landmarker, progress=bar)
    elapsed = time.perf_counter() - start
    performance.save(out)
    if csv_out is not None:
        from ..export.csvfile import write_csv

        write_csv(csv_out, performance, layout="facemime")
    print(_summary(args.input, performance, elapsed, out, csv_out))
    return EXIT_OK


def _summary(source: str, performance, elapsed: float, out, csv_out) -> str:
    """The line ``fit`` prints: frames fitted, neutral frames, residual, quality."""
    residual = float(np.nanmedian(performance.residual))
    relative = float(np.nanmedian(performance.normalised_residual()))
    extra = f" and {csv_out}" if csv_out is not None else ""
    used = performance.neutral_frames or (performance.neutral_frame,)
    neutral_frames = ", ".join(str(f) for f in used)
    plural = "s" if len(used) > 1 else ""
    quality = ""
    if performance.method == "pose":
        low = int(performance.low_confidence.sum())
        quality = f", {low} frame{'' if low == 1 else 's'} of low confidence"
        if performance.smoothing is not None:
            raw, smoothed = performance.smoothing.jitter_of(performance.action_unit_ids)
            if np.isfinite(raw).any():
                quality += (f", action-unit jitter {np.nanmean(raw):.4f} -> "
                            f"{np.nanmean(smoothed):.4f} per frame")
    return (f"{source}: fitted {performance.n_fitted} of {performance.n_frames} frames "
            f"({performance.method} method), neutral frame{plural} {neutral_frames} "
            f"({performance.neutral_frame_chosen}), median residual {residual:.2f} px "
            f"({100 * relative:.1f}% of the eye-corner distance){quality}, {elapsed:.1f} s "
            f"-> {out}{extra}")
