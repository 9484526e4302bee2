"""``facemime live``: a camera, a stream or a file played in real time, to avatar apps."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import UsageError
from .common import EXIT_OK


def add_parsers(sub, common: argparse.ArgumentParser) -> None:
    """Register ``live``."""
    from ..channels import CHANNEL_SOURCES

    p = sub.add_parser(
        "live", parents=[common],
        help="track a camera or stream live and send ARKit/VRM channels to avatar apps",
        description="Track a camera (--camera N), a network stream or a video file played "
                    "at its own pace (--input VIDEO --realtime), fit every frame and send "
                    "it to avatar apps over VMC (VSeeFace, VNyan, Warudo), Live Link Face "
                    "(Unreal) or iFacialMocap, and/or record it as a performance. Only "
                    "the newest frame is tracked: frames there was no time for are "
                    "dropped and counted. Ctrl-C stops (the recording is kept).")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--camera", metavar="N",
                        help="camera index (Linux /dev/videoN, macOS AVFoundation; on "
                             "Windows the DirectShow device name)")
    source.add_argument("--input", metavar="VIDEO|URL",
                        help="a video file, or an rtsp:// or http:// stream")
    p.add_argument("--realtime", action="store_true",
                   help="with --input FILE: play it at its own pace, as a camera would "
                        "(default: as fast as it is fitted, every frame)")
    calibration = p.add_mutually_exclusive_group()
    calibration.add_argument("--neutral-from", metavar="PERF.json|PHOTO",
                             help="the identity and the neutral from a recording or photo")
    calibration.add_argument("--calibrate", type=float, default=3.0, metavar="S",
                             help="calibrate on the first S seconds with a face: hold a "
                                  "neutral face (default 3)")
    p.add_argument("--channels", choices=CHANNEL_SOURCES, default="fit",
                   help="ARKit's channels from the fit (default), MediaPipe's scores, or "
                        "each from the better")
    p.add_argument("--tracker", choices=("auto", "litert", "mediapipe"), default="auto",
                   help="litert: MediaPipe's landmark model on every core between "
                        "MediaPipe's acquisitions of the face, without MediaPipe's scores "
                        "(the live extra); mediapipe: MediaPipe's landmarker on every "
                        "frame, with its scores; auto (default): litert where installed "
                        "and the channels come from the fit")
    p.add_argument("--vmc", nargs="?", const="127.0.0.1:39539", metavar="HOST:PORT",
                   help="send the VMC protocol (OSC) to HOST:PORT (default 127.0.0.1:39539)")
    p.add_argument("--vmc-names", choices=("arkit", "vrm"), default="arkit",
                   help="VMC blendshape names: ARKit's 52 (Perfect Sync, default) or VRM's "
                        "presets")
    p.add_argument("--livelink", nargs="?", const="127.0.0.1:11111", metavar="HOST:PORT",
                   help="send Live Link Face packets (Unreal) to HOST:PORT "
                        "(default 127.0.0.1:11111)")
    p.add_argument("--ifm", nargs="?", const="127.0.0.1:49983", metavar="HOST:PORT",
                   help="send iFacialMocap's protocol to HOST:PORT (default "
                        "127.0.0.1:49983)")
    p.add_argument("--preview", nargs="?", const=0, type=int, metavar="PORT",
                   help="show the camera, the fitted mesh, the animated face and the "
                        "channels in a page on 127.0.0.1 (default: a free port)")
    p.add_argument("--rig", metavar="AVATAR",
                   help="with --preview: the character to animate there (.glb, .gltf, "
                        ".vrm with ARKit-named targets; default the CANDIDE-3 mask)")
    p.add_argument("--map", metavar="FILE",
                   help="with --rig: a TOML file naming the rig's other targets")
    p.add_argument("--no-browser", action="store_true",
                   help="with --preview: do not open a browser")
    p.add_argument("--record", metavar="PERF.json",
                   help="save the session as a performance (also on Ctrl-C)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after S seconds of the source")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="a source that delivers no frame for S seconds has stalled: stop, "
                        "keeping the recording (default 5)")
    p.set_defaults(run=run_live)


def _outputs(args: argparse.Namespace, fps: float) -> list:
    from ..live.outputs import IfmOutput, LiveLinkOutput, VmcOutput, parse_address

    outputs: list = []
    if args.vmc:
        outputs.append(VmcOutput(parse_address(args.vmc, "vmc"), args.vmc_names))
    if args.livelink:
        outputs.append(LiveLinkOutput(parse_address(args.livelink, "livelink"), fps))
    if args.ifm:
        outputs.append(IfmOutput(parse_address(args.ifm, "ifm")))
    return outputs


def _check(args: argparse.Namespace) -> None:
    """Refuse, before any work, options that cannot go together."""
    from ..live.outputs import parse_address

    if not (args.vmc or args.livelink or args.ifm or args.record or
            args.preview is not None):
        raise UsageError("name an output: --vmc, --livelink, --ifm, --record and/or "
                         "--preview")
    if (args.rig or args.map) and args.preview is None:
        raise UsageError("--rig and --map choose what --preview shows")
    if args.preview is not None and not 0 <= args.preview <= 65535:
        raise UsageError(f"--preview {args.preview}: the port must be 0-65535")
    if args.realtime and not args.input:
        raise UsageError("--realtime plays a file (--input) at its pace")
    if args.calibrate is not None and not args.calibrate > 0:
        raise UsageError(f"--calibrate must be > 0 seconds, got {args.calibrate}")
    if not args.timeout > 0:
        raise UsageError(f"--timeout must be > 0 seconds, got {args.timeout}")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0 seconds, got {args.duration}")
    if args.tracker == "litert" and args.channels != "fit":
        raise UsageError(f"--channels {args.channels} takes MediaPipe's scores on every "
                         "frame: --tracker mediapipe (litert tracks without them)")
    for name in ("vmc", "livelink", "ifm"):
        if getattr(args, name):
            parse_address(getattr(args, name), name)


def _status_writer(args: argparse.Namespace):
    if args.quiet:
        return None
    tty = sys.stderr.isatty()
    state = {"last": 0.0}

    def write(line: str) -> None:
        if tty:
            sys.stderr.write("\r\x1b[K" + line)
            sys.stderr.flush()
        elif time.perf_counter() - state["last"] >= 5.0:
            state["last"] = time.perf_counter()
            sys.stderr.write(line + "\n")

    return write


def run_live(args: argparse.Namespace) -> int:
    from ..fitting.pipeline import neutral_recording
    from ..io.files import check_writable
    from ..live.fitter import Calibration, LiveFitter
    from ..live.outputs import Recorder
    from ..live.session import LiveStats, calibrate_on_stream, run_live
    from ..live.source import LiveSource, camera_input, input_of
    from ..model.files import load_candide, resolve_landmarker
    from ..tracking.tracker import Landmarker

    _check(args)
    record = check_writable(args.record) if args.record else None
    if record is not None and record.suffix.lower() != ".json":
        raise UsageError(f"--record writes a PERF.json, got {args.record!r}")
    model = load_candide(args.candide)
    landmarker_path = resolve_landmarker(args.landmarker).path
    calibration = None
    if args.neutral_from:
        recording = neutral_recording(args.neutral_from, model, landmarker=args.landmarker)
        calibration = Calibration.from_performance(recording, Path(args.neutral_from).name)
    live_input = (camera_input(args.camera) if args.camera is not None
                  else input_of(args.input, realtime=args.realtime))
    # MediaPipe first: it takes a few tenths of a second to load, and a source already
    # decoding would drop (and count) the frames it delivers meanwhile.
    landmarker = Landmarker(landmarker_path, video=True, num_faces=1)
    try:
        tracker = _tracker(args, landmarker_path, landmarker)
        source = LiveSource(live_input, stall_s=args.timeout)
    except BaseException:
        landmarker.close()
        raise
    status = _status_writer(args)
    outputs = _outputs(args, source.fps)
    recorder = Recorder() if record is not None else None
    stats = LiveStats()
    fitter = None
    try:
        if calibration is None:
            calibration = calibrate_on_stream(iter(source), landmarker, model,
                                              args.calibrate, status)
        fitter = LiveFitter(model, calibration, (source.width, source.height), args.channels)
        sinks = [*outputs, *([recorder] if recorder is not None else [])]
        preview, face = _preview(args, model, calibration)
        try:
            run_live(source, tracker, fitter, sinks, duration_s=args.duration,
                     status=status, stats=stats, preview=preview, face=face)
        finally:
            if preview is not None:
                preview.close()
    except BaseException:  # Ctrl-C, a signal, a stream that stalled or broke: keep it
        if status is not None:
            sys.stderr.write("\n")
        saved = _save(recorder, record, fitter, source, live_input, landmarker)
        if saved is not None:
            sys.stderr.write(f"facemime: {stats.summary()}; recorded -> {saved}\n")
        raise
    finally:
        source.close()
        tracker.close()
        landmarker.close()
        for output in outputs:
            output.close()
    if status is not None:
        sys.stderr.write("\n")
    saved = _save(recorder, record, fitter, source, live_input, landmarker)
    tracked = (f", tracked by LiteRT (faces acquired by MediaPipe: {tracker.acquired})"
               if tracker is not landmarker else "")
    print(f"{live_input.label}: {stats.summary()}{tracked}" + (f" -> {saved}" if saved else ""))
    return EXIT_OK


def _tracker(args: argparse.Namespace, landmarker_path, landmarker):
    """What tracks the loop's frames: ``landmarker`` itself, or a
    :class:`~facemime.tracking.lite.LiteTracker` acquiring faces with it."""
    from ..tracking.lite import LiteTracker, lite_available

    lite = args.tracker == "litert" or (args.tracker == "auto" and args.channels == "fit"
                                        and lite_available())
    return LiteTracker(landmarker_path, landmarker) if lite else landmarker


def _preview(args: argparse.Namespace, model, calibration):
    """The preview server and its face, or (None, None) without --preview."""
    if args.preview is None:
        return None, None
    import webbrowser

    from ..live.preview import PreviewFace, PreviewServer

    mapping = None
    if args.map:
        from ..export.rig import read_target_map

        mapping = read_target_map(args.map)
    face = PreviewFace(model, calibration, args.rig, mapping)
    server = PreviewServer(args.preview, face.glb, model.oriented_triangles())
    sys.stderr.write(f"facemime: preview at {server.url}\n")
    sys.stderr.flush()
    if not args.no_browser:
        webbrowser.open(server.url)
    return server, face


def _save(recorder, record, fitter, source, live_input, landmarker):
    """Write the recording, if there is one and anything was recorded."""
    if recorder is None or record is None or fitter is None or not len(recorder):
        return None
    performance = recorder.performance(
        fitter, {"path": live_input.url, "frames": len(recorder), "fps": source.fps,
                 "width": source.width, "height": source.height, "live": True},
        tuple(landmarker.blendshape_names or ()))
    return performance.save(record)
