"""``facemime animate`` and ``facemime demo``: other faces doing what the driver does."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ..errors import UsageError
from .common import (
    EXIT_OK,
    neutral_from_option,
    output_file,
    progress,
    track_options,
    tracking_options,
)


def add_parsers(sub, common: argparse.ArgumentParser) -> None:
    """Register ``animate`` and ``demo``."""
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
    p.add_argument("--still", type=int, metavar="N",
                   help="write frame N only, as an image (-o FIG.png)")
    p.add_argument("--frames-dir", metavar="DIR", help="also write every frame as a PNG here")
    p.add_argument("--neutral-frame", default="auto", metavar="N|auto",
                   help="driver frame taken as neutral (default auto)")
    neutral_from_option(p)
    tracking_options(p)
    p.set_defaults(run=run_animate)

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
    tracking_options(p)
    p.set_defaults(run=run_demo)


def _animation_options(p: argparse.ArgumentParser) -> None:
    """The flags of AnimationOptions and its ViewSettings."""
    from ..render import RENDERERS
    from ..render.compose import ViewSettings
    from ..render.mouth import MOUTH_MODES
    from ..retarget.animate import VIEWS

    defaults = ViewSettings()
    p.add_argument("--views", default=",".join(VIEWS), metavar="VIEWS",
                   help=f"{', '.join(VIEWS)} or {','.join(VIEWS)} (default)")
    p.add_argument("--size", type=int, default=defaults.size, metavar="PX",
                   help=f"size of each view, pixels (default {defaults.size})")
    p.add_argument("--yaw", type=float, default=defaults.yaw, metavar="DEG",
                   help=f"turn of the profile view, degrees (default {defaults.yaw:g})")
    p.add_argument("--no-light", action="store_true", help="do not shade the profile view")
    p.add_argument("--head-motion", action="store_true",
                   help="move the targets' heads with the driver's (front view)")
    p.add_argument("--no-overlay", action="store_true",
                   help="do not draw the fitted mesh over the driver")
    p.add_argument("--no-driver", action="store_true",
                   help="show only the target views (the result can be tracked again)")
    p.add_argument("--renderer", choices=RENDERERS, default="auto",
                   help="gl (OpenGL, headless EGL on Linux), cpu (numpy), or auto (default: "
                        "gl where a context can be made)")
    p.add_argument("--no-head", action="store_true",
                   help="draw the profile as the bare mask (default: closed into a head with "
                        "skull and neck)")
    p.add_argument("--no-gaze", action="store_true",
                   help="keep the targets' eyes still (default: they look where the "
                        "driver looks)")
    p.add_argument("--mouth", choices=MOUTH_MODES, default=defaults.mouth,
                   help="the inside of an open mouth: synthetic (default: a cavity, teeth "
                        "and a tongue), driver (the driver's own, from its frames, in the "
                        "front view) or dark (one colour)")


def animation_options(args: argparse.Namespace, *, driver: bool):
    """The AnimationOptions of the flags (checked); ``driver``: show the driver cell."""
    from ..render.compose import ViewSettings
    from ..retarget.animate import AnimationOptions

    return AnimationOptions(
        views=args.views,
        settings=ViewSettings(size=args.size, yaw=args.yaw, light=not args.no_light,
                              renderer=args.renderer, mouth=args.mouth,
                              head=not args.no_head),
        driver=driver,
        overlay=not args.no_overlay,
        head_motion=args.head_motion,
        gaze=not args.no_gaze,
    )


def _frames_dir(text: str | None) -> Path | None:
    """The folder of --frames-dir, made, and checked to be writable."""
    from ..io import check_writable

    if not text:
        return None
    folder = Path(text)
    folder.mkdir(parents=True, exist_ok=True)
    check_writable(folder / "frame.png")
    return folder


def run_animate(args: argparse.Namespace) -> int:
    from ..fitting import FitOptions
    from ..model.files import load_candide
    from ..retarget.animate import check_animation_output, write_animation
    from ..retarget.driver import check_targets, load_driver, make_targets

    fitting = FitOptions(neutral_frame=args.neutral_frame, neutral=args.neutral_from)
    tracking = track_options(args)
    options = animation_options(args, driver=not args.no_driver)
    out = check_animation_output(args.output, still=args.still)
    frames_dir = _frames_dir(args.frames_dir)
    names = check_targets(args.target)
    model = load_candide(args.candide)
    start = time.perf_counter()
    with progress("tracking", args) as bar:
        driver = load_driver(args.input, model, fitting, tracking=tracking,
                             landmarker=args.landmarker, progress=bar)
    targets = make_targets(names, driver, model, landmarker=args.landmarker)
    with progress("animating", args) as bar:
        write_animation(driver.performance, targets, model, options, out,
                        driver_frames=driver.frames, still=args.still, frames_dir=frames_dir,
                        fps=tracking.fps, progress=bar)
    elapsed = time.perf_counter() - start
    performance = driver.performance
    missing = performance.n_frames - performance.n_fitted
    held = f", {missing} without a face (held)" if missing else ""
    what = f"frame {args.still}" if args.still is not None else f"{performance.n_frames} frames"
    print(f"{args.input}: animated {len(targets)} target(s), {what}{held}, "
          f"{elapsed:.1f} s -> {out}")
    return EXIT_OK


def run_demo(args: argparse.Namespace) -> int:
    from ..model.files import load_candide
    from ..retarget.animate import demo_performance, write_animation
    from ..retarget.driver import Driver, load_driver
    from ..retarget.target import Target

    tracking = track_options(args)
    options = animation_options(args, driver=args.driver is not None)
    out = output_file(args.output, (".mp4",), "demo output")
    still = output_file(args.still or str(out.with_suffix(".png")), (".png",), "--still")
    try:
        from skimage import data
    except ImportError as exc:
        raise UsageError("the demo's photo comes with scikit-image, which is not installed: "
                         "pip install 'facemime[demo]'") from exc
    model = load_candide(args.candide)
    start = time.perf_counter()
    target = Target.from_image(data.astronaut(), "astronaut", model,
                               landmarker=args.landmarker)
    if args.driver:
        with progress("tracking", args) as bar:
            driver = load_driver(args.driver, model, tracking=tracking,
                                 landmarker=args.landmarker, progress=bar)
    else:
        driver = Driver(demo_performance(model))
    performance = driver.performance
    with progress("animating", args) as bar:
        write_animation(performance, [target], model, options, out,
                        driver_frames=driver.frames, progress=bar)
    # The still: the strongest expression of the sequence.
    frame = int(np.nanargmax(np.nansum(np.abs(performance.actions), axis=1)))
    write_animation(performance, [target], model, options, still,
                    driver_frames=driver.frames, still=frame)
    elapsed = time.perf_counter() - start
    print(f"demo: the astronaut photo, {performance.n_frames} frames, {elapsed:.1f} s "
          f"-> {out} and {still} (frame {frame})")
    return EXIT_OK
