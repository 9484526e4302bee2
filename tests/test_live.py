"""Live use (facemime.live, facemime live): packets decoded by receivers on loopback."""

from __future__ import annotations

import dataclasses
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import one_error_line, shared_file
from facemime.channels import ARKIT_NAMES, VRM_PRESETS
from facemime.cli import main
from facemime.live.outputs import parse_address, vmc_names
from facemime.live.protocols import ifm_name, ifm_packet, livelink_packet, vmc_bundle
from facemime.live.source import LiveFrameIn, NewestFrame, StreamStalled
from facemime.tracking.lite import lite_available

# -- the packets, decoded independently -----------------------------------------------


def decode_vmc(data: bytes) -> list[tuple[str, list]]:
    """(address, arguments) of every message of an OSC bundle, by python-osc."""
    from pythonosc.osc_packet import OscPacket

    return [(m.message.address, list(m.message.params)) for m in OscPacket(data).messages]


def osc_types(data: bytes) -> list[str]:
    """Each message's OSC type tags, read from the bundle's bytes."""
    from pythonosc.osc_bundle import OscBundle

    return [m.dgram.split(b",", 1)[1].split(b"\0", 1)[0].decode()
            for m in OscBundle(data)]


def decode_livelink(data: bytes) -> dict:
    """A Live Link Face packet, read as Unreal's receivers read version 6 (big-endian)."""
    at = 0

    def take(fmt):
        nonlocal at
        values = struct.unpack_from(fmt, data, at)
        at += struct.calcsize(fmt)
        return values

    (version,) = take(">B")
    strings = []
    for _ in range(2):
        (length,) = take(">I")
        strings.append(data[at:at + length].decode())
        at += length
    frame, subframe, fps, denominator = take(">IfII")
    (count,) = take(">B")
    values = take(f">{count}f")
    assert at == len(data)
    return {"version": version, "device": strings[0], "subject": strings[1], "frame": frame,
            "subframe": subframe, "fps": fps, "denominator": denominator, "count": count,
            "values": np.array(values)}


def decode_ifm(data: bytes) -> tuple[dict, dict]:
    """iFacialMocap's text: the channels (0-100) and the angle groups."""
    text = data.decode("ascii")
    weights, angles = {}, {}
    for part in filter(None, text.split("|")):
        if "#" in part:
            name, values = part.lstrip("=").split("#")
            angles[name] = [float(v) for v in values.split(",")]
        else:
            name, value = part.rsplit("-", 1)
            weights[name] = int(value)
    return weights, angles


def test_vmc_bundle_decodes_in_python_osc():
    values = np.linspace(0, 1, 52)
    data = vmc_bundle(ARKIT_NAMES, values, np.array([20.0, -10.0, 5.0]), 1.25)
    messages = decode_vmc(data)
    addresses = [a for a, _ in messages]
    assert addresses[:3] == ["/VMC/Ext/OK", "/VMC/Ext/T", "/VMC/Ext/Bone/Pos"]
    assert addresses[3:-1] == ["/VMC/Ext/Blend/Val"] * 52
    assert addresses[-1] == "/VMC/Ext/Blend/Apply"
    assert messages[0][1] == [1] and messages[1][1][0] == pytest.approx(1.25)
    name, *pose = messages[2][1]
    assert name == "Head" and len(pose) == 7 and pose[:3] == [0.0, 0.0, 0.0]
    assert np.linalg.norm(pose[3:]) == pytest.approx(1, abs=1e-6)
    assert [m[1][0] for m in messages[3:-1]] == list(ARKIT_NAMES)
    np.testing.assert_allclose([m[1][1] for m in messages[3:-1]], values, atol=1e-6)
    types = osc_types(data)
    assert types[:3] == ["i", "f", "sfffffff"] and set(types[3:-1]) == {"sf"}
    assert types[-1] == ""


def test_vmc_head_is_in_unitys_axes():
    """A turn to the subject's left (facemime yaw > 0, about +y in right-handed glTF axes)
    is about -y in Unity's mirrored axes: the quaternion's y flips; a nod's x stays."""
    [*_, (_, turn)] = [m for m in decode_vmc(vmc_bundle((), np.zeros(0), np.array(
        [30.0, 0, 0]), 0.0)) if m[0] == "/VMC/Ext/Bone/Pos"]
    assert turn[0] == "Head"
    assert turn[5] == pytest.approx(-np.sin(np.radians(15)), abs=1e-6)  # y of x, y, z, w
    [(_, nod)] = [m for m in decode_vmc(vmc_bundle((), np.zeros(0), np.array(
        [0, 20.0, 0]), 0.0)) if m[0] == "/VMC/Ext/Bone/Pos"]
    assert abs(nod[4]) == pytest.approx(np.sin(np.radians(10)), abs=1e-6)
    assert nod[5] == pytest.approx(0, abs=1e-9)


def test_livelink_packet_reads_as_version_6():
    values = np.arange(61) / 100.0
    got = decode_livelink(livelink_packet(values, frame=123, subframe=0.25, fps=30))
    assert (got["version"], got["count"], got["fps"], got["denominator"]) == (6, 61, 30, 1)
    assert (got["frame"], got["subframe"]) == (123, 0.25)
    assert got["subject"] == "facemime" and got["device"] == "facemime"
    np.testing.assert_allclose(got["values"], values, atol=1e-7)


def test_ifm_names_values_and_angles():
    values = np.zeros(52)
    values[ARKIT_NAMES.index("eyeBlinkLeft")] = 0.756
    values[ARKIT_NAMES.index("mouthLeft")] = 0.3
    gaze = np.array([[5.0, -2.0], [6.0, -3.0]])
    weights, angles = decode_ifm(ifm_packet(values, np.array([10.0, -4.0, 2.0]), gaze))
    assert len(weights) == 52 and weights["eyeBlink_L"] == 76 and weights["eyeBlink_R"] == 0
    assert weights["mouthLeft"] == 30 and "jawLeft" in weights and "mouthSmile_R" in weights
    assert angles["head"] == [-4.0, 10.0, 2.0, 0, 0, 0]
    assert angles["leftEye"] == [-2.0, 5.0, 0] and angles["rightEye"] == [-3.0, 6.0, 0]
    assert ifm_name("browInnerUp") == "browInnerUp" and ifm_name("jawRight") == "jawRight"


def test_addresses_and_names():
    assert parse_address("127.0.0.1:4000", "vmc") == ("127.0.0.1", 4000)
    assert parse_address(":4000", "vmc") == ("127.0.0.1", 4000)
    assert parse_address("example.org", "livelink") == ("example.org", 11111)
    from facemime.errors import UsageError

    with pytest.raises(UsageError, match="1-65535"):
        parse_address("127.0.0.1:70000", "ifm")
    assert vmc_names("arkit") == ARKIT_NAMES
    assert len(vmc_names("vrm")) == len(VRM_PRESETS) and "Blink_L" in vmc_names("vrm")


# -- the newest frame ----------------------------------------------------------------
def _frame(i: int) -> LiveFrameIn:
    return LiveFrameIn(i, i / 30, np.zeros((2, 2, 3), np.uint8), time.perf_counter())


def test_only_the_newest_frame_is_taken():
    slot = NewestFrame()
    for i in range(5):
        slot.put(_frame(i))
    assert slot.take(1.0).index == 4 and slot.dropped == 4
    with pytest.raises(StreamStalled, match="stalled"):
        slot.take(0.05)
    slot.close()
    assert slot.take(1.0) is None


def test_every_frame_waits_for_the_consumer():
    slot = NewestFrame()
    taken = []

    def consume():
        for _ in range(5):
            taken.append(slot.take(2.0).index)
            time.sleep(0.01)

    worker = threading.Thread(target=consume)
    worker.start()
    for i in range(5):
        slot.put(_frame(i), wait=True)
    worker.join(5)
    assert taken == [0, 1, 2, 3, 4] and slot.dropped == 0


# -- the command, with receivers on loopback -------------------------------------------
class Receiver:
    """A UDP socket on 127.0.0.1, port 0, collecting datagrams on a thread."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.packets: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.packets.append(self.sock.recvfrom(65536)[0])
            except TimeoutError:
                continue
            except OSError:
                return

    def close(self) -> None:
        time.sleep(0.2)
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


@pytest.fixture(scope="module")
def wink_video(tmp_path_factory, candide, landmarker_path):
    """audrey.jpg at rest for 3 s, then winking her own left eye for 1.5 s, 10 fps."""
    from facemime.render.compose import ViewSettings, front_view
    from facemime.retarget.target import Target
    from media import target_meshes, write_video

    target = Target.from_photo(shared_file("data", "images", "audrey.jpg"), candide,
                               landmarker=landmarker_path)
    rest, wink = target_meshes(target, candide, "FAP19", 0.12)
    tri = candide.oriented_triangles()
    images = [front_view(target, g, tri, ViewSettings(size=320, renderer="cpu"), rest=rest)
              for g in (rest, wink)]
    return write_video(tmp_path_factory.mktemp("wink") / "wink.mp4",
                       [images[0]] * 30 + [images[1]] * 15, fps=10)


def test_a_left_wink_arrives_on_the_left_in_every_protocol(wink_video, tmp_path, capsys):
    """Calibrated on the first second, then every protocol's receiver sees the left
    blink far above the right one in the last frames; VMC with VRM names too."""
    receivers = {k: Receiver() for k in ("vmc", "vrm", "livelink", "ifm")}
    try:
        code = main(["live", "--input", str(wink_video), "--calibrate", "1",
                     "--vmc", f"127.0.0.1:{receivers['vmc'].port}",
                     "--livelink", f"127.0.0.1:{receivers['livelink'].port}",
                     "--ifm", f"127.0.0.1:{receivers['ifm'].port}", "-q",
                     "--record", str(tmp_path / "live.json")])
        assert code == 0, capsys.readouterr().err
        vrm_code = main(["live", "--input", str(wink_video), "--calibrate", "1", "-q",
                         "--vmc", f"127.0.0.1:{receivers['vrm'].port}", "--vmc-names", "vrm",
                         "--tracker", "mediapipe", "--record", str(tmp_path / "mp.json")])
        assert vrm_code == 0
    finally:
        for r in receivers.values():
            r.close()
    out = capsys.readouterr().out
    assert "frames sent" in out and "0 of 45 decoded frames dropped" in out
    assert ("tracked by LiteRT (faces acquired by MediaPipe: 1)" in out) == lite_available()
    counts = {k: len(r.packets) for k, r in receivers.items()}
    assert counts["vmc"] == counts["livelink"] == counts["ifm"] >= 30, counts
    # VMC, ARKit names
    last = [dict(m[1] for m in decode_vmc(p) if m[0] == "/VMC/Ext/Blend/Val")
            for p in receivers["vmc"].packets[-5:]]
    for frame in last:
        assert frame["eyeBlinkLeft"] > 0.3 and frame["eyeBlinkRight"] < 0.5 * frame[
            "eyeBlinkLeft"], frame
    early = dict(m[1] for m in decode_vmc(receivers["vmc"].packets[0])
                 if m[0] == "/VMC/Ext/Blend/Val")
    assert early["eyeBlinkLeft"] < 0.1
    # VMC, VRM's names
    vrm = dict(m[1] for m in decode_vmc(receivers["vrm"].packets[-1])
               if m[0] == "/VMC/Ext/Blend/Val")
    assert set(vrm) == set(vmc_names("vrm")) and vrm["Blink_L"] > vrm["Blink_R"] + 0.2
    # Live Link: Apple's order, eyeBlinkLeft at 0 and eyeBlinkRight at 7
    for packet in receivers["livelink"].packets[-5:]:
        values = decode_livelink(packet)["values"]
        assert values[0] > 0.3 and values[7] < 0.5 * values[0]
    # iFacialMocap
    for packet in receivers["ifm"].packets[-5:]:
        weights, _ = decode_ifm(packet)
        assert weights["eyeBlink_L"] > 30 and weights["eyeBlink_R"] < weights["eyeBlink_L"] / 2
    # the recording: a performance every command takes
    from facemime.channels import arkit_channels
    from facemime.performance import Performance

    p = Performance.load(tmp_path / "live.json")
    assert p.method == "pose" and p.n_frames == counts["vmc"]
    assert p.neutral_frame_chosen == "from:first 1 s"
    assert arkit_channels(p, "fit").channel("eyeBlinkLeft")[-3:].min() > 0.2
    # tracked by LiteRT where it is installed: then without MediaPipe's scores
    assert (p.blendshapes is None) == lite_available()
    # MediaPipe's landmarker on every frame keeps them
    p = Performance.load(tmp_path / "mp.json")
    assert arkit_channels(p, "mediapipe").channel("eyeBlinkLeft")[-3:].min() > 0.2


@pytest.mark.parametrize("tracker", ["mediapipe", "litert"])
def test_real_time_recording_matches_an_offline_causal_fit(tmp_path, candide, shared_track,
                                                          capsys, tracker):
    """default.wmv played in real time, calibrated from its own offline fit: at least 90%
    of the frames sent (15 fps is within reach; a loaded machine drops some), and the
    recorded units match an offline fit, with causal smoothing, of the frames the loop
    took (where it dropped some, as closely as LiteRT's below: MediaPipe's landmarks of
    the frames after a dropped one differ; measured on a loaded machine with 9 and 14 of
    288 dropped, each unit's correlation 0.995 or more, its median difference at most
    0.4% of its range, where the largest unit's 95th percentile difference reached 0.008
    and the no-drop bounds below fail).

    Tracked by MediaPipe, the same landmarks: observed, the largest unit's median
    difference 2.6e-5 and 95th percentile 1.2e-4 (the FAP units range over 0.01-0.05,
    the AUVs 0.1-1), the rotation's median 0.003 degrees. Tracked by LiteRT between
    MediaPipe's acquisitions, landmarks within about 1% of the eye distance of
    MediaPipe's (which smooths its own): observed, each unit's correlation with the
    offline fit's 0.97 or more, its median difference at most 3.2% of its range
    (FAP54), the rotation's median 0.10 degrees."""
    from facemime.fitting import FitOptions, fit
    from facemime.performance import Performance

    if tracker == "litert" and not lite_available():
        pytest.skip("ai-edge-litert is not installed (pip install 'facemime[live]')")
    track = shared_track("default.wmv")
    offline = fit(track, candide)
    offline.save(tmp_path / "offline.json")
    causal = fit(track, candide, FitOptions(smoothing="causal",
                                            neutral=tmp_path / "offline.json"))
    code = main(["live", "--input", str(shared_file("data", "videos", "default.wmv")),
                 "--realtime", "--neutral-from", str(tmp_path / "offline.json"), "-q",
                 "--tracker", tracker, "--record", str(tmp_path / "live.json")])
    assert code == 0, capsys.readouterr().err
    live = Performance.load(tmp_path / "live.json")
    assert live.n_frames >= 0.9 * track.n_frames
    index = np.searchsorted(causal.time, live.time)
    assert np.allclose(causal.time[index], live.time, atol=1e-6)
    if tracker == "mediapipe" and live.n_frames < track.n_frames:
        # Frames dropped on a loaded machine: the causal filter saw only the frames the
        # loop took, so the offline fit to compare with is that of those frames.
        seen = dataclasses.replace(track, **{name: getattr(track, name)[index] for name in (
            "landmarks", "success", "blendshapes", "transform", "time")})
        causal = fit(seen, candide, FitOptions(smoothing="causal",
                                                neutral=tmp_path / "offline.json"))
        index = np.arange(live.n_frames)
    ok = live.success & causal.success[index]
    # the live loop's One-Euro starts with its first frame: let it settle a second
    ok &= live.time > live.time[0] + 1.0
    got, want = live.actions[ok], causal.actions[index][ok]
    diff = np.abs(got - want)
    rot = np.abs(live.rotation[ok] - causal.rotation[index][ok])
    if tracker == "litert" or live.n_frames < track.n_frames:
        # LiteRT's landmarks, or MediaPipe's of fewer frames (it follows the face from
        # frame to frame, so frames dropped change the landmarks of those after them)
        span = np.ptp(causal.actions[causal.success], axis=0)
        moving = span > 0
        r = [np.corrcoef(got[:, k], want[:, k])[0, 1] for k in np.flatnonzero(moving)]
        assert min(r) > 0.93, dict(zip(np.array(live.action_unit_ids)[moving], r,
                                       strict=True))
        assert (np.median(diff, axis=0)[moving] / span[moving]).max() < 0.06
        assert np.median(rot) < 0.3
        return
    assert np.median(diff, axis=0).max() < 2e-4, np.median(diff, axis=0)
    assert np.percentile(diff, 95, axis=0).max() < 5e-4, np.percentile(diff, 95, 0)
    assert np.median(rot) < 0.05


def test_unreachable_destinations_warn_and_go_on(tmp_path, capsys):
    """A port nobody listens on and a host that does not resolve: a warning each, once;
    the loop goes on and the recording is complete."""
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    video = shared_file("data", "videos", "grid", "bbaf2n.mpg")
    code = main(["live", "--input", str(video), "--calibrate", "1", "-q",
                 "--vmc", f"127.0.0.1:{port}", "--ifm", "no-such-host.invalid:49983",
                 "--record", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert code == 0, err
    assert err.count("iFacialMocap to no-such-host.invalid") == 1, err
    from facemime.performance import Performance

    assert Performance.load(tmp_path / "r.json").n_frames >= 45


@pytest.mark.parametrize("args, message", [
    (["--input", "x.mp4"], "name an output"),
    (["--camera", "0", "--realtime", "--record", "r.json"], "--realtime plays a file"),
    (["--input", "nothere.mp4", "--record", "r.json"], "no such video"),
    (["--input", "x.mp4", "--vmc", "h:99999"], "1-65535"),
    (["--input", "x.mp4", "--vmc", "--calibrate", "0"], "--calibrate must be > 0"),
    (["--input", "x.mp4", "--vmc", "--tracker", "litert", "--channels", "blend"],
     "--tracker mediapipe"),
])
def test_refusals(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["live", *args]) == 2
    assert message in one_error_line(capsys.readouterr().err)


def test_ctrl_c_keeps_the_recording(tmp_path):
    """SIGINT mid-run: exit 130 and a complete recording of what was sent."""
    from facemime.performance import Performance

    video = shared_file("data", "videos", "default.wmv")
    out = tmp_path / "r.json"
    proc = subprocess.Popen([sys.executable, "-m", "facemime", "live", "--input", str(video),
                             "--realtime", "--calibrate", "1", "--record", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
            if time.monotonic() > deadline - 52:  # about 8 s in: calibrated and sending
                break
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "recorded ->" in err
    p = Performance.load(out)
    assert 10 <= p.n_frames < 288
    assert not list(Path(tmp_path).glob(".*part*"))


def test_a_stalled_stream_stops_with_the_recording_kept(tmp_path, capsys):
    """A pipe that delivers two seconds of video and then nothing (its writer still
    there): after --timeout the session stops with one clear line (exit 2), and what was
    sent is recorded."""
    import io
    import os

    import av

    from facemime.performance import Performance

    clip = shared_file("data", "videos", "grid", "bbaf2n.mpg")
    stream = io.BytesIO()
    with av.open(str(clip)) as src, av.open(stream, "w", format="mpegts") as dst:
        out = dst.add_stream("mpeg2video", rate=25)
        out.width, out.height, out.pix_fmt = 360, 288, "yuv420p"
        for frame in src.decode(video=0):
            for packet in out.encode(frame):
                dst.mux(packet)
        for packet in out.encode():
            dst.mux(packet)
    data = stream.getvalue()
    fifo = tmp_path / "camera.ts"
    os.mkfifo(fifo)
    done = threading.Event()

    def write() -> None:
        with open(fifo, "wb") as f:
            f.write(data[: len(data) * 2 // 3])  # about two seconds of the three
            f.flush()
            done.wait(30)  # open but silent: a stalled camera

    writer = threading.Thread(target=write, daemon=True)
    writer.start()
    try:
        code = main(["live", "--input", str(fifo), "--calibrate", "0.5", "--timeout", "2",
                     "-q", "--record", str(tmp_path / "r.json")])
    finally:
        done.set()
        writer.join(5)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert lines[-1] == "facemime: error: no frame for 2 s: the source stalled", err
    assert len(lines) == 2 and "recorded ->" in lines[0], err
    assert Performance.load(tmp_path / "r.json").n_frames >= 20


# -- the preview page ------------------------------------------------------------------
from test_viewer import require_viewer  # noqa: E402


def _preview_page(browser, args, tmp_path):
    """Start ``facemime live ... --preview 0 --no-browser``; its page once frames come."""
    proc = subprocess.Popen([sys.executable, "-m", "facemime", "live", *args, "--preview",
                             "--no-browser"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    url = None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and url is None:
        line = proc.stderr.readline()
        if not line:
            break
        if "preview at " in line:
            url = line.split("preview at ", 1)[1].strip()
    assert url, proc.stderr.read()
    page = browser.new_page()
    page.goto(url)
    page.wait_for_function("window.facemimePreview && facemimePreview.state().images > 15",
                           timeout=60_000)
    return proc, page


def _shot(page, selector):
    from io import BytesIO

    from PIL import Image

    return np.asarray(Image.open(BytesIO(page.locator(selector).screenshot())).convert("RGB"))


@pytest.mark.parametrize("with_rig", [False, True], ids=["mask", "rig"])
def test_preview_shows_camera_mesh_and_the_face(browser, with_rig, tmp_path, candide,
                                                shared_track):
    """The page gets frames over its WebSocket: the camera with the fitted mesh drawn
    over it (green lines on the face), the face animated by the frame's morph weights (the
    mask's split targets, or the rig's ARKit-named ones), no error."""
    from facemime.fitting import fit

    require_viewer()
    offline = fit(shared_track("default.wmv"), candide).save(tmp_path / "offline.json")
    args = ["--input", str(shared_file("data", "videos", "default.wmv")), "--realtime",
            "--neutral-from", str(offline), "--duration", "12", "-q"]
    if with_rig:
        from rigs import arkit_head

        args += ["--rig", str(arkit_head(tmp_path / "head.glb"))]
    proc, page = _preview_page(browser, args, tmp_path)
    try:
        state = page.evaluate("facemimePreview.state()")
        assert page.evaluate("facemimePreview.errors") == []
        assert state["ready"] and state["frames"] > 15 and state["meshes"] >= 1
        last = state["last"]
        assert last["found"] and len(last["channels"]) == 52 and len(last["mesh"]) == 113
        page.wait_for_timeout(300)
        state = page.evaluate("facemimePreview.state()")
        morph, influences = state["last"]["morph"], state["influences"][0]
        shared = [n for n in morph if n in influences]
        assert len(shared) >= (52 if with_rig else 20)
        np.testing.assert_allclose([influences[n] for n in shared],
                                   [morph[n] for n in shared], atol=1e-3)
        if with_rig:
            channels = dict(zip(ARKIT_NAMES, state["last"]["channels"], strict=True))
            assert morph["jawOpen"] == pytest.approx(channels["jawOpen"], abs=1e-3)
        camera = _shot(page, "#camera").astype(int)
        green = (camera[..., 1] > 150) & (camera[..., 1] > camera[..., 0] + 60)
        assert 0.002 < green.mean() < 0.3, green.mean()  # the mesh's lines
        assert camera.std() > 20  # the camera frame itself
        face = _shot(page, "#face").astype(int)
        assert (np.abs(face - [0x20, 0x24, 0x2A]).sum(axis=2) > 30).mean() > 0.02
    finally:
        page.close()
        proc.wait(timeout=60)
    assert proc.returncode == 0


def test_the_tracker_is_up_before_the_source_decodes(wink_video, tmp_path, monkeypatch):
    """MediaPipe takes a few tenths of a second to load: ``live`` loads it before it
    opens the source, whose frames would otherwise be decoded meanwhile and dropped (an
    8 s real-time run of the OpenFace clip dropped 16 and 20 of its first frames so,
    none since)."""
    import facemime.live.source as source_module
    import facemime.tracking.tracker as tracker_module

    made: list[str] = []
    real_source, real_landmarker = source_module.LiveSource, tracker_module.Landmarker

    class Source(real_source):
        def __init__(self, *args, **kwargs):
            made.append("source")
            super().__init__(*args, **kwargs)

    class Tracker(real_landmarker):
        def __init__(self, *args, **kwargs):
            made.append("landmarker")
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(source_module, "LiveSource", Source)
    monkeypatch.setattr(tracker_module, "Landmarker", Tracker)
    if lite_available():  # LiteRT's model too
        import facemime.tracking.lite as lite_module

        class Lite(lite_module.LiteTracker):
            def __init__(self, *args, **kwargs):
                made.append("litert")
                super().__init__(*args, **kwargs)

        monkeypatch.setattr(lite_module, "LiteTracker", Lite)
    assert main(["live", "--input", str(wink_video), "--calibrate", "1", "-q",
                 "--record", str(tmp_path / "live.json")]) == 0
    first = ["landmarker", "litert", "source"] if lite_available() else ["landmarker", "source"]
    assert made[:len(first)] == first, made


def test_frames_in_a_second():
    from facemime.live.session import frames_in

    assert frames_in([]) == 0.0 and frames_in([(1.0, 5)]) == 0.0
    assert frames_in([(10.0, 100), (10.5, 115), (11.0, 130)]) == pytest.approx(30.0)


def test_the_status_line_counts_frames_in_and_out(wink_video, tmp_path, capsys):
    """Not a terminal: the status line is written every 5 s, the first at once; it says
    the frames decoded and sent a second, the latency, the drops and the face."""
    photo = shared_file("data", "images", "audrey.jpg")  # the video's face, at rest
    assert main(["live", "--input", str(wink_video), "--neutral-from", str(photo),
                 "--record", str(tmp_path / "r.json")]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("live:")]
    assert lines, "no status line"
    assert re.fullmatch(r"live: \d+ fps in, \d+ fps out, latency \d+ ms \(p95 \d+\), "
                        r"\d+ dropped, face (found|lost)", lines[0]), lines[0]
