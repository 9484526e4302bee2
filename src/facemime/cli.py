"""The ``facemime`` command line: parse, call the library, map errors to exit codes.

Every error is one line on stderr, ``facemime: error: ...``; exit codes are 0 (done),
2 (bad usage or unreadable input), 3 (no face in any frame), 130 (interrupted).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from . import __version__
from .errors import FacemimeError, UsageError

log = logging.getLogger("facemime")

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_NO_FACE = 3
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse, with usage errors as one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{message} (see '{self.prog} --help')")


class _LineHandler(logging.Handler):
    """Log records as ``facemime: warning: ...`` lines on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = record.levelname.lower()
            prefix = "facemime: " if record.levelno < logging.WARNING else f"facemime: {level}: "
            text = record.getMessage()
            if record.exc_info:
                text += "\n" + logging.Formatter().formatException(record.exc_info)
            sys.stderr.write(f"{prefix}{text}\n")
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


@contextlib.contextmanager
def _logging_to_stderr(verbosity: int) -> Iterator[None]:
    """Send the library's log records to stderr as lines, for the length of a command."""
    root = logging.getLogger("facemime")
    saved = (root.handlers[:], root.propagate, root.level)
    root.handlers[:] = [_LineHandler()]
    root.propagate = False
    root.setLevel(logging.WARNING if verbosity <= 0 else
                  logging.INFO if verbosity == 1 else logging.DEBUG)
    try:
        yield
    finally:
        root.handlers[:], root.propagate = saved[0], saved[1]
        root.setLevel(saved[2])


@contextlib.contextmanager
def _native_chatter_hidden(verbosity: int) -> Iterator[None]:
    """Hide what native libraries (MediaPipe, TFLite) print straight to fd 2.

    facemime's own messages and the progress bar still reach the terminal: sys.stderr
    is pointed at a duplicate of the original fd 2 while fd 2 goes to /dev/null. Only
    done when sys.stderr is the process's real stderr, and not with -vv.
    """
    try:
        real = sys.stderr is sys.__stderr__ and sys.stderr.fileno() == 2
    except (AttributeError, OSError, ValueError):
        real = False
    if verbosity >= 2 or not real:
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    ours = os.fdopen(saved, "w", buffering=1, encoding=sys.stderr.encoding,
                     errors="backslashreplace")
    previous = sys.stderr
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    os.close(devnull)
    sys.stderr = ours
    try:
        yield
    finally:
        ours.flush()
        os.dup2(saved, 2)
        sys.stderr = previous
        ours.close()


class _Progress:
    """A tqdm bar on stderr driven by the library's ``progress(done, total)`` callback."""

    def __init__(self, description: str, *, enabled: bool):
        self.description = description
        self.enabled = enabled
        self._bar = None

    def __call__(self, done: int, total: int | None) -> None:
        if not self.enabled or (total is not None and total <= 1):
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=self.description, unit="frame", leave=False,
                             file=sys.stderr, dynamic_ncols=True)
        self._bar.update(done - self._bar.n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _common() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--candide", metavar="PATH",
                        help="CANDIDE-3 model file (default: $FACEMIME_CANDIDE, the user "
                             "cache, or a download from the CANDIDE site)")
    common.add_argument("--landmarker", metavar="PATH",
                        help="MediaPipe face_landmarker.task (default: $FACEMIME_LANDMARKER, "
                             "the user cache, or a download from Google's address)")
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    common.add_argument("-v", "--verbose", action="count", default=0,
                        help="say more (-vv: debug output and tracebacks)")
    return common


def _number(kind: type, *, minimum: float, strict: bool, what: str) -> Callable[[str], float]:
    """An argparse type: ``kind(text)``, at least (or above, if ``strict``) ``minimum``."""

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum or (strict and value == minimum) or value != value:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    return parse


_positive_int = _number(int, minimum=1, strict=False, what="a positive integer")
_frame_number = _number(int, minimum=0, strict=False, what="a frame number >= 0")
_positive_float = _number(float, minimum=0.0, strict=True, what="a positive number")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``facemime``."""
    common = _common()
    parser = _Parser(
        prog="facemime",
        description="Performance-driven face animation with the CANDIDE-3 face mask.",
        epilog="Exit codes: 0 done, 2 bad usage or unreadable input, 3 no face found, "
               "130 interrupted.",
    )
    parser.add_argument("--version", action="version", version=f"facemime {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("track", parents=[common], help="MediaPipe face landmarks for every frame",
                       description="Track one face through a video, photo, folder or glob of "
                                   "images and write its landmarks, blendshapes and head pose "
                                   "to an .npz file.")
    p.add_argument("input", help="video, image, folder of images, or a quoted glob pattern")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npz", help="track file to write")
    _tracking_options(p)
    p.set_defaults(run=_cmd_track)

    p = sub.add_parser("overlay", parents=[common], help="draw tracked landmarks over the frames",
                       description="Draw the tracked landmarks over the frames of INPUT, as one "
                                   "PNG frame or a whole MP4 video.")
    p.add_argument("input", help="video, image, folder, glob, or a track .npz from 'track'")
    p.add_argument("-o", "--output", required=True, metavar="OUT.png|OUT.mp4")
    p.add_argument("--track", metavar="TRACK.npz",
                   help="landmarks from 'facemime track' (default: track INPUT now)")
    p.add_argument("--frame", type=_frame_number, metavar="N",
                   help="frame to draw into a PNG (default: the first with a face)")
    p.add_argument("--no-mesh", action="store_true",
                   help="draw only the landmarks, not the fitted CANDIDE-3 mesh")
    _tracking_options(p)
    p.set_defaults(run=_cmd_overlay)

    p = sub.add_parser("fit", parents=[common], help="fit CANDIDE-3: shape once, action units "
                                                     "and pose every frame",
                       description="Fit the CANDIDE-3 mask to a video, photo or track file: "
                                   "the person's shape units on a neutral frame, then scale, "
                                   "pose and action units on every frame. Writes PERF.json.")
    p.add_argument("input", help="video, image, folder, glob, or a track .npz from 'track'")
    p.add_argument("-o", "--output", required=True, metavar="PERF.json")
    p.add_argument("--method", choices=("pose", "paper"), default="pose",
                   help="pose: full 3D head pose and every action unit, smoothed (default); "
                        "paper: the report's frontal 2D least-squares method")
    p.add_argument("--neutral-frame", default="auto", metavar="N|auto",
                   help="frame for the shape units and the neutral reference (default auto: "
                        "for pose, up to --neutral-count frontal frames at rest in every "
                        "region of the face, and each region's reference from its own rest "
                        "frames; for paper, the frame with the least expression)")
    p.add_argument("--neutral-count", type=int, default=5, metavar="N",
                   help="pose method: most neutral frames to fit the shape units on (default 5)")
    _neutral_from_option(p)
    p.add_argument("--actions", metavar="IDS",
                   help="comma-separated action unit ids (default: pose, the 23 units of "
                        "docs/performance.md; paper, AUV0,AUV11,AUV2,AUV3,AUV14,AUV5)")
    p.add_argument("--smooth", choices=("offline", "causal", "none"), default=None,
                   help="pose method: offline zero-lag smoothing (default for video), causal "
                        "One-Euro (as live), or none (default for a photo)")
    p.add_argument("--csv", metavar="PERF.csv", help="also write one row a frame as CSV")
    p.add_argument("--vertices", action="store_true",
                   help="also store every fitted vertex in the image (large)")
    _tracking_options(p)
    p.set_defaults(run=_cmd_fit)

    p = sub.add_parser("animate", parents=[common],
                       help="make other faces do what the driver does",
                       description="Drive one or more target faces with the expressions of "
                                   "DRIVER and write a video (or a still) of the driver and "
                                   "each target, front and in profile.")
    p.add_argument("input", metavar="DRIVER",
                   help="driving video, a track .npz, or a PERF.json from 'fit'")
    p.add_argument("--target", action="append", required=True, metavar="FACE",
                   help="photo of a neutral face to animate ('self': the driver's own "
                        "neutral frame); repeat for several")
    p.add_argument("-o", "--output", required=True, metavar="OUT.mp4|FIG.png")
    _animation_options(p)
    p.add_argument("--still", type=_frame_number, metavar="N",
                   help="write frame N only, as an image (-o FIG.png)")
    p.add_argument("--frames-dir", metavar="DIR", help="also write every frame as a PNG here")
    p.add_argument("--neutral-frame", default="auto", metavar="N|auto",
                   help="driver frame taken as neutral (default auto)")
    _neutral_from_option(p)
    _tracking_options(p)
    p.set_defaults(run=_cmd_animate)

    p = sub.add_parser("demo", parents=[common],
                       help="animate a photo that ships with scikit-image (pip install "
                            "'facemime[demo]')",
                       description="Animate scikit-image's 'astronaut' photo (Eileen Collins, "
                                   "NASA, public domain) with a scripted sequence: neutral, "
                                   "surprise, smile, speech; or with a real driver video.")
    p.add_argument("-o", "--output", default="demo.mp4", metavar="OUT.mp4",
                   help="video to write (default demo.mp4)")
    p.add_argument("--still", default=None, metavar="FIG.png",
                   help="still of the surprise (default: OUT with .png)")
    p.add_argument("--driver", metavar="VIDEO", help="drive with a real video instead")
    _animation_options(p)
    _tracking_options(p)
    p.set_defaults(run=_cmd_demo)

    p = sub.add_parser("models", parents=[common], help="where the models come from, and checks",
                       description="Find CANDIDE-3 and the face landmarker, check them, and say "
                                   "where each came from.")
    p.add_argument("--no-download", action="store_true",
                   help="do not download a missing model")
    p.set_defaults(run=_cmd_models)
    _add_export_commands(sub, common)
    return parser


def _neutral_from_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--neutral-from", metavar="PHOTO|PERF.json",
                   help="pose method: calibrate from a separate neutral recording, as live "
                        "trackers do: a photo (or video, or track .npz) of the same face at "
                        "rest, tracked and fitted, or a PERF.json from 'fit'; its shape units "
                        "become the identity and its neutral action units the reference")


def _check_neutral_from(args: argparse.Namespace, method: str = "pose") -> None:
    """Usage checks of --neutral-from, before any tracking."""
    from .errors import InputError

    if not getattr(args, "neutral_from", None):
        return
    if method != "pose":
        raise UsageError("--neutral-from calibrates the pose method; the paper method fits "
                         "its own neutral frame")
    if args.neutral_frame.strip().lower() != "auto":
        raise UsageError("give either --neutral-frame or --neutral-from, not both")
    if not Path(args.neutral_from).is_file():
        raise InputError(f"--neutral-from {args.neutral_from!r} does not exist")


def _neutral_from(args: argparse.Namespace, model, action_units):
    """What ``fit(neutral=...)`` takes for --neutral-from: a PERF.json's path (read by the
    library, which records its name), or the fit of a photo, video or track."""
    from .fitting import neutral_recording

    source = getattr(args, "neutral_from", None)
    if not source or source.lower().endswith(".json"):
        return source or None
    return neutral_recording(source, model, action_units=action_units,
                             landmarker=args.landmarker)


def _views(text: str) -> tuple[str, ...]:
    views = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in views if v not in ("front", "profile")]
    if not views or bad:
        raise argparse.ArgumentTypeError(f"expected front, profile or front,profile, got {text!r}")
    return views


def _animation_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--views", type=_views, default=("front", "profile"), metavar="VIEWS",
                   help="front, profile or front,profile (default)")
    p.add_argument("--size", type=_positive_int, default=512, metavar="PX",
                   help="size of each view, pixels (default 512)")
    p.add_argument("--yaw", type=float, default=70.0, metavar="DEG",
                   help="turn of the profile view, degrees (default 70)")
    p.add_argument("--no-light", action="store_true", help="do not shade the profile view")
    p.add_argument("--head-motion", action="store_true",
                   help="move the targets' heads with the driver's (front view)")
    p.add_argument("--no-overlay", action="store_true",
                   help="do not draw the fitted mesh over the driver")
    p.add_argument("--no-driver", action="store_true",
                   help="show only the target views (the result can be tracked again)")
    p.add_argument("--renderer", choices=("auto", "gl", "cpu"), default="auto",
                   help="gl (OpenGL, headless EGL on Linux), cpu (numpy), or auto (default: "
                        "gl where a context can be made)")
    p.add_argument("--no-head", action="store_true",
                   help="draw the profile as the bare mask (default: closed into a head with "
                        "skull and neck)")
    p.add_argument("--no-gaze", action="store_true",
                   help="keep the targets' eyes still (default: they look where the "
                        "driver looks)")
    p.add_argument("--mouth", choices=("synthetic", "driver", "dark"), default="synthetic",
                   help="the inside of an open mouth: synthetic (default: a cavity, teeth "
                        "and a tongue), driver (the driver's own, from its frames, in the "
                        "front view) or dark (one colour)")


def _animation_settings(args: argparse.Namespace):
    from .render.compose import ViewSettings
    from .retarget.animate import AnimationOptions

    size = args.size + args.size % 2
    return AnimationOptions(
        views=args.views,
        settings=ViewSettings(size=size, yaw=args.yaw, light=not args.no_light,
                              renderer=args.renderer, mouth=args.mouth,
                              head=not args.no_head),
        driver=not getattr(args, "no_driver", False),
        overlay=not args.no_overlay,
        head_motion=args.head_motion,
        gaze=not args.no_gaze,
    )


def _write_animation(args: argparse.Namespace, performance, targets, model, driver_path,
                     out: Path, *, still: int | None, frames_dir: Path | None) -> None:
    """Render and write the animation as MP4 (and PNG frames), or one still."""
    from PIL import Image

    from .io import atomic_output
    from .io.video import VideoWriter
    from .render import get_renderer
    from .retarget.animate import VIDEO_PRESET, animation_frames
    from .tracking.frames import open_frames

    options = _animation_settings(args)
    get_renderer(options.settings.renderer)  # fail early if a named renderer is missing
    driver_images = None
    wants_frames = options.driver or options.settings.mouth == "driver"
    if options.settings.mouth == "driver" and driver_path is None:
        raise UsageError("--mouth driver needs the driver's frames: give its video (or a "
                         "PERF.json whose source video is there)")
    if wants_frames and driver_path is not None:
        driver_images = (f.image for f in open_frames(driver_path, fps=args.fps))
    if still is not None:
        if not 0 <= still < performance.n_frames:
            raise UsageError(f"--still {still} is out of range: the driver has "
                             f"{performance.n_frames} frames")
        image = next(animation_frames(performance, targets, model, options,
                                      driver_images=driver_images, frames=[still]))
        with atomic_output(out) as tmp:
            Image.fromarray(image).save(tmp, format="PNG")
        return
    fps = performance.source.get("fps") or 25.0
    progress = _Progress("animating", enabled=not args.quiet)
    try:
        with VideoWriter(out, fps=fps, preset=VIDEO_PRESET) as video:
            frames = animation_frames(performance, targets, model, options,
                                      driver_images=driver_images)
            for i, image in enumerate(frames):
                video.write(image)
                if frames_dir is not None:
                    Image.fromarray(image).save(frames_dir / f"frame_{i:06d}.png")
                progress(i + 1, performance.n_frames)
    finally:
        progress.close()


def _cmd_animate(args: argparse.Namespace) -> int:
    from .fitting import fit
    from .io import check_writable
    from .model.files import load_candide
    from .performance import Performance, find_source
    from .retarget.target import Target, self_frame

    out = check_writable(args.output)
    suffix = out.suffix.lower()
    if args.still is not None and suffix != ".png":
        raise UsageError(f"with --still the output must end in .png, got {args.output!r}")
    if args.still is None and suffix != ".mp4":
        raise UsageError(f"animate output must end in .mp4 (or .png with --still), "
                         f"got {args.output!r}")
    frames_dir = None
    if args.frames_dir:
        frames_dir = Path(args.frames_dir)
        frames_dir.mkdir(parents=True, exist_ok=True)
        check_writable(frames_dir / "frame.png")
    for target in args.target:
        if target != "self" and not Path(target).is_file():
            raise UsageError(f"target photo {target!r} does not exist")
    _check_neutral_from(args)
    if args.neutral_from and args.input.lower().endswith(".json"):
        raise UsageError("--neutral-from calibrates a fit: give the driver video or track, "
                         "not a PERF.json (or fit it with --neutral-from first)")
    model = load_candide(args.candide)
    start = time.perf_counter()
    landmarks = None  # the driver's MediaPipe landmarks, where it was tracked here
    if args.input.lower().endswith(".json"):
        performance = Performance.load(args.input)
        found = find_source(performance.source, beside=args.input)
        driver_path = None if found is None else str(found)
        if found is None and performance.source.get("path"):
            log.warning("the driver video %s is not there (nor beside %s): showing the "
                        "targets only", performance.source["path"], args.input)
    else:
        neutral = _neutral_from(args, model, None)
        tracked = _track_or_load(args)
        performance = fit(tracked, model, neutral_frame=_neutral_frame(args.neutral_frame),
                          vertices=True, neutral=neutral)
        driver_path = tracked.source
        landmarks = tracked.landmarks
    targets = []
    for name in args.target:
        if name == "self":
            if driver_path is None:
                raise UsageError("--target self needs the driver's frames")
            if performance.vertices_2d is None:
                raise UsageError("--target self needs a driver fitted with --vertices")
            k = self_frame(performance)
            from .tracking.frames import open_frames

            image = next(f.image for f in open_frames(driver_path) if f.index == k)
            targets.append(Target.from_performance(
                performance, image, k, "self", model, driver_frame=True,
                landmarks=None if landmarks is None else landmarks[k]))
        else:
            targets.append(Target.from_photo(name, model, landmarker=args.landmarker))
    _write_animation(args, performance, targets, model, driver_path, out, still=args.still,
                     frames_dir=frames_dir)
    elapsed = time.perf_counter() - start
    missing = performance.n_frames - performance.n_fitted
    held = f", {missing} without a face (held)" if missing else ""
    what = f"frame {args.still}" if args.still is not None else f"{performance.n_frames} frames"
    print(f"{args.input}: animated {len(targets)} target(s), {what}{held}, "
          f"{elapsed:.1f} s -> {out}")
    return EXIT_OK


def _cmd_demo(args: argparse.Namespace) -> int:
    from .fitting import fit
    from .io import check_writable
    from .model.files import load_candide
    from .retarget.animate import demo_performance
    from .retarget.target import Target

    out = check_writable(args.output)
    if out.suffix.lower() != ".mp4":
        raise UsageError(f"demo output must end in .mp4, got {args.output!r}")
    still = check_writable(args.still or out.with_suffix(".png"))
    try:
        from skimage import data
    except ImportError as exc:
        raise UsageError("the demo's photo comes with scikit-image, which is not installed: "
                         "pip install 'facemime[demo]'") from exc
    model = load_candide(args.candide)
    start = time.perf_counter()
    target = Target.from_image(data.astronaut(), "astronaut", model,
                               landmarker=args.landmarker)
    driver_path = None
    if args.driver:
        args.input = args.driver
        performance = fit(_track_or_load(args), model, vertices=True)
        driver_path = args.driver
    else:
        performance = demo_performance(model)
    args.no_driver = driver_path is None
    args.fps = None
    _write_animation(args, performance, [target], model, driver_path, out, still=None,
                     frames_dir=None)
    # The still: the strongest expression of the sequence.
    frame = int(np.nanargmax(np.nansum(np.abs(performance.actions), axis=1)))
    _write_animation(args, performance, [target], model, driver_path, still, still=frame,
                     frames_dir=None)
    elapsed = time.perf_counter() - start
    print(f"demo: the astronaut photo, {performance.n_frames} frames, {elapsed:.1f} s "
          f"-> {out} and {still} (frame {frame})")
    return EXIT_OK


def _tracking_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("auto", "video", "image"), default="auto",
                   help="landmarker running mode (default auto: IMAGE for one still, "
                        "VIDEO otherwise)")
    p.add_argument("--max-faces", type=_positive_int, default=4, metavar="N",
                   help="most faces to consider when several are in view (default 4)")
    p.add_argument("--fps", type=_positive_float, metavar="FPS",
                   help="frame rate of an image sequence (default 25)")


def _track(args: argparse.Namespace, source: str):
    from .tracking.tracker import track

    progress = _Progress("tracking", enabled=not args.quiet)
    try:
        return track(source, landmarker=args.landmarker, mode=args.mode,
                     max_faces=args.max_faces, fps=args.fps, progress=progress)
    finally:
        progress.close()


def _cmd_track(args: argparse.Namespace) -> int:
    from .io import check_writable

    out = check_writable(args.output)
    if out.suffix.lower() != ".npz":
        raise UsageError(f"track output must end in .npz, got {args.output!r}")
    start = time.perf_counter()
    result = _track(args, args.input)
    elapsed = time.perf_counter() - start
    result.save(out)
    n, found = result.n_frames, result.n_found
    rate = f"{result.fps:.2f} fps" if result.fps else "still"
    lost = f", {result.decode_failures} did not decode" if result.decode_failures else ""
    print(f"{args.input}: face in {found} of {n} frames ({100.0 * found / n:.1f}%){lost}, "
          f"{result.width}x{result.height}, {rate}, {elapsed:.1f} s "
          f"({n / max(elapsed, 1e-9):.0f} frames/s) -> {out}")
    return EXIT_OK


def _neutral_frame(text: str) -> int | str:
    if text.strip().lower() == "auto":
        return "auto"
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"--neutral-frame must be a frame number or 'auto', got {text!r}"
                         ) from None
    if value < 0:
        raise UsageError(f"--neutral-frame must be >= 0, got {value}")
    return value


def _track_or_load(args: argparse.Namespace):
    """The track of INPUT: read from a .npz written by 'track', or tracked now."""
    from .tracking.track import Track

    if args.input.lower().endswith(".npz"):
        return Track.load(args.input)
    return _track(args, args.input)


def _cmd_fit(args: argparse.Namespace) -> int:
    from .fitting import fit
    from .io import check_writable
    from .model.files import load_candide

    out = check_writable(args.output)
    if out.suffix.lower() != ".json":
        raise UsageError(f"fit output must end in .json, got {args.output!r}")
    csv_out = check_writable(args.csv) if args.csv else None
    if csv_out is not None and csv_out.suffix.lower() != ".csv":
        raise UsageError(f"--csv output must end in .csv, got {args.csv!r}")
    neutral = _neutral_frame(args.neutral_frame)
    if args.method == "paper" and args.smooth is not None:
        raise UsageError("--smooth is for the pose method; the paper method has no smoothing")
    if args.neutral_count < 1:
        raise UsageError(f"--neutral-count must be >= 1, got {args.neutral_count}")
    _check_neutral_from(args, args.method)
    actions = None
    if args.actions:
        actions = [a.strip() for a in args.actions.split(",") if a.strip()]
        if not actions:
            raise UsageError("--actions lists no action unit")
    model = load_candide(args.candide)
    start = time.perf_counter()
    calibration = _neutral_from(args, model, actions)
    result = _track_or_load(args)
    performance = fit(result, model, method=args.method, neutral_frame=neutral,
                      action_units=actions, vertices=args.vertices, smoothing=args.smooth,
                      neutral_count=args.neutral_count, neutral=calibration)
    elapsed = time.perf_counter() - start
    performance.save(out)
    if csv_out is not None:
        from .export.csvfile import write_csv

        write_csv(csv_out, performance, layout="facemime")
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
    print(f"{args.input}: fitted {performance.n_fitted} of {performance.n_frames} frames "
          f"({performance.method} method), neutral frame{plural} {neutral_frames} "
          f"({performance.neutral_frame_chosen}), median residual {residual:.2f} px "
          f"({100 * relative:.1f}% of the eye-corner distance){quality}, {elapsed:.1f} s "
          f"-> {out}{extra}")
    return EXIT_OK


def _cmd_overlay(args: argparse.Namespace) -> int:
    from .io import check_writable
    from .render.overlay import OVERLAY_SUFFIXES, reader_for, write_overlay
    from .tracking.track import Track

    out = check_writable(args.output)
    if out.suffix.lower() not in OVERLAY_SUFFIXES:
        raise UsageError(f"overlay output must end in .png or .mp4, got {args.output!r}")
    source: str | None = args.input
    if args.track:
        result = Track.load(args.track)
    elif args.input.lower().endswith(".npz"):
        result, source = Track.load(args.input), None
    else:
        result = _track(args, args.input)
    reader = reader_for(result, source, fps=args.fps)
    mesh = None if args.no_mesh else _fitted_mesh(args, result)
    progress = _Progress("drawing", enabled=not args.quiet)
    try:
        write_overlay(reader, result, out, frame=args.frame, progress=progress, mesh=mesh)
    finally:
        progress.close()
    print(f"{reader.info.path}: landmarks over {'frame' if out.suffix == '.png' else 'frames'} "
          f"-> {out}")
    return EXIT_OK


def _fitted_mesh(args: argparse.Namespace, result):
    """The fitted CANDIDE-3 mesh of a track, or None (with a warning) without the model."""
    from .errors import ModelNotFoundError, NoFaceError
    from .fitting import fit
    from .model.files import load_candide

    try:
        model = load_candide(args.candide)
    except ModelNotFoundError as exc:
        log.warning("drawing the landmarks only: %s", exc)
        return None
    try:
        performance = fit(result, model, vertices=True)
    except NoFaceError:
        return None
    return performance.vertices_2d, model.triangles


def _cmd_models(args: argparse.Namespace) -> int:
    from .model.files import describe_landmarker, resolve_candide, resolve_landmarker
    from .model.wfm import read_wfm

    failures: list[FacemimeError] = []
    try:
        found = resolve_candide(args.candide, download=not args.no_download)
        model = read_wfm(found.path)
        official = "official 3.1.6" if found.official else "not the official 3.1.6 file"
        print(f"CANDIDE-3 {model.version or '?'}: {found.path} (from {found.origin})")
        print(f"  sha256 {found.sha256} ({official})")
        print(f"  {model.summary()}")
    except FacemimeError as exc:
        print(f"CANDIDE-3: not available: {exc}")
        failures.append(exc)
    try:
        found = resolve_landmarker(args.landmarker, download=not args.no_download)
        official = "Google's float16 v1" if found.official else "not Google's published file"
        print(f"face landmarker: {found.path} (from {found.origin})")
        print(f"  sha256 {found.sha256} ({official})")
        print(f"  {describe_landmarker(found)}")
    except FacemimeError as exc:
        print(f"face landmarker: not available: {exc}")
        failures.append(exc)
    if failures:
        raise failures[0]
    return EXIT_OK


# -- export and view -----------------------------------------------------------------
def _add_export_commands(sub, common: argparse.ArgumentParser) -> None:
    """Register ``export`` and ``view``."""
    p = sub.add_parser("export", parents=[common],
                       help="a performance as glTF morph-target animation or CSV",
                       description="Export PERF.json (from 'fit') as glTF 2.0 (.glb, or .gltf "
                                   "with .bin and .jpg beside it): the target's neutral mask, "
                                   "one morph target per action unit, an animation of their "
                                   "weights; or as an OpenFace-style CSV, one row a frame.")
    p.add_argument("input", metavar="PERF.json", help="performance from 'facemime fit'")
    p.add_argument("-o", "--output", required=True, metavar="OUT.glb|OUT.gltf|OUT.csv")
    _export_options(p)
    p.set_defaults(run=_cmd_export)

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
    p.add_argument("--port", type=_port, default=0, metavar="N",
                   help="port on 127.0.0.1 (default: a free one)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.set_defaults(run=_cmd_view)


def _export_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--target", metavar="FACE",
                   help="photo of a neutral face to animate, textured (default: the bare "
                        "CANDIDE-3 mask)")
    p.add_argument("--head-motion", action="store_true",
                   help="also animate the head's rotation, translation and scale")
    p.add_argument("--relative", action="store_true",
                   help="action units relative to the driver's neutral frame, as 'animate' "
                        "uses them (default: as fitted)")


def _export_target(args: argparse.Namespace, model):
    """The fitted target of ``--target``, or None; a missing photo is a one-line error."""
    from .errors import InputError
    from .retarget.target import Target

    if not args.target:
        return None
    if not Path(args.target).is_file():
        raise InputError(f"target photo {args.target!r} does not exist")
    return Target.from_photo(args.target, model, landmarker=args.landmarker)


def _cmd_export(args: argparse.Namespace) -> int:
    from .export import EXPORT_SUFFIXES, export
    from .io import check_writable
    from .model.files import load_candide
    from .performance import Performance

    out = check_writable(args.output)
    suffix = out.suffix.lower()
    if suffix not in EXPORT_SUFFIXES:
        raise UsageError(f"export output must end in {', '.join(EXPORT_SUFFIXES)}, "
                         f"got {args.output!r}")
    if suffix == ".csv" and (args.target or args.head_motion or args.relative):
        raise UsageError("--target, --head-motion and --relative apply to glTF output, "
                         "not to CSV")
    performance = Performance.load(args.input)
    start = time.perf_counter()
    model = target = None
    if suffix != ".csv":
        model = load_candide(args.candide)
        target = _export_target(args, model)
    written = export(performance, out, model=model, target=target,
                     head_motion=args.head_motion, relative=args.relative)
    elapsed = time.perf_counter() - start
    face = f" on {target.name}" if target is not None else ""
    motion = " with head motion" if args.head_motion else ""
    print(f"{args.input}: {performance.n_frames} frames, {len(performance.action_unit_ids)} "
          f"action units{face}{motion}, {elapsed:.1f} s -> "
          f"{', '.join(str(p) for p in written)}")
    return EXIT_OK


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535, got {value}")
    return value


def _cmd_view(args: argparse.Namespace) -> int:
    import shutil
    import webbrowser

    from .errors import InputError
    from .model.files import load_candide
    from .performance import Performance, find_source
    from .viewer import ViewServer, build_view, viewer_script

    viewer_script()  # fail first if the page's JavaScript was never built
    if args.driver and not Path(args.driver).is_file():
        raise InputError(f"driver video {args.driver!r} does not exist")
    if args.target and not Path(args.target).is_file():
        raise InputError(f"target photo {args.target!r} does not exist")
    server = ViewServer(None, port=args.port)  # a port in use is an error before any work
    try:
        performance = Performance.load(args.input)
    except FacemimeError:
        server.close()
        raise
    driver = None
    if not args.no_driver:
        found = find_source(performance.source, beside=args.input)
        driver = args.driver or (None if found is None else str(found))
        if driver is None and performance.source.get("path"):
            log.warning("the driver video %s is not there (nor beside %s): showing the "
                        "face only (--driver VIDEO names it)", performance.source["path"],
                        args.input)
    folder = None
    try:
        model = load_candide(args.candide)
        target = _export_target(args, model)
        folder = build_view(args.output, performance, model, target=target, driver=driver,
                            head_motion=args.head_motion, relative=args.relative)
        server.folder = folder
        server.start()
        print(f"{args.input}: {performance.n_frames} frames -> {folder}, serving at "
              f"{server.url} (Ctrl-C to stop)", flush=True)
        if not args.no_browser:
            webbrowser.open(server.url)
        server.wait()
    except KeyboardInterrupt:
        return EXIT_OK
    finally:
        server.close()
        if folder is not None and args.output is None:
            shutil.rmtree(folder, ignore_errors=True)
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``facemime`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    parser = build_parser()
    verbosity = 0
    try:
        args = parser.parse_args(argv)
        verbosity = getattr(args, "verbose", 0)
        run: Callable[[argparse.Namespace], int] | None = getattr(args, "run", None)
        if run is None:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        with _native_chatter_hidden(verbosity), _logging_to_stderr(verbosity):
            try:
                return run(args)
            except FacemimeError:
                if verbosity >= 2:
                    log.exception("traceback")
                raise
    except FacemimeError as exc:
        sys.stderr.write(f"facemime: error: {exc}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("facemime: interrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:
        if verbosity >= 2:
            raise
        sys.stderr.write(f"facemime: error: internal error: {type(exc).__name__}: {exc} "
                         "(run with -vv for details)\n")
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

