"""``facemime batch``: many videos through track, fit and export, resumably, in parallel."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import UsageError
from .common import EXIT_OK


def add_parsers(sub, common: argparse.ArgumentParser) -> None:
    """Register ``batch``."""
    from ..batch import STEPS

    p = sub.add_parser(
        "batch", parents=[common],
        help="track, fit and export many videos (folders, globs, list files), resumably",
        description="Run the steps asked for on every input, each in a worker process, "
                    "writing OUTDIR/<the input's relative path>.npz, .json, .csv, .glb and "
                    "OUTDIR/manifest.csv (and .parquet where pyarrow is installed). A "
                    "rerun skips inputs already done and unchanged; a worker that dies "
                    "costs only its input, which is tried again.")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="video or photo files, folders, globs ('corpus/**/*.mp4'), or "
                        "@list.txt (a path a line)")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR")
    p.add_argument("--steps", default="track,fit", metavar="STEP,...",
                   help=f"of {', '.join(STEPS)} (default track,fit; fit needs track, export "
                        "needs fit)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: the cores this machine gives); with "
                        "--ray auto, the local cluster's CPUs")
    p.add_argument("--ray", default=None, metavar="auto|ADDRESS",
                   help="run on Ray, one task an input: 'auto' starts a local cluster, "
                        "an address (HOST:6379, ray://HOST:10001) joins one; the inputs "
                        "and OUTDIR must be on a filesystem every node mounts (needs "
                        "pip install 'facemime[ray]')")
    p.add_argument("--retries", type=int, default=1, metavar="N",
                   help="times an input whose worker died is tried again (default 1)")
    p.add_argument("--force", action="store_true", help="redo inputs already done")
    p.add_argument("--rehash", action="store_true",
                   help="read every input again to hash it (by default an input whose size "
                        "and modification time are unchanged keeps the hash it had)")
    p.set_defaults(run=run_batch_command)


def run_batch_command(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..batch import default_jobs, expand_inputs, parse_steps, run_batch
    from ..model.files import resolve_candide, resolve_landmarker

    steps = parse_steps(args.steps)
    jobs = default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {jobs}")
    if args.retries < 0:
        raise UsageError(f"--retries must be 0 or more, got {args.retries}")
    if args.ray is not None:
        from ..batch.cluster import check_address, require_ray

        require_ray(load=False)
        if args.ray != "auto":
            check_address(args.ray)
    inputs = expand_inputs(args.inputs)
    outdir = Path(args.output)
    if outdir.exists() and not outdir.is_dir():
        raise UsageError(f"--output {args.output!r} is a file, not a folder")
    landmarker = resolve_landmarker(args.landmarker)
    candide = resolve_candide(args.candide) if "fit" in steps else None
    versions = {"landmarker_sha256": landmarker.sha256,
                "candide_sha256": candide.sha256 if candide is not None else ""}
    bar = tqdm(total=len(inputs), unit="video", disable=args.quiet, file=sys.stderr,
               dynamic_ncols=True)
    frames = [0]

    def progress(row: dict, done: int, total: int) -> None:
        frames[0] += int(row.get("frames") or 0) if row["status"] == "done" else 0
        rate = frames[0] / max(bar.format_dict.get("elapsed") or 1e-9, 1e-9)
        bar.set_postfix_str(f"{rate:.0f} frames/s, last {row['status']}", refresh=False)
        bar.update(1)

    try:
        report = run_batch(inputs, outdir, steps, jobs=jobs, retries=args.retries,
                           force=args.force, rehash=args.rehash,
                           model_path=str(candide.path) if candide is not None else None,
                           landmarker=str(landmarker.path), versions=versions,
                           progress=progress, ray=args.ray)
    finally:
        bar.close()
    print(f"{report.summary()} -> {outdir / 'manifest.csv'}")
    return EXIT_OK
