"""Batch runs on Ray (``facemime batch --ray``): a local cluster, a joined one, refusals.

A Ray worker killed mid-input is tested beside the local one in ``test_batch.py``. Every
cluster here is on this machine and on loopback only (``--ray auto`` keeps it
there; the joined head is started with ``--node-ip-address 127.0.0.1``), with 2 CPUs.
"""

from __future__ import annotations

import csv
import importlib.util
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import one_error_line, shared_file
from facemime.batch import expand_inputs, parse_steps, run_batch
from facemime.cli import main
from facemime.model.files import resolve_candide, resolve_landmarker

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                                reason="Ray is not installed (pip install 'facemime[ray]')")

#: Ray's switches for a cluster on this machine only, as ``--ray auto`` sets them.
LOOPBACK = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}


def _manifest(outdir: Path) -> dict[str, dict]:
    with open(outdir / "manifest.csv", newline="") as f:
        return {row["name"]: row for row in csv.DictReader(f)}


def _corpus(tmp_path: Path) -> Path:
    work = tmp_path / "in"
    work.mkdir()
    for name in ("bbaf2n", "lbbc2a"):
        (work / f"{name}.mpg").write_bytes(
            shared_file("data", "videos", "grid", f"{name}.mpg").read_bytes())
    (work / "broken.mp4").write_bytes(b"not a video at all")
    (work / "list.txt").write_text("bbaf2n.mpg\nlbbc2a.mpg\nbroken.mp4\nmissing.mp4\n")
    return work


def test_a_local_cluster_runs_the_batch_as_a_local_batch_does(tmp_path, capsys):
    """``--ray auto``: the same statuses, errors and outputs as local workers; the models
    fetched from the object store once on the one node (a damaged copy in its cache
    replaced); then a rerun through the CLI skips what is done."""
    work = _corpus(tmp_path)
    dogs = shared_file("data", "images", "dogs.jpg")
    out = tmp_path / "out"
    steps = parse_steps("track,fit,export:csv")
    landmarker, candide = resolve_landmarker(None), resolve_candide(None)
    cache = tmp_path / "node-cache"
    stale = cache / "by-sha256" / f"{landmarker.sha256}.task"  # a damaged earlier copy
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"half a model")
    report = run_batch(expand_inputs([f"@{work / 'list.txt'}", str(dogs)]), out, steps,
                       jobs=2, model_path=str(candide.path), landmarker=str(landmarker.path),
                       ray="auto", ray_options={"cache": str(cache)})
    rows = _manifest(out)
    assert {n: r["status"] for n, r in rows.items()} == {
        "bbaf2n": "done", "lbbc2a": "done", "broken": "failed", "missing": "failed",
        "dogs": "no face"}
    assert "neither an image nor a video" in rows["broken"]["error"]
    assert "no such file" in rows["missing"]["error"]
    for name in ("bbaf2n", "lbbc2a"):
        assert rows[name]["frames"] == rows[name]["face_frames"] == "75"
        assert rows[name]["attempts"] == "1" and rows[name]["host"] == socket.gethostname()
        assert np.load(out / f"{name}.npz")["landmarks"].shape == (75, 478, 3)
        assert (out / f"{name}.json").is_file() and (out / f"{name}.csv").is_file()
    # one span a task run (the missing file needed none); the models fetched once
    assert len(report.spans) == 4
    assert sum(bool(s["fetched"]) for s in report.spans) == 1
    assert sorted(p.name for p in (cache / "by-sha256").iterdir() if p.name[0] != ".") == \
        sorted([f"{candide.sha256}.wfm", f"{landmarker.sha256}.task"])
    assert stale.read_bytes() == landmarker.path.read_bytes()  # replaced, not trusted
    assert all(s["ended"] >= s["started"] for s in report.spans)
    # a rerun through the CLI: done inputs skipped, the rest tried again
    stamp = (out / "bbaf2n.json").stat().st_mtime_ns
    args = ["batch", f"@{work / 'list.txt'}", str(dogs), "-o", str(out), "--steps",
            "track,fit,export:csv", "--ray", "auto", "--jobs", "2", "-q"]
    assert main(args) == 0, capsys.readouterr().err
    rows = _manifest(out)
    assert rows["bbaf2n"]["status"] == rows["lbbc2a"]["status"] == "skipped"
    assert rows["broken"]["status"] == "failed" and rows["dogs"]["status"] == "no face"
    assert (out / "bbaf2n.json").stat().st_mtime_ns == stamp
    assert capsys.readouterr().out.startswith("5 inputs: 2 failed, 1 no face, 2 skipped")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                return True
        except OSError:
            time.sleep(0.5)
    return False


def test_a_batch_joins_a_running_cluster(tmp_path):
    """``--ray HOST:PORT``: a head started apart (``ray start --head``, 2 CPUs, loopback,
    every port of its own) runs the batch."""
    env = {**os.environ, **LOOPBACK}
    port, *others = (_free_port() for _ in range(5))
    names = ("dashboard-agent-listen", "dashboard-agent-grpc", "runtime-env-agent",
             "metrics-export")
    head = subprocess.Popen(
        [sys.executable, "-m", "ray.scripts.scripts", "start", "--head", f"--port={port}",
         "--node-ip-address=127.0.0.1", "--num-cpus=2", "--include-dashboard=false",
         "--disable-usage-stats", "--block",
         *(f"--{name}-port={p}" for name, p in zip(names, others, strict=True))],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert _listening(port, 60), "the Ray head did not start"
        clips = [shared_file("data", "videos", "grid", f"{n}.mpg") for n in ("bbaf2n",
                                                                            "lbbc2a")]
        out = tmp_path / "out"
        run = subprocess.run([sys.executable, "-m", "facemime", "batch", *map(str, clips),
                              "-o", str(out), "--ray", f"127.0.0.1:{port}", "-q"],
                             env=env, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr
        rows = _manifest(out)
        assert {n: r["status"] for n, r in rows.items()} == {"bbaf2n": "done",
                                                             "lbbc2a": "done"}
        assert all(r["attempts"] == "1" and r["host"] for r in rows.values())
    finally:
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()


def test_a_node_that_cannot_see_the_folders_says_so(tmp_path):
    """A task whose node reads another marker (or none) in the output folder, or cannot
    see its input's folder, fails with its node's name, without running."""
    from facemime.batch.cluster import MARKER, run_input

    out = tmp_path / "out"
    out.mkdir()
    job = {"path": str(tmp_path / "elsewhere" / "a.mp4"), "name": "a", "outdir": str(out),
           "steps": ("track",)}
    row = run_input(job, {}, None, "token")
    assert row["status"] == "failed" and row["host"] == socket.gethostname()
    assert f"the output folder {str(out)!r} is not visible on node" in row["error"]
    (out / MARKER).write_text("token")
    row = run_input(job, {}, None, "token")
    assert f"{job['path']!r} is not visible on node" in row["error"]


@pytest.mark.parametrize("address, message", [
    ("127.0.0.1:{port}", "nothing answers there"),
    ("nowhere", "give 'auto' or a cluster's HOST:PORT"),
])
def test_ray_refusals(address, message, tmp_path, capsys):
    """A cluster that is not there, or an address that is none: one line, exit 2, no
    output folder (Ray itself would wait for ever)."""
    video = shared_file("data", "videos", "grid", "bbaf2n.mpg")
    address = address.format(port=_free_port())
    assert main(["batch", str(video), "-o", str(tmp_path / "o"), "--ray", address]) == 2
    assert message in one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


def test_without_ray_installed(tmp_path, capsys, monkeypatch):
    """Without Ray: one line saying how to install it, exit 2, before any work."""
    video = shared_file("data", "videos", "grid", "bbaf2n.mpg")
    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(["batch", str(video), "-o", str(tmp_path / "o"), "--ray", "auto"]) == 2
    assert "pip install 'facemime[ray]'" in one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()
