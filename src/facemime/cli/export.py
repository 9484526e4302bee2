"""``facemime export`` and ``facemime view``: a performance as glTF or CSV, or in the browser."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import FacemimeError, UsageError
from .common import EXIT_OK, Stopped


def add_parsers(sub, common: argparse.ArgumentParser) -> None:
    """Register ``export`` and ``view``."""
    from ..export import EXPORT_SUFFIXES

    p = sub.add_parser("export", parents=[common],
                       help="a performance as glTF morph-target animation or CSV",
                       description="Export PERF.json (from 'fit') as glTF 2.0 (.glb, or .gltf "
                                   "with .bin and .jpg beside it): the target's neutral mask, "
                                   "one morph target per action unit, an animation of their "
                                   "weights; or as CSV, one row a frame: OpenFace 2.2's "
                                   "table (action units, gaze, head pose); with --layout "
                                   "facemime, the fit's own channels; with --layout "
                                   "livelink, Live Link Face's take (ARKit's 52). With --rig, "
                                   "onto the user's own character: its ARKit-named morph "
                                   "targets (or VRM 1.0 expressions) animated, all else in "
                                   "the file kept.")
    p.add_argument("input", metavar="PERF.json", help="performance from 'facemime fit'")
    p.add_argument("-o", "--output", required=True,
                   metavar="|".join(f"OUT{s}" for s in EXPORT_SUFFIXES))
    _export_options(p)
    from ..export.csvfile import CSV_LAYOUTS

    p.add_argument("--layout", choices=(*CSV_LAYOUTS, "livelink"), default=None,
                   help="CSV output: 'openface' (default), OpenFace 2.2's FeatureExtraction "
                        "table with action units AUnn_r/AUnn_c; 'facemime', the "
                        "performance's own channels (as 'fit --csv'); 'livelink', Live Link "
                        "Face's CSV (Unreal, Blender importers): ARKit's 52, head and eyes")
    _rig_options(p)
    p.set_defaults(run=run_export)

    p = sub.add_parser("view", parents=[common],
                       help="play a performance in the browser beside its driver video",
                       description="Build a folder with a web page that plays the driver video "
                                   "and the animated face in sync (three.js, works offline), "
                                   "and serve it on 127.0.0.1 until Ctrl-C.")
    p.add_argument("input", metavar="PERF.json", help="performance from 'facemime fit'")
    _export_options(p)
    p.add_argument("--driver", metavar="VIDEO",
                   help="the driver video (default: the performance's source, if it is there)")
    p.add_argument("--no-driver", action="store_true", help="show the face only")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="folder to build (default: a temporary one, removed on exit)")
    p.add_argument("--port", type=int, default=0, metavar="N",
                   help="port on 127.0.0.1 (default: a free one)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    _rig_options(p)
    p.set_defaults(run=run_view)


def _rig_options(p: argparse.ArgumentParser) -> None:
    from ..channels import CHANNEL_SOURCES

    p.add_argument("--rig", metavar="AVATAR",
                   help="the user's character (.glb, .gltf or .vrm) to animate: its morph "
                        "targets named as ARKit's 52 (case and exporters' prefixes "
                        "tolerated), or a VRM 1.0 avatar's expressions; -o then .glb or .vrm")
    p.add_argument("--map", metavar="FILE",
                   help="with --rig: a TOML file naming the rig's other targets, "
                        "'\"rig name\" = \"jawOpen\"' a line")
    p.add_argument("--channels", choices=CHANNEL_SOURCES, default=None,
                   help="with --rig or --layout livelink: ARKit's channels from the 'fit' "
                        "(default), from MediaPipe's own scores calibrated to the neutral "
                        "('mediapipe'), or each from the better of the two ('blend')")


def _export_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--target", metavar="FACE",
                   help="photo of a neutral face to animate, textured (default: the bare "
                        "CANDIDE-3 mask)")
    p.add_argument("--head-motion", action="store_true",
                   help="also animate the head's rotation, translation and scale")
    p.add_argument("--relative", action="store_true",
                   help="action units relative to the driver's neutral frame, as 'animate' "
                        "uses them (default: as fitted); with --target, the target's face "
                        "as 'animate' draws it: its photo's own expression, the driver's "
                        "motion and the contacts (lids that close, lips that touch)")


def _target(args: argparse.Namespace, model):
    """The fitted target of ``--target``, or None."""
    from ..retarget.target import Target

    if not args.target:
        return None
    return Target.from_photo(args.target, model, landmarker=args.landmarker)


def _check_rig_options(args: argparse.Namespace) -> None:
    """Refuse, before any work, what does not go with ``--rig`` (or needs it)."""
    from ..export.rig import RIG_SUFFIXES

    if args.rig is None:
        if args.map:
            raise UsageError("--map names a rig's targets: it goes with --rig")
        if args.channels and args.layout != "livelink":
            raise UsageError("--channels applies to --rig and to --layout livelink")
        return
    if args.target or args.relative or args.layout:
        raise UsageError("--rig animates the rig's own face: --target, --relative and "
                         "--layout do not apply")
    if Path(args.rig).suffix.lower() not in RIG_SUFFIXES:
        raise UsageError(f"--rig takes {', '.join(RIG_SUFFIXES)}, got {args.rig!r}")
    if Path(args.output).suffix.lower() not in (".glb", ".vrm"):
        raise UsageError(f"with --rig the output is .glb or .vrm, got {args.output!r}")


def _export_rig(args: argparse.Namespace, performance) -> tuple[list[Path], str]:
    from ..export.rig import animate_rig, read_rig, read_target_map, write_rig
    from ..io import check_writable

    out = check_writable(args.output)
    rig = read_rig(args.rig)
    mapping = read_target_map(args.map) if args.map else None
    binding = animate_rig(rig, performance, source=args.channels or "fit",
                          target_map=mapping, head_motion=args.head_motion)
    found = (f"{len(binding.matched)} ARKit channels" if binding.by == "arkit"
             else f"{len(binding.matched)} VRM expressions")
    return [write_rig(rig, out)], f" onto {Path(args.rig).name} ({found})"


def run_export(args: argparse.Namespace) -> int:
    from ..export import check_export_path, export
    from ..model.files import load_candide
    from ..performance import Performance

    _check_rig_options(args)
    start = time.perf_counter()
    target = None
    if args.rig is not None:
        performance = Performance.load(args.input)
        written, face = _export_rig(args, performance)
    else:
        out = check_export_path(args.output, target=bool(args.target),
                                head_motion=args.head_motion, relative=args.relative)
        csv = out.suffix.lower() == ".csv"
        if args.layout is not None and not csv:
            raise UsageError(f"--layout applies to CSV output, not to glTF ({out.name})")
        performance = Performance.load(args.input)
        if args.layout == "livelink":
            from ..export.livelink import write_livelink

            written = [write_livelink(out, performance, source=args.channels or "fit")]
        elif csv:
            from ..export.csvfile import write_csv

            written = [write_csv(out, performance, layout=args.layout or "openface")]
        else:
            model = load_candide(args.candide)
            target = _target(args, model)
            written = export(performance, out, model=model, target=target,
                             head_motion=args.head_motion, relative=args.relative)
        face = f" on {target.name}" if target is not None else ""
    elapsed = time.perf_counter() - start
    motion = " with head motion" if args.head_motion else ""
    print(f"{args.input}: {performance.n_frames} frames, {len(performance.action_unit_ids)} "
          f"action units{face}{motion}, {elapsed:.1f} s -> "
          f"{', '.join(str(p) for p in written)}")
    return EXIT_OK


def run_view(args: argparse.Namespace) -> int:
    import shutil
    import webbrowser

    from ..io import existing_file
    from ..model.files import load_candide
    from ..performance import Performance
    from ..retarget.target import target_photo
    from ..viewer import ViewServer, build_view, driver_video, find_driver, viewer_script

    viewer_script()  # fail first if the page's JavaScript was never built
    if args.rig is not None:
        if args.target or args.relative:
            raise UsageError("--rig shows the rig's own face: --target and --relative do not "
                             "apply")
        existing_file(args.rig, "rig")
    elif args.map or args.channels:
        raise UsageError("--map and --channels go with --rig")
    if args.driver:
        driver_video(args.driver)
    if args.target:
        target_photo(args.target)
    server = ViewServer(None, port=args.port)  # a port in use is an error before any work
    try:
        performance = Performance.load(args.input)
    except FacemimeError:
        server.close()
        raise
    driver = None if args.no_driver else find_driver(performance, args.input, args.driver)
    folder = None
    try:
        model = load_candide(args.candide)
        mapping = None
        if args.map:
            from ..export.rig import read_target_map

            mapping = read_target_map(args.map)
        folder = build_view(args.output, performance, model, target=_target(args, model),
                            driver=driver, head_motion=args.head_motion,
                            relative=args.relative, rig=args.rig, target_map=mapping,
                            channels=args.channels or "fit")
        server.folder = folder
        server.start()
        print(f"{args.input}: {performance.n_frames} frames -> {folder}, serving at "
              f"{server.url} (Ctrl-C to stop)", flush=True)
        if not args.no_browser:
            webbrowser.open(server.url)
        server.wait()
    except Stopped:
        raise  # SIGTERM or SIGHUP: exit 128 + the signal (the folder is removed below)
    except KeyboardInterrupt:  # Ctrl-C: how a user stops the server
        return EXIT_OK
    finally:
        server.close()
        if folder is not None and args.output is None:
            shutil.rmtree(folder, ignore_errors=True)
    return EXIT_OK
