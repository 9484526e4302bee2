"""Live latency, drops, CPU, memory and jitter, beside MediaPipe's own LIVE_STREAM mode.

Plays a 640x480, 30 fps clip (OpenFace's ``2015-10-15-15-14.avi`` from ../shared, looped
to ``--seconds``) in real time as a camera would, and runs facemime's live loop on it,
calibrated on the clip's own offline fit, sending VMC, Live Link Face and iFacialMocap
packets to receivers on 127.0.0.1. Prints, for that run:

- latency from a frame decoded to its last packet sent, p50 and p95 (goal 15 and 25 ms),
  and the first and the last minute's p95 (goal: within 10% of each other);
- frames dropped (goal at most 1%);
- CPU, in cores (process CPU time over wall time; goal at most 1.2), and resident memory
  growth from the end of the first minute to the end (goal at most 30 MB);
- in a second run of at most a minute (its latency not counted: it fits every frame
  twice), the channels' jitter on still stretches (frames whose jaw, blink, smile, brow
  and gaze channels move less than 0.02 over 5 frames of the unsmoothed channels: a
  saccade is the eyes moving, not jitter), smoothed over unsmoothed (goal at most 0.6),
  and the smoothing's lag (frames, by cross-correlation of the jaw channel: goal at most
  1).

The frames are tracked as ``facemime live --tracker`` would (``--tracker``, default
auto: MediaPipe's landmark model on LiteRT between MediaPipe's acquisitions where
``ai-edge-litert`` is installed, else MediaPipe's landmarker on every frame).

Then, on the same frames in the same run, MediaPipe's FaceLandmarker in LIVE_STREAM mode
alone: the latency from a frame handed to it to its result (what a tracker built on it
would add before any fit or packet), and the frames it dropped.

Usage::

    python benchmarks/bench_live.py [--seconds 300] [--tracker auto|litert|mediapipe]
"""

from __future__ import annotations

import argparse
import os
import resource
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_memory import looped_video  # noqa: E402

SHARED = HERE.parent.parent / "shared"
CLIP = SHARED / "data" / "videos" / "2015-10-15-15-14.avi"


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


class Sink:
    """A UDP receiver on 127.0.0.1 counting what arrives."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.count = 0
        self.stop = threading.Event()
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                self.sock.recvfrom(65536)
                self.count += 1
            except TimeoutError:
                continue


def _session(video: Path, calibration_path: Path, tracker: str):
    """What ``facemime live --tracker TRACKER`` sets up: the model, the calibration, the
    source (decoding), MediaPipe's landmarker, what tracks the frames (it, or LiteRT
    acquiring with it) and the fitter."""
    from facemime.live.fitter import Calibration, LiveFitter
    from facemime.live.source import LiveSource, input_of
    from facemime.model.files import load_candide, resolve_landmarker
    from facemime.performance import Performance
    from facemime.tracking.lite import LiteTracker
    from facemime.tracking.tracker import Landmarker

    model = load_candide()
    calibration = Calibration.from_performance(Performance.load(calibration_path), "clip")
    path = resolve_landmarker().path
    landmarker = Landmarker(path, video=True, num_faces=1)
    frames = LiteTracker(path, landmarker) if tracker == "litert" else landmarker
    source = LiveSource(input_of(str(video), realtime=True))  # decoding from here on
    fitter = LiveFitter(model, calibration, (source.width, source.height))
    return model, calibration, source, landmarker, frames, fitter


def live_run(video: Path, calibration_path: Path, seconds: float, tracker: str) -> dict:
    """The measured run: the loop, its three outputs and a clock, nothing kept."""
    from facemime.live.outputs import IfmOutput, LiveLinkOutput, VmcOutput
    from facemime.live.session import LiveStats, run_live

    _, _, source, landmarker, frames, fitter = _session(video, calibration_path, tracker)
    sinks = [Sink() for _ in range(3)]
    outputs = [VmcOutput(("127.0.0.1", sinks[0].port)),
               LiveLinkOutput(("127.0.0.1", sinks[1].port), source.fps),
               IfmOutput(("127.0.0.1", sinks[2].port))]
    marks: list = []

    class Clock:
        def send(self, frame) -> None:
            if len(marks) % 30 == 0:
                marks.append((time.perf_counter(), rss_mb()))
            else:
                marks.append((time.perf_counter(), np.nan))

    stats = LiveStats()
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    wall0 = time.perf_counter()
    run_live(source, frames, fitter, [*outputs, Clock()], duration_s=seconds,
             stats=stats)
    wall = time.perf_counter() - wall0
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    source.close()
    landmarker.close()
    for s in sinks:
        s.stop.set()
    return {"stats": stats, "wall": wall,
            "cpu": (cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime) / wall,
            "marks": marks, "received": [s.count for s in sinks]}


def jitter_run(video: Path, calibration_path: Path, seconds: float, tracker: str) -> dict:
    """A second run (its latency not counted): each frame's channels smoothed, and
    unsmoothed from a second fitter whose filters pass everything."""
    from facemime.fitting.smoothing import OneEuro, SmoothingParameters
    from facemime.live.fitter import LiveFitter
    from facemime.live.session import run_live

    model, calibration, source, landmarker, frames, fitter = _session(video, calibration_path,
                                                                       tracker)
    raw_fitter = LiveFitter(model, calibration, (source.width, source.height))
    passing = SmoothingParameters(np.array([1e6]), np.array([0.0]), np.array([1e6]))
    raw_fitter._pose = OneEuro(passing, raw_fitter._pose.hat.size)
    raw_fitter._gaze = OneEuro(passing, 4)
    raw: list = []
    smoothed: list = []
    original = fitter.step

    def step(face, t):
        raw_fitter.blendshape_names = fitter.blendshape_names
        raw.append(raw_fitter.step(face, t).channels)
        return original(face, t)

    fitter.step = step  # type: ignore[method-assign]

    class Tap:
        def send(self, frame) -> None:
            smoothed.append(frame.channels)

    run_live(source, frames, fitter, [Tap()], duration_s=seconds)
    source.close()
    landmarker.close()
    return {"raw": np.array(raw), "smoothed": np.array(smoothed)}


def mediapipe_live_stream(video: Path, seconds: float) -> dict:
    """MediaPipe's FaceLandmarker in LIVE_STREAM mode on the same frames in real time."""
    import mediapipe as mp
    from mediapipe.tasks.python import BaseOptions, vision

    from facemime.live.source import LiveSource, input_of
    from facemime.model.files import resolve_landmarker

    sent: dict[int, float] = {}
    latency: list[float] = []

    def done(result, image, ms) -> None:
        if ms in sent:
            latency.append(1000.0 * (time.perf_counter() - sent.pop(ms)))

    options = vision.FaceLandmarkerOptions(
        base_options=BaseOptions(model_asset_path=str(resolve_landmarker().path)),
        running_mode=vision.RunningMode.LIVE_STREAM, num_faces=1,
        output_face_blendshapes=True, output_facial_transformation_matrixes=True,
        result_callback=done)
    handed = 0
    with vision.FaceLandmarker.create_from_options(options) as landmarker:
        source = LiveSource(input_of(str(video), realtime=True))  # once MediaPipe is up
        last = -1
        for frame in source:
            ms = max(int(frame.time * 1000), last + 1)
            last = ms
            sent[ms] = frame.decoded
            landmarker.detect_async(mp.Image(image_format=mp.ImageFormat.SRGB,
                                             data=frame.image), ms)
            handed += 1
            if frame.time >= seconds:
                break
        # Counted here: the source goes on decoding (and replacing) while the last
        # results come in.
        decoded, dropped = source.decoded, source.dropped
        time.sleep(0.5)
    source.close()
    return {"latency": np.array(latency), "handed": handed, "decoded": decoded,
            "dropped": dropped}


def still_jitter(raw: np.ndarray, smoothed: np.ndarray) -> tuple[float, int]:
    """Smoothed over raw jitter on still stretches, and the jaw's lag in frames."""
    from facemime.channels import ARKIT_NAMES
    from facemime.fitting.smoothing import jitter

    moving = [ARKIT_NAMES.index(n) for n in ("jawOpen", "eyeBlinkLeft", "eyeBlinkRight",
                                             "mouthSmileLeft", "browInnerUp")]
    moving += [k for k, n in enumerate(ARKIT_NAMES) if n.startswith("eyeLook")]
    n = len(raw)
    still = np.zeros(n, bool)
    for i in range(n - 5):
        window = raw[i:i + 5][:, moving]
        still[i:i + 5] |= (np.ptp(window, axis=0) < 0.02).all()
    active = np.ptp(raw[still], axis=0) > 0
    ratio = jitter(smoothed, still)[active] / np.maximum(jitter(raw, still)[active], 1e-12)
    jaw = ARKIT_NAMES.index("jawOpen")
    a, b = raw[:, jaw] - raw[:, jaw].mean(), smoothed[:, jaw] - smoothed[:, jaw].mean()
    lags = range(0, 6)
    lag = max(lags, key=lambda k: float(np.dot(a[:n - k], b[k:])))
    return float(np.nanmedian(ratio)), lag


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=300.0)
    parser.add_argument("--tracker", choices=("auto", "litert", "mediapipe"), default="auto",
                        help="what tracks the frames, as facemime live's --tracker "
                             "(default auto: litert where installed)")
    args = parser.parse_args()
    from facemime.tracking.lite import lite_available

    tracker = ("litert" if lite_available() else "mediapipe") if args.tracker == "auto" \
        else args.tracker
    os.environ.setdefault("FACEMIME_CANDIDE", str(SHARED / "models" / "candide3.wfm"))
    os.environ.setdefault("FACEMIME_LANDMARKER", str(SHARED / "models" / "face_landmarker.task"))
    from facemime.fitting import fit
    from facemime.model.files import load_candide
    from facemime.tracking.tracker import track

    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        video = looped_video(CLIP, args.seconds + 2, work / "live.mp4")
        fit(track(CLIP), load_candide()).save(work / "calibration.json")
        run = live_run(video, work / "calibration.json", args.seconds, tracker)
        jitters = jitter_run(video, work / "calibration.json", min(args.seconds, 60.0),
                             tracker)
        stock = mediapipe_live_stream(video, args.seconds)
    s = run["stats"]
    lat = np.array(s.latency_ms)
    t = np.array([m[0] for m in run["marks"]]) - run["marks"][0][0]
    first, last = t <= 60.0, t >= t[-1] - 60.0
    rss = np.array([m[1] for m in run["marks"]])
    sampled = np.isfinite(rss)
    minute = rss[first & sampled][-1] if (first & sampled).any() else rss[sampled][0]
    end = rss[sampled][-1]
    ratio, lag = still_jitter(jitters["raw"], jitters["smoothed"])
    dropped = s.dropped / max(s.decoded, 1)
    print(f"{CLIP.name} looped to {args.seconds:g} s, 640x480 at 30 fps, in real time")
    print(f"facemime live (tracker {tracker}): {s.processed} frames, latency p50 "
          f"{np.percentile(lat, 50):.1f} ms, p95 {np.percentile(lat, 95):.1f} ms "
          "(goals 15, 25)")
    print(f"  first minute p95 {np.percentile(lat[first], 95):.1f} ms, last minute p95 "
          f"{np.percentile(lat[last], 95):.1f} ms (goal: within 10%)")
    print(f"  dropped {s.dropped} of {s.decoded} decoded ({100 * dropped:.2f}%, goal <= 1%)")
    print(f"  CPU {run['cpu']:.2f} cores (goal <= 1.2); memory {minute:.0f} MB after the first "
          f"minute, {end:.0f} MB at the end: {end - minute:+.0f} MB (goal <= 30)")
    print(f"  jitter on still stretches ({min(args.seconds, 60.0):g} s run): {ratio:.2f} of "
          f"the unsmoothed (goal <= 0.6), jaw lag {lag} frames (goal <= 1)")
    print(f"  packets received: VMC {run['received'][0]}, Live Link {run['received'][1]}, "
          f"iFacialMocap {run['received'][2]}")
    m = stock["latency"]
    print(f"MediaPipe LIVE_STREAM alone, same frames: {len(m)} results of {stock['handed']} "
          f"frames handed, latency p50 {np.percentile(m, 50):.1f} ms, p95 "
          f"{np.percentile(m, 95):.1f} ms; {stock['dropped']} of {stock['decoded']} decoded "
          "frames dropped before it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
