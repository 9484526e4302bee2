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
    env_tmp = {"TMPDIR": str(scratch)}
    os.environ.update(env_tmp)
    try:
        log = tmp_path / "view.log"
        with open(log, "wb") as sink:
            proc = subprocess.Popen([sys.executable, "-m", "facemime", "view", str(perf),
                                     "--no-browser"], stdout=sink, stderr=sink, env=_env())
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
    finally:
        os.environ.pop("TMPDIR", None)
    if code != 143 and "viewer JavaScript" in log.read_text():
        pytest.skip("the viewer's bundle is not built here (make viewer)")
    assert code == 143, log.read_text()
    assert _last_line(log.read_text()) == "facemime: stopped by SIGTERM"
    assert list(scratch.iterdir()) == []
