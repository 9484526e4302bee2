"""Reliability: commands stopped from outside leave nothing behind, and say so in one line.

Each command runs as a user runs it (``python -m facemime`` in a fresh process) and is
sent SIGTERM (or SIGHUP) while it writes; it must exit 128 + the signal's number with
one line on stderr and leave no file in its output folder, hidden ``.part`` files and
temporary folders included.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_file

#: Seconds a command may take to start writing before the test gives up.
START_S = 60.0
#: Seconds a command may take to stop after the signal.
STOP_S = 20.0


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _wait_for(condition, seconds: float, proc: subprocess.Popen) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if condition():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    return False


def _stop_while_writing(argv: list[str], out_dir: Path, started, signum: int,
                        cwd: Path | None = None) -> tuple[int, str]:
    """Run ``argv``; once ``started()`` is true, send ``signum``; return (code, stderr)."""
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([sys.executable, "-m", "facemime", *argv], stdout=err,
                                stderr=err, env=_env(), cwd=cwd)
        try:
            began = _wait_for(started, START_S, proc)
            assert began, f"{argv[0]} did not start writing (exit {proc.poll()})"
            proc.send_signal(signum)
            code = proc.wait(timeout=STOP_S)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        err.seek(0)
        return code, err.read().decode(errors="replace")


def _parts(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.endswith(".part") or ".part" in p.name]


def _last_line(err: str) -> str:
    lines = [line.split("\r")[-1] for line in err.splitlines()]
    lines = [line for line in lines if line.strip()]
    assert lines, "nothing on stderr"
    assert "Traceback" not in err, err
    return lines[-1]


def _long_performance(tmp_path: Path, candide, frames: int = 3000) -> Path:
    """A scripted PERF.json long enough to be stopped while animating."""
    from facemime.retarget.animate import demo_performance

    demo = demo_performance(candide)
    reps = -(-frames // demo.n_frames)
    import dataclasses

    n = demo.n_frames * reps
    fields = {name: np.concatenate([getattr(demo, name)] * reps) for name in (
        "success", "scale", "rotation", "translation", "actions", "residual",
        "eye_distance", "confidence")}
    perf = dataclasses.replace(demo, time=np.arange(n) / 25.0,
                               source={**demo.source, "frames": n}, **fields)
    return perf.save(tmp_path / "long.json")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["TERM", "HUP"])
def test_animate_stopped_leaves_nothing(tmp_path, candide, landmarker_path, signum):
    perf = _long_performance(tmp_path, candide)
    out = tmp_path / "out"
    out.mkdir()
    photo = shared_file("data", "images", "audrey.jpg")
    code, err = _stop_while_writing(
        ["animate", str(perf), "--target", str(photo), "--views", "front", "--size", "128",
         "--renderer", "cpu", "-q", "-o", str(out / "anim.mp4")],
        out, lambda: bool(_parts(out)), signum)
    assert code == 128 + signum, err
    assert _last_line(err) == f"facemime: stopped by {signal.Signals(signum).name}"
    assert list(out.iterdir()) == []


def test_overlay_stopped_leaves_nothing(tmp_path, shared_track):
    video = shared_file("data", "videos", "default.wmv")
    track = shared_track("default.wmv").save(tmp_path / "t.npz")
    out = tmp_path / "out"
    out.mkdir()
    code, err = _stop_while_writing(
        ["overlay", str(video), "--track", str(track), "-q", "-o", str(out / "o.mp4")],
        out, lambda: bool(_parts(out)), signal.SIGTERM)
    assert code == 143, err
    assert _last_line(err) == "facemime: stopped by SIGTERM"
    assert list(out.iterdir()) == []


def test_view_stopped_removes_its_folder(tmp_path, candide):
    """view without -o serves a temporary folder; SIGTERM removes it."""
    perf = _long_performance(tmp_path, candide, frames=50)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    log = tmp_path / "view.log"
    with open(log, "wb") as sink:
        proc = subprocess.Popen([sys.executable, "-m", "facemime", "view", str(perf),
                                 "--no-browser"], stdout=sink, stderr=sink,
                                env={**_env(), "TMPDIR": str(scratch)})  # the child's only
    try:
        assert _wait_for(lambda: b"serving at" in log.read_bytes(), START_S, proc), \
            log.read_text()
        assert any(scratch.iterdir())  # the folder it serves
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=STOP_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if code != 143 and "viewer JavaScript" in log.read_text():
        pytest.skip("the viewer's bundle is not built here (make viewer)")
    assert code == 143, log.read_text()
    assert _last_line(log.read_text()) == "facemime: stopped by SIGTERM"
    assert list(scratch.iterdir()) == []


# -- inputs and sizes ---------------------------------------------------------------------
def test_a_16_bit_grey_png_reads_as_its_picture(tmp_path):
    """PIL's I;16 (a 16-bit greyscale PNG) is scaled to 8 bits, not clipped to white."""
    from PIL import Image

    from facemime.tracking.frames import open_frames

    grey = np.asarray(Image.open(shared_file("data", "images", "audrey.jpg")).convert("L"))
    deep = grey.astype(np.uint16) * 257
    Image.fromarray(deep).save(tmp_path / "deep.png")
    assert Image.open(tmp_path / "deep.png").mode == "I;16"
    with open_frames(tmp_path / "deep.png") as frames:
        (frame,) = list(frames)
    assert frame.image.shape == (*grey.shape, 3) and frame.image.dtype == np.uint8
    np.testing.assert_array_equal(frame.image[..., 1], grey)


def test_a_16_bit_png_face_is_found(tmp_path, landmarker_path):
    from PIL import Image

    from facemime.tracking.tracker import track

    grey = np.asarray(Image.open(shared_file("data", "images", "audrey.jpg")).convert("L"))
    Image.fromarray(grey.astype(np.uint16) * 257).save(tmp_path / "deep.png")
    assert track(tmp_path / "deep.png", landmarker=landmarker_path).success.all()


def _never(*args, **kwargs):
    raise AssertionError("the landmarker was started: the input was not refused first")


def test_an_image_past_the_pixel_limit_is_refused(tmp_path, monkeypatch, capsys):
    """Past PIL's limit (lowered here: a real one is 89 Mpx): exit 2, one line, and the
    landmarker never started."""
    from PIL import Image

    from conftest import one_error_line
    from facemime.cli import main
    from facemime.tracking import tracker

    photo = shared_file("data", "images", "audrey.jpg")
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 10_000)
    monkeypatch.setattr(tracker, "Landmarker", _never)
    assert main(["track", str(photo), "-o", str(tmp_path / "t.npz")]) == 2
    assert "too large" in one_error_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("flag, value, says", [
    ("--size", "100000", "--size must be at most 4096"),
    ("--size", "0", "--size must be a positive integer"),
    ("--yaw", "inf", "--yaw must be a finite number"),
    ("--yaw", "nan", "--yaw must be a finite number"),
])
def test_animate_refuses_sizes_it_cannot_draw(tmp_path, candide, capsys, monkeypatch, flag,
                                              value, says):
    """Every user-controlled size is bounded: refused with exit 2 before any work (the
    landmarker never started, no file)."""
    from conftest import one_error_line
    from facemime.cli import main
    from facemime.tracking import tracker

    perf = _long_performance(tmp_path, candide, frames=10)
    photo = shared_file("data", "images", "audrey.jpg")
    monkeypatch.setattr(tracker, "Landmarker", _never)
    code = main(["animate", str(perf), "--target", str(photo), flag, value,
                 "-o", str(tmp_path / "a.mp4")])
    assert code == 2
    assert says in one_error_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.json"]


def _write_video(path: Path, frames: list[np.ndarray], *, rotation: int = 0,
                 times: list[float] | None = None, fps: int = 25) -> Path:
    import fractions

    import av

    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=fps)
        h, w = frames[0].shape[:2]
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.codec_context.time_base = fractions.Fraction(1, 1000)
        if rotation:
            stream.set_display_rotation(rotation)
        for i, image in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = int(round(1000 * (times[i] if times else i / fps)))
            frame.time_base = fractions.Fraction(1, 1000)
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


def test_a_phone_video_is_tracked_as_displayed(tmp_path, landmarker_path):
    """A portrait video stored sideways with a 90-degree display matrix: frames, size and
    head pose are those of the picture as players show it."""
    from PIL import Image

    from facemime.tracking.frames import open_frames
    from facemime.tracking.tracker import track

    upright = np.asarray(Image.open(shared_file("data", "images", "audrey.jpg")).convert("RGB"))
    upright = upright[: upright.shape[0] // 2 * 2, : upright.shape[1] // 2 * 2]
    stored = np.rot90(upright, -1)  # turned a quarter clockwise, as a phone stores it
    video = _write_video(tmp_path / "phone.mp4", [stored] * 6, rotation=90)
    with open_frames(video) as frames:
        assert (frames.info.width, frames.info.height) == (upright.shape[1], upright.shape[0])
        first = next(iter(frames)).image
    assert first.shape == upright.shape
    assert np.abs(first.astype(int) - upright).mean() < 8  # the codec's loss only
    tracked = track(video, landmarker=landmarker_path)
    assert (tracked.width, tracked.height) == (upright.shape[1], upright.shape[0])
    from facemime.fitting import fit
    from facemime.model.files import load_candide

    perf = fit(tracked, load_candide(None), neutral_frame=0, smoothing="none")
    assert np.abs(perf.rotation[:, 2]).max() < 15, perf.rotation[:, 2]


def test_a_video_without_a_frame_count_loses_no_frames(tmp_path, caplog):
    """Matroska keeps no frame count: the duration-times-rate estimate is not a count,
    and irregular frame times do not make 'frames that did not decode'."""
    import logging

    from facemime.tracking.frames import open_frames

    rng = np.random.default_rng(5)
    frames = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(30)]
    times = np.cumsum(rng.uniform(0.02, 0.2, 30)) - 0.02  # variable frame rate
    video = _write_video(tmp_path / "vfr.mkv", frames, times=list(times))
    with caplog.at_level(logging.WARNING), open_frames(video) as reader:
        got = list(reader)
        assert len(got) == 30 and reader.failed == 0
    assert not reader.info.counted
    assert "did not decode" not in caplog.text
    np.testing.assert_allclose([f.time for f in got], times - times[0], atol=2e-3)


def test_overlay_refuses_another_videos_track(tmp_path, shared_track, capsys):
    from conftest import one_error_line
    from facemime.cli import main

    other = shared_track("grid/bbaf2n.mpg").save(tmp_path / "grid.npz")  # 360x288, 75 frames
    video = shared_file("data", "videos", "default.wmv")  # 640x480, 288 frames
    out = tmp_path / "o.mp4"
    assert main(["overlay", str(video), "--track", str(other), "-q", "-o", str(out)]) == 2
    assert "not this video's track" in one_error_line(capsys.readouterr().err)
    assert not out.exists() and not _parts(tmp_path)


def test_overlay_does_not_replace_its_input(tmp_path, capsys):
    from PIL import Image

    from conftest import one_error_line
    from facemime.cli import main

    photo = tmp_path / "face.png"
    Image.open(shared_file("data", "images", "audrey.jpg")).save(photo)
    before = photo.read_bytes()
    assert main(["overlay", str(photo), "-o", str(photo)]) == 2
    assert "replace its own input" in one_error_line(capsys.readouterr().err)
    assert photo.read_bytes() == before


def test_animate_a_performance_from_the_neutral_frame_given(tmp_path, candide, capsys):
    """--neutral-frame with a PERF.json driver takes the motion relative to that frame (it
    was silently ignored); a frame out of range is refused."""
    from conftest import one_error_line
    from facemime.cli import main

    perf = _long_performance(tmp_path, candide, frames=10)
    photo = shared_file("data", "images", "audrey.jpg")
    stills = {}
    for frame in ("auto", "0", "40"):
        out = tmp_path / f"still_{frame}.png"
        assert main(["animate", str(perf), "--target", str(photo), "--views", "front",
                     "--size", "128", "--renderer", "cpu", "--no-driver", "--still", "60",
                     "--neutral-frame", frame, "-q", "-o", str(out)]) == 0
        stills[frame] = out.read_bytes()
    assert stills["0"] == stills["auto"]  # the demo's neutral frame is 0
    assert stills["40"] != stills["0"]
    capsys.readouterr()
    assert main(["animate", str(perf), "--target", str(photo), "--neutral-frame", "99999",
                 "-q", "-o", str(tmp_path / "x.mp4")]) == 2
    assert "out of range" in one_error_line(capsys.readouterr().err)


# -- a full disk ----------------------------------------------------------------------------
@pytest.fixture
def small_disk(tmp_path):
    """A 16 KB tmpfs (root, and a kernel that lets the test mount one), unmounted after."""
    folder = tmp_path / "small"
    folder.mkdir()
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(folder)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)


def test_a_full_disk_is_a_clean_error(small_disk, tmp_path, candide, capsys):
    """Every writer on a full disk: exit 2, "no space left on device writing X", and
    nothing left on the disk."""
    from conftest import one_error_line
    from facemime.cli import main

    perf = _long_performance(tmp_path, candide, frames=10)
    photo = shared_file("data", "images", "audrey.jpg")
    runs = {
        "PERF.json": ["fit", str(photo), "--vertices", "-q"],
        "face.glb": ["export", str(perf)],
        "perf.csv": ["export", str(perf)],
        "overlay.png": ["overlay", str(photo), "--no-mesh"],
        "anim.mp4": ["animate", str(perf), "--target", str(photo), "--views", "front",
                     "--size", "128", "--renderer", "cpu", "-q"],
    }
    for name, argv in runs.items():
        target = small_disk / name
        filler = small_disk / "filler"
        filler.write_bytes(b"\0" * 12288)  # three quarters full before each run
        assert main([*argv, "-o", str(target)]) == 2, name
        line = one_error_line(capsys.readouterr().err)
        assert "no space left on device writing" in line and name in line, line
        filler.unlink()
        assert list(small_disk.iterdir()) == [], name


# -- bad numbers and odd files: one line, exit 2 ---------------------------------------------
def _audio_only(path: Path) -> Path:
    import av

    with av.open(str(path), "w") as out:
        stream = out.add_stream("aac", rate=8000)
        samples = np.zeros((1, 1024), np.float32)
        for i in range(4):
            frame = av.AudioFrame.from_ndarray(samples, format="fltp", layout="mono")
            frame.sample_rate, frame.pts = 8000, i * 1024
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


def _perf_with(tmp_path: Path, candide, edit) -> Path:
    import json

    doc = json.loads(_long_performance(tmp_path, candide, frames=10).read_text())
    edit(doc)
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(doc))
    return path


def _nan_scale(doc):
    doc["frames"]["scale"][3] = None


def _huge_action(doc):
    doc["frames"]["actions"][5][0] = 1e300


@pytest.mark.parametrize("case", ["fps-inf", "fps-tiny", "audio-only", "candide-folder",
                                  "binary-wfm", "perf-nan", "perf-huge", "still-gif",
                                  "actions-twice"])
def test_bad_input_is_one_line_and_exit_2(case, tmp_path, candide, candide_path, capsys,
                                          monkeypatch):
    from conftest import one_error_line
    from facemime.cli import main

    photo = str(shared_file("data", "images", "audrey.jpg"))
    video = str(shared_file("data", "videos", "grid", "bbaf2n.mpg"))
    out = str(tmp_path / "out.npz")
    cases = {
        "fps-inf": lambda: (["track", video, "--fps", "inf", "-o", out], "--fps must be"),
        "fps-tiny": lambda: (["track", video, "--fps", "1e-300", "-o", out],
                             "--fps must be from"),
        "audio-only": lambda: (["track", str(_audio_only(tmp_path / "a.m4a")), "-o", out],
                               "has no video stream"),
        "candide-folder": lambda: (["models"], "is a folder, not a file"),
        "binary-wfm": lambda: (["models"], "binary.wfm"),
        "perf-nan": lambda: (["export", str(_perf_with(tmp_path, candide, _nan_scale)), "-o",
                              str(tmp_path / "x.csv")],
                             "frame 3 is marked fitted but its scale"),
        "perf-huge": lambda: (["export", str(_perf_with(tmp_path, candide, _huge_action)),
                               "-o", str(tmp_path / "x.csv")],
                              "frame 5 is marked fitted but its actions"),
        "still-gif": lambda: (["demo", "-o", str(tmp_path / "d.mp4"), "--still",
                               str(tmp_path / "d.gif")], "--still must end in .png"),
        "actions-twice": lambda: (["fit", photo, "--actions", "AUV11,AUV11", "-o",
                                   str(tmp_path / "p.json")], "listed twice"),
    }
    argv, says = cases[case]()
    if case == "candide-folder":
        monkeypatch.setenv("FACEMIME_CANDIDE", str(tmp_path))
    if case == "binary-wfm":
        blob = tmp_path / "binary.wfm"
        blob.write_bytes(b"\x7fELF" + bytes(range(1, 256)) * 40)
        monkeypatch.setenv("FACEMIME_CANDIDE", str(blob))
    before = set(tmp_path.iterdir())
    code = main(argv)
    line = one_error_line(capsys.readouterr().err)
    assert code == 2, line
    assert says in line, line
    assert len(line) < 400
    assert set(tmp_path.iterdir()) == before


# -- the matrix: every command that reads an input, every kind of bad input ----------------
def _bad_input(kind: str, folder: Path, suffix: str) -> Path:
    path = folder / f"bad_{kind}{suffix}"
    if kind == "missing":
        return path
    if kind == "zero-bytes":
        path.write_bytes(b"")
    elif kind == "wrong-type":
        path.write_text("this is not what the name says\n" * 20)
    elif kind == "truncated":
        source = shared_file("data", "videos", "grid", "bbaf2n.mpg") if suffix != ".json" \
            else None
        data = source.read_bytes()[:600] if source else b'{"format": "facemime.perf'
        path.write_bytes(data)
    elif kind == "folder":
        path.mkdir()
    return path


#: Each command that reads an input, and the suffix its input has.
READERS = {
    "track": (".mp4", lambda i, o: ["track", str(i), "-o", str(o / "t.npz")]),
    "overlay": (".mp4", lambda i, o: ["overlay", str(i), "-o", str(o / "o.png")]),
    "fit": (".mp4", lambda i, o: ["fit", str(i), "-o", str(o / "p.json")]),
    "fit-track": (".npz", lambda i, o: ["fit", str(i), "-o", str(o / "p.json")]),
    "animate": (".mp4", lambda i, o: ["animate", str(i), "--target", "self",
                                      "-o", str(o / "a.mp4")]),
    "animate-perf": (".json", lambda i, o: ["animate", str(i), "--target", "self",
                                            "-o", str(o / "a.mp4")]),
    "export": (".json", lambda i, o: ["export", str(i), "-o", str(o / "x.glb")]),
    "view": (".json", lambda i, o: ["view", str(i), "-o", str(o / "site"), "--no-browser"]),
}


@pytest.mark.parametrize("kind", ["missing", "zero-bytes", "wrong-type", "truncated", "folder"])
@pytest.mark.parametrize("command", sorted(READERS))
def test_every_command_refuses_a_bad_input(command, kind, tmp_path, capsys):
    from conftest import one_error_line
    from facemime.cli import main

    suffix, argv = READERS[command]
    inputs, outputs = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    outputs.mkdir()
    source = _bad_input(kind, inputs, suffix)
    code = main(argv(source, outputs))
    err = capsys.readouterr().err
    if command == "view" and "viewer JavaScript" in err:
        pytest.skip("the viewer's bundle is not built here (make viewer)")
    one_error_line(err)
    assert code in (2, 3), err  # 3: a truncated video that decodes to frames without a face
    assert list(outputs.iterdir()) == [], f"{command} left {list(outputs.iterdir())}"


def test_masks_made_in_chunks_are_the_masks_made_at_once(candide):
    """Animation makes a target's masks a chunk of frames at a time (memory flat in the
    video's length): every frame's mask is exactly the one made for all frames at once."""
    from facemime.performance.series import ease_low_confidence
    from facemime.retarget import animate
    from facemime.retarget.target import Target

    performance = ease_low_confidence(animate.demo_performance(candide))
    assert performance.n_frames > animate.MASK_CHUNK  # two chunks, the second part-full
    rng = np.random.default_rng(3)
    sigma = rng.uniform(-0.5, 0.5, candide.n_shape_units)
    g = candide.deform(sigma=sigma)
    target = Target(name="noise.png", image=rng.integers(0, 255, (300, 260, 3), np.uint8),
                    shape_units=sigma, scale=80.0, rotation=np.zeros(3),
                    translation=np.array([130.0, 150.0]),
                    uv=np.column_stack([130 + 80 * g[:, 0], 150 - 80 * g[:, 1]]),
                    rest_alpha=np.zeros(candide.n_action_units))
    whole = animate.target_meshes(performance, candide, target)
    chunks = animate._MaskChunks(performance, candide, target,
                                 animate.driver_motion(performance), True)
    np.testing.assert_array_equal(np.stack([chunks[i] for i in range(len(whole))]), whole)


def test_perf_json_written_row_by_row_is_json_dump_of_the_document(tmp_path, candide):
    """save() streams the frames (memory flat in length); its bytes are exactly
    json.dump's of to_dict(), NaN as null, with depth, gaze, vertices and failed frames."""
    import json

    import factories

    n = 7
    rng = np.random.default_rng(11)
    success = np.array([True, True, False, True, True, False, True])
    fill = lambda shape: np.where(success.reshape(-1, *[1] * (len(shape) - 1)),  # noqa: E731
                                  rng.normal(size=shape), np.nan)
    perf = factories.performance(
        candide, n, units=("AUV0", "AUV11"), success=success, actions=fill((n, 2)),
        rotation=fill((n, 3)), translation=fill((n, 2)), scale=np.where(success, 90.0, np.nan),
        depth_mm=np.where(success, 600.0, np.nan), gaze=fill((n, 2, 2)),
        vertices_2d=fill((n, candide.n_vertices, 2)), confidence=np.linspace(0, 1, n))
    text = perf.save(tmp_path / "p.json").read_text()
    assert text == json.dumps(perf.to_dict(), separators=(",", ":"), allow_nan=False) + "\n"
    assert "NaN" not in text and json.loads(text)["frames"]["scale"][2] is None


def test_pending_files_are_known_until_committed_or_discarded(tmp_path):
    """A temporary file is registered from the moment it exists (signals held while it is
    made), so that a stop signal arriving before the code that would remove it is inside
    its try still leaves nothing: the command line's handler discards what is pending."""
    from facemime.io.files import PendingFile, discard_pending

    kept, dropped, lost = (PendingFile(tmp_path / f"{n}.mp4") for n in ("kept", "dropped",
                                                                          "lost"))
    Path(kept.tmp).write_bytes(b"x")
    kept.commit()
    dropped.discard()
    assert Path(lost.tmp).exists()
    discard_pending()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.mp4"]
    discard_pending()  # idempotent
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.mp4"]
