"""The web viewer in a real browser: Debian's headless Chromium, driven by Playwright."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import ROOT, one_error_line, shared_file
from facemime.cli import main
from facemime.errors import UsageError
from facemime.viewer import ViewServer, browser_playable, build_view, serve
from test_export import UNITS, make_performance, make_target

N = 40
FPS = 25.0


def require_viewer() -> None:
    from facemime.viewer import ViewerNotBuiltError, viewer_script

    try:
        viewer_script()
    except ViewerNotBuiltError as exc:
        pytest.skip(str(exc))


def unit_values(state: dict, glb: Path) -> np.ndarray:
    """(J,) the signed unit weights the page's mesh shows: its morph influences (two a
    unit, split and scaled) merged with the scales that ``glb`` records."""
    import pygltflib

    from facemime.export.gltf import merge_weights

    records = pygltflib.GLTF2().load(str(glb)).meshes[0].extras["facemime"]["morph_targets"]
    influences = np.array(state["weights"])
    assert influences.min() >= 0 and len(influences) == len(records)
    return merge_weights(influences[None], [r["scale"] for r in records[::2]])[0]


def grey_of(i: int) -> int:
    """The grey level of frame ``i`` of the test video: it says which frame is shown."""
    return round(20 + 215 * i / (N - 1))


@pytest.fixture(scope="module")
def driver_video(tmp_path_factory) -> Path:
    """A 40-frame video (MPEG-4 part 2 in AVI, not browser-playable) whose grey is its frame."""
    import av

    path = tmp_path_factory.mktemp("driver") / "driver.avi"
    with av.open(str(path), "w") as container:
        stream = container.add_stream("mpeg4", rate=int(FPS))
        stream.width, stream.height, stream.pix_fmt = 160, 120, "yuv420p"
        stream.options = {"qscale": "2"}
        for i in range(N):
            image = np.full((120, 160, 3), grey_of(i), np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


@pytest.fixture(scope="module")
def performance(candide):
    return make_performance(candide, n=N, fps=FPS)


@pytest.fixture(scope="module")
def view_folder(candide, performance, driver_video, tmp_path_factory) -> Path:
    require_viewer()
    folder = tmp_path_factory.mktemp("view") / "view"
    return build_view(folder, performance, candide, target=make_target(candide),
                      driver=driver_video)


class Page:
    """A loaded viewer page and everything it logged."""

    def __init__(self, context, url: str):
        self.page = context.new_page()
        self.console: list[tuple[str, str]] = []
        self.page.on("console", lambda m: self.console.append((m.type, m.text)))
        self.page.on("pageerror", lambda e: self.console.append(("pageerror", str(e))))
        self.page.goto(url)
        self.page.wait_for_function("document.body.dataset.ready", timeout=60_000)

    def errors(self) -> list[tuple[str, str]]:
        return [m for m in self.console if m[0] in ("error", "pageerror")]

    def state(self) -> dict:
        return self.page.evaluate("facemimeViewer.state()")

    def settle(self) -> None:
        """Wait until the video has the seeked frame and the page has drawn it."""
        self.page.wait_for_function(
            "(() => { const v = document.getElementById('video');"
            " return !v.seeking && v.readyState >= 2; })()", timeout=20_000)
        self.page.evaluate("new Promise(r => requestAnimationFrame(() => "
                           "requestAnimationFrame(r)))")

    def scrub_to(self, t: float) -> None:
        """Move the scrub bar as a user does: set its value, fire 'input'."""
        self.page.evaluate("(t) => { const s = document.getElementById('scrub');"
                           " s.value = t; s.dispatchEvent(new Event('input')); }", t)
        self.settle()

    def shot(self, selector: str) -> np.ndarray:
        from io import BytesIO

        from PIL import Image

        png = self.page.locator(selector).screenshot()
        return np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(np.int16)

    def close(self) -> None:
        self.page.close()


@pytest.fixture
def page(browser, view_folder):
    with serve(view_folder) as server:
        p = Page(browser, server.url)
        yield p
        p.close()


BACKGROUND = np.array([0x20, 0x24, 0x2A])


def face_pixels(image: np.ndarray) -> np.ndarray:
    """Pixels of the 3D view that are not the scene's background."""
    return np.abs(image - BACKGROUND).sum(axis=2) > 30


def test_a_targets_relative_view_plots_what_its_face_plays(candide, performance, tmp_path):
    """`view --target --relative`: data.json's curves are the units the face.glb keys
    (the performance's, then the contacts' own), with the weights animate draws."""
    import json

    import pygltflib

    from facemime.retarget.animate import target_actions

    require_viewer()
    face = make_target(candide)
    folder = build_view(tmp_path / "view", performance, candide, target=face, relative=True)
    data = json.loads((folder / "data.json").read_text())
    keyed = pygltflib.GLTF2().load(str(folder / "face.glb")).meshes[0].extras["facemime"]
    ids = [u["id"] for u in data["units"]]
    assert ids == keyed["action_units"] and ids[:len(UNITS)] == list(UNITS)
    assert len(ids) > len(UNITS)  # the lids', lips' and corners' corrections
    expected_ids, alpha = target_actions(performance, candide, face)
    assert tuple(ids) == expected_ids
    np.testing.assert_allclose(data["weights"], alpha, atol=1e-5)


def test_page_loads_and_shows_the_face(page, tmp_path):
    """No console errors, no error box, and the canvas shows a face, not an empty scene."""
    assert page.errors() == [], page.console
    assert page.page.locator("#errors").is_hidden()
    image = page.shot("#face")
    face = face_pixels(image)
    h, w = face.shape
    assert 0.08 < face.mean() < 0.8, f"face covers {face.mean():.1%} of the view"
    ys, xs = np.nonzero(face)
    assert abs(xs.mean() - w / 2) < 0.1 * w and abs(ys.mean() - h / 2) < 0.15 * h
    # Textured: the face has the photo's many colours, not one flat shade.
    assert image[face].std(axis=0).mean() > 20
    state = page.state()
    assert [n.split()[0] for n in state["targetNames"][:3]] == ["AUV0+", "AUV0-", "AUV11+"]
    assert page.page.locator("#legend .unit").count() == 6


def test_two_times_differ_in_the_face(page, performance, tmp_path):
    """Screenshots at two frames with different expressions differ where the face is."""
    jaw = performance.action("AUV11")
    lo, hi = int(np.nanargmin(jaw)), int(np.nanargmax(jaw))
    page.scrub_to(float(performance.time[lo]))
    first = page.shot("#face")
    page.scrub_to(float(performance.time[hi]))
    second = page.shot("#face")
    region = face_pixels(first) | face_pixels(second)
    changed = np.abs(first - second).sum(axis=2) > 40
    assert changed[region].mean() > 0.01, f"only {changed[region].mean():.2%} changed"
    assert changed[~region].mean() < 0.01  # the background stays
    from PIL import Image

    for name, image in (("low", first), ("high", second)):
        Image.fromarray(image.astype(np.uint8)).save(tmp_path / f"face_{name}.png")


@pytest.mark.parametrize("frames", [(5, 30, 17)])
def test_scrubbing_moves_video_and_mesh_together(page, performance, view_folder, frames):
    """The scrub bar sets the video's frame and the mesh's weights to the same frame."""
    for i in frames:
        page.scrub_to(float(performance.time[i]))
        state = page.state()
        assert state["frame"] == i
        assert state["videoTime"] == pytest.approx(performance.time[i], abs=1e-3)
        assert_allclose(unit_values(state, view_folder / "face.glb"), performance.actions[i],
                        atol=1e-5)
        grey = page.shot("#video")[40:-40, 60:-60].mean()
        assert abs(grey - grey_of(i)) < 3.5, f"video shows grey {grey:.1f}, frame {i} is " \
                                             f"{grey_of(i)}"


def test_frame_stepping_and_play(page, performance, view_folder):
    """The step buttons move one frame; play moves time on, pause stops it."""
    page.scrub_to(float(performance.time[20]))
    page.page.click("#next")
    page.settle()
    assert page.state()["frame"] == 21
    assert_allclose(unit_values(page.state(), view_folder / "face.glb"),
                    performance.actions[21], atol=1e-5)
    page.page.click("#prev")
    page.page.click("#prev")
    page.settle()
    assert page.state()["frame"] == 19
    page.page.click("#play")
    page.page.wait_for_function("facemimeViewer.state().frame >= 24", timeout=20_000)
    page.page.click("#play")
    # The click is handled by the page's event loop: on a loaded machine, a moment later.
    page.page.wait_for_function("!facemimeViewer.state().playing", timeout=5_000)
    stopped = page.state()
    assert not stopped["playing"]
    time.sleep(0.3)
    assert page.state()["time"] == stopped["time"]
    assert page.errors() == [], page.console


def test_bad_files_are_reported_on_the_page(browser, view_folder, tmp_path):
    """A damaged face.glb and a data.json of another format: said on the page."""
    broken = tmp_path / "broken"
    shutil.copytree(view_folder, broken)
    (broken / "face.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with serve(broken) as server:
        p = Page(browser, server.url)
        assert p.page.evaluate("document.body.dataset.ready") == "error"
        text = p.page.inner_text("#errors")
        assert "face.glb is not a valid glTF file" in text
        p.close()
    (broken / "data.json").write_text(json.dumps({"format": "something/9"}))
    with serve(broken) as server:
        p = Page(browser, server.url)
        assert "data.json is not a facemime view" in p.page.inner_text("#errors")
        p.close()


# -- the folder and the server, without a browser -----------------------------------------
def test_driver_is_transcoded_for_browsers(view_folder, driver_video):
    """An AVI driver becomes H.264 / yuv420p MP4 with every frame."""
    import av

    assert not browser_playable(driver_video)
    assert browser_playable(view_folder / "driver.mp4")
    with av.open(str(view_folder / "driver.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == N
    assert sorted(p.name for p in view_folder.iterdir()) == [
        ".facemime-view", "data.json", "driver.mp4", "face.glb", "index.html", "viewer.js",
        "viewer.js.LEGAL.txt"]
    assert "three" not in (view_folder / "index.html").read_text().lower().replace(
        "three.js", "")  # nothing fetched from elsewhere: the page names no CDN
    assert "http" not in (view_folder / "index.html").read_text()


def test_server_serves_byte_ranges(view_folder):
    """Browsers seek in videos with Range requests: 206 with the asked bytes."""
    data = (view_folder / "driver.mp4").read_bytes()
    with serve(view_folder) as server:
        request = urllib.request.Request(server.url + "driver.mp4",
                                         headers={"Range": "bytes=100-199"})
        with urllib.request.urlopen(request, timeout=10) as r:
            assert r.status == 206
            assert r.headers["Content-Range"] == f"bytes 100-199/{len(data)}"
            assert r.read() == data[100:200]
        with urllib.request.urlopen(server.url + "index.html", timeout=10) as r:
            assert r.status == 200 and b"viewer.js" in r.read()
        assert server.url.startswith("http://127.0.0.1:")


def test_port_in_use_is_a_usage_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(UsageError, match=f"port {port} on 127.0.0.1 is in use"):
            ViewServer(None, port=port)


def test_cli_view_refuses_bad_input(performance, tmp_path, capsys):
    """Port in use, wrong PERF.json, missing photo or video: one line, nothing built."""
    require_viewer()
    perf = tmp_path / "perf.json"
    performance.save(perf)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "facemime.performance/0"}))
    out = tmp_path / "view"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = str(s.getsockname()[1])
        cases = [
            ([str(perf), "--port", port], "is in use"),
            ([str(bad)], "expected 'facemime.performance/1'"),
            ([str(perf), "--target", str(tmp_path / "nobody.jpg")], "does not exist"),
            ([str(perf), "--driver", str(tmp_path / "none.mp4")], "does not exist"),
        ]
        for args, expected in cases:
            assert main(["view", *args, "--no-browser", "-o", str(out)]) == 2
            assert expected in one_error_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json", "perf.json"]


def default_sigint() -> None:
    """In the child: SIGINT as a terminal gives it, even if this run was started in the
    background of a shell (which ignores SIGINT, and the child would inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_cli_view_serves_until_interrupted(performance, driver_video, tmp_path):
    """view --no-browser: prints the URL, serves the folder, stops cleanly on Ctrl-C."""
    require_viewer()
    perf = tmp_path / "perf.json"
    performance.save(perf)
    out = tmp_path / "view"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "facemime", "view", str(perf), "--driver", str(driver_video),
         "-o", str(out), "--no-browser", "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env,
        preexec_fn=default_sigint)
    try:
        line = proc.stdout.readline()
        assert "serving at http://127.0.0.1:" in line, (line, proc.stderr.read())
        url = line.split("serving at ")[1].split()[0]
        with urllib.request.urlopen(url + "data.json", timeout=10) as r:
            data = json.load(r)
        assert data["format"] == "facemime.view/1" and data["video"] == "driver.mp4"
        assert len(data["time"]) == N
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (out / "face.glb").is_file()  # -o DIR stays
    assert not [p for p in tmp_path.iterdir() if ".part" in p.name]


def test_real_driver_and_photo(browser, tmp_path, landmarker_path):
    """A real clip tracked and fitted, on a real photo: the page shows both, no errors."""
    require_viewer()
    clip = shared_file("data", "videos", "grid", "id2_vcd_swwp2s.mpg")
    photo = shared_file("data", "images", "audrey.jpg")
    perf = tmp_path / "grid.json"
    assert main(["fit", str(clip), "-o", str(perf), "-q"]) == 0
    from facemime.model.files import load_candide
    from facemime.performance import Performance
    from facemime.retarget.target import Target

    model = load_candide()
    performance = Performance.load(perf)
    folder = build_view(tmp_path / "view", performance, model,
                        target=Target.from_photo(photo, model), driver=clip, head_motion=True)
    with serve(folder) as server:
        p = Page(browser, server.url)
        assert p.errors() == [], p.console
        p.scrub_to(1.0)
        state = p.state()
        assert state["videoTime"] == pytest.approx(1.0, abs=1e-3)
        k = len(performance.action_unit_ids)  # then the gaze's four (test_export.py)
        assert_allclose(unit_values(state, folder / "face.glb")[:k], performance.actions[25],
                        atol=1e-5)
        assert len(state["weights"]) == 2 * (k + 4)
        p.page.screenshot(path=str(tmp_path / "real.png"))
        face = face_pixels(p.shot("#face"))
        assert face.mean() > 0.08
        video = p.shot("#video")
        assert video.std() > 20  # a real picture, not a blank element
        p.close()


def _enclosed(white: np.ndarray, black: np.ndarray) -> int:
    """Pixels where the background shows (they change between a white and a black one)
    that the face encloses: not connected to the view's border."""
    from scipy import ndimage

    background = np.abs(white - black).max(axis=2) > 128
    labels, _ = ndimage.label(background)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    return int((~np.isin(labels, border) & background).sum())


@pytest.mark.parametrize("yaw", [0, 35])
def test_no_background_through_the_open_mouth(browser, candide, tmp_path, yaw):
    """three.js, a wide-open jaw on white and on black: no background pixel inside the
    face. Without the mouth's primitive (cut out of the same file) the open mouth is a
    hole the background shows through."""
    import dataclasses

    import pygltflib

    require_viewer()
    performance = make_performance(candide, n=6, failed=())
    actions = np.zeros_like(performance.actions)
    actions[3, UNITS.index("AUV11")] = 1.0
    actions[3, UNITS.index("AUV0")] = 0.6
    performance = dataclasses.replace(performance, actions=actions)
    folder = build_view(tmp_path / "view", performance, candide, target=make_target(candide))
    holed = tmp_path / "holed"
    shutil.copytree(folder, holed)
    gltf = pygltflib.GLTF2().load(str(holed / "face.glb"))
    gltf.meshes[0].primitives = gltf.meshes[0].primitives[:1]
    gltf.save(str(holed / "face.glb"))
    seen = {}
    for name, where in (("mouth", folder), ("no mouth", holed)):
        shots = []
        for colour in ("ffffff", "000000"):
            with serve(where) as server:
                p = Page(browser, f"{server.url}?background={colour}&yaw={yaw}")
                try:
                    assert p.errors() == [], p.console
                    p.page.evaluate(f"facemimeViewer.seek({float(performance.time[3])})")
                    p.page.evaluate("new Promise(r => requestAnimationFrame(() => "
                                    "requestAnimationFrame(r)))")  # no video to wait for
                    shots.append(p.shot("#face"))
                finally:
                    p.close()
        seen[name] = _enclosed(*shots)
        from PIL import Image

        Image.fromarray(np.concatenate(shots, axis=1).astype(np.uint8)).save(
            tmp_path / f"{name.replace(' ', '_')}.png")
    assert seen["mouth"] == 0, seen
    assert seen["no mouth"] > 100, seen


# -- a rig ---------------------------------------------------------------------------
def test_a_rig_plays_its_channels(browser, candide, tmp_path):
    """`view --rig`: the page shows the user's head (the tests' 52-target rig) and its
    morph influences at a frame are the ARKit channels there; the curves are the 52
    channels in four labelled panels, each curve its own colour within its panel."""
    from facemime.channels import ARKIT_NAMES, arkit_channels
    from rigs import arkit_head

    require_viewer()
    rng = np.random.default_rng(7)
    units = ("AUV11", "AUV6", "AUV14", "AUV2", "FAP19")
    actions = rng.uniform(-0.2, 0.8, (N, len(units)))
    actions[0] = 0
    perf = make_performance(candide, n=N, fps=FPS, units=units)
    import dataclasses

    perf = dataclasses.replace(perf, actions=actions, success=np.ones(N, bool),
                               method="pose")
    rig = arkit_head(tmp_path / "head.glb")
    folder = build_view(tmp_path / "view", perf, candide, rig=rig)
    data = json.loads((folder / "data.json").read_text())
    assert [u["id"] for u in data["units"]] == list(ARKIT_NAMES)
    assert [g["name"] for g in data["groups"]] == ["mouth", "eyes", "brows", "cheeks and nose"]
    assert sorted(k for g in data["groups"] for k in g["units"]) == list(range(52))
    expected = arkit_channels(perf).filled()
    with serve(folder) as server:
        page = Page(browser, server.url)
        try:
            assert page.errors() == [], page.console
            frame = int(np.argmax(expected[:, ARKIT_NAMES.index("jawOpen")]))
            page.page.evaluate("(t) => facemimeViewer.seek(t)", float(perf.time[frame]))
            state = page.state()
            assert state["targetNames"] == list(ARKIT_NAMES)
            assert_allclose(state["weights"], expected[frame], atol=2e-3)
            assert state["groups"] == ["mouth", "eyes", "brows", "cheeks and nose"]
            for group in data["groups"]:
                colours = [state["colours"][k] for k in group["units"]]
                assert len(set(colours)) == len(colours), group["name"]
            assert page.page.locator("#legend .unit").count() == 52
            assert page.page.locator("#legend .group").count() == 4
            from PIL import Image

            image, plot = page.shot("#face"), page.shot("#plot")
            Image.fromarray(plot.astype(np.uint8)).save(tmp_path / "plot.png")
            Image.fromarray(image.astype(np.uint8)).save(tmp_path / "rig.png")
            assert face_pixels(image).mean() > 0.02  # the head is in view
        finally:
            page.close()
