"""The glTF export played back in Debian's Blender, headless: shape keys, frames, head.

Each test exports a performance, imports it in ``blender -b`` through
``tests/blender_probe.py`` (docs/blender.md's recipe, or a plain File > Import) and
compares what Blender plays at each frame with the performance itself.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import ROOT, shared_file
from facemime.cli import main
from facemime.export import export
from facemime.export.gltf import gaze_weights, merge_weights, weight_track
from facemime.model.candide import rotation_matrix
from facemime.performance import Performance
from test_export import make_performance

PROBE = ROOT / "tests" / "blender_probe.py"
#: Action units of the synthetic performance: the paper's six and FAP units of each
#: FAPU kind, all signed (make_performance draws them in [-0.3, 0.8]).
UNITS = ("AUV0", "AUV11", "AUV2", "AUV3", "AUV14", "AUV5", "AUV6", "FAP59", "FAP19", "FAP31")
FPS = 30.0  # not Blender's default 24, so that a rate left unset shows
#: glTF's Y-up axes to Blender's Z-up: (x, y, z) -> (x, -z, y).
AXES = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])


def blender() -> str:
    path = shutil.which("blender")
    if path is None:
        pytest.skip("Blender is not installed (Debian: apt-get install blender python3-numpy; "
                    ".ci/run installs them)")
    return path


def probe(glb: Path, *extra: str) -> dict:
    """What Blender plays back from ``glb`` (see tests/blender_probe.py)."""
    out = glb.with_suffix(".json")
    run = subprocess.run([blender(), "-b", "--factory-startup", "--python-exit-code", "1",
                          "--python", str(PROBE), "--", str(glb), str(out), *extra],
                         capture_output=True, text=True, timeout=120)
    if "No module named 'numpy'" in run.stdout + run.stderr:
        pytest.skip("Blender's Python has no NumPy, which its glTF importer needs "
                    "(Debian: apt-get install python3-numpy)")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return json.loads(out.read_text())


def signed_keys(report: dict, performance: Performance, glb: Path) -> np.ndarray:
    """(frames, J) the signed unit weights Blender plays: each shape key pair merged with
    the scales the file records (two keys a unit, + then -, in the file's order)."""
    import pygltflib

    mesh = pygltflib.GLTF2().load(str(glb)).meshes[0]
    names = mesh.extras["targetNames"]
    records = mesh.extras["facemime"]["morph_targets"]
    keys = np.array([[s["keys"][n] for n in names] for s in report["samples"]])
    assert keys.min() >= 0 and keys.max() <= 1  # nothing for a slider range to clamp
    return merge_weights(keys, [r["scale"] for r in records[::2]])


def truth(performance: Performance) -> np.ndarray:
    """(n, J) the performance's unit weights as animated (gaps filled) and its gaze's."""
    w = weight_track(performance)
    if performance.gaze is None:
        return w
    return np.concatenate([w, gaze_weights(performance, np.zeros((113, 3)))], axis=1)


@pytest.fixture(scope="module")
def performance(candide) -> Performance:
    """40 frames at 30 fps, signed units that dip below their first frame's value, four
    frames without a face, full head motion, and a gaze that looks left and up."""
    p = make_performance(candide, n=40, units=UNITS, fps=FPS)
    actions = np.array(p.actions)
    actions[:, 7:] *= 0.05  # the FAP units' range in real fits (model units)
    gaze = np.zeros((40, 2, 2))
    gaze[20:26, :, 0], gaze[30:34, :, 1] = 20.0, -10.0
    gaze[~p.success] = np.nan
    return dataclasses.replace(p, actions=actions, gaze=gaze)


def assert_plays_the_performance(report: dict, performance: Performance, glb: Path,
                                 frames: np.ndarray) -> float:
    """Blender's values at ``frames`` (video frame numbers) equal the performance's on
    every channel within 1e-3; the largest error."""
    played = signed_keys(report, performance, glb)
    expected = truth(performance)[frames]
    error = np.abs(played - expected)
    assert error.max() < 1e-3, (error.max(axis=0), np.argmax(error.max(axis=0)))
    return float(error.max())


def test_shape_keys_frames_and_rate_in_blender(candide, performance, tmp_path):
    """Imported with docs/blender.md's recipe: the scene runs at the source's 30 fps over
    its frames 0-39, and every shape key pair plays the performance's signed unit and
    gaze weights on every frame within 1e-3, the negative values too (several units
    go below their first frame's value, which Blender 3.4's importer would clamp)."""
    w = truth(performance)
    assert ((w < np.minimum(w[0], 0) - 0.05).any(axis=0)).sum() >= 5
    [glb] = export(performance, tmp_path / "still.glb", model=candide)
    report = probe(glb)
    assert report["blender"].startswith("3.")
    assert (report["fps"], report["fps_base"]) == (30, 1.0)
    assert (report["frame_start"], report["frame_end"]) == (0, 39)
    assert report["extras"] == {"fps": 30.0, "frame_start": 0, "frame_end": 39, "frames": 40}
    assert [s["frame"] for s in report["samples"]] == list(range(40))
    assert_plays_the_performance(report, performance, glb, np.arange(40))
    assert all(slider == [0.0, 1.0] for slider in report["sliders"].values())


def test_a_rigs_head_bone_turns_in_blender(candide, performance, tmp_path):
    """With head motion, the rig's head bone turns in Blender by the driver's rotation
    relative to its neutral frame (in Blender's axes), within 1e-3, whatever way Blender
    points the bone itself."""
    from facemime.export.rig import animate_rig, read_rig, write_rig
    from facemime.model.candide import rotation_matrix
    from rigs import arkit_head

    rig = read_rig(arkit_head(tmp_path / "head.glb"))
    animate_rig(rig, performance, head_motion=True)
    glb = write_rig(rig, tmp_path / "moving.glb")
    report = probe(glb)
    [head] = [k for k in report["samples"][0]["bones"] if k.endswith("/Head")]
    world = np.array([np.array(s["bones"][head])[:3, :3] for s in report["samples"]])
    ok = performance.success
    r = rotation_matrix(*np.radians(performance.rotation).T)
    ref = performance.neutral_frame
    for f in np.flatnonzero(ok)[::5]:
        turned = world[f] @ world[ref].T
        expected = AXES @ (r[f] @ r[ref].T) @ AXES.T
        np.testing.assert_allclose(turned, expected, atol=1e-3)
    assert np.abs(world[np.flatnonzero(ok)[-1]] - world[ref]).max() > 0.05  # it moved


def test_head_motion_in_blender(candide, performance, tmp_path):
    """With --head-motion the object's world matrix at sampled frames is the
    performance's pose relative to its neutral frame (rotation R_i R_k^T, the image
    shift over the neutral scale, the scale ratio), in Blender's axes, within 1e-3."""
    [glb] = export(performance, tmp_path / "head.glb", model=candide, head_motion=True)
    frames = np.array([0, 5, 9, 14, 22, 31, 39])
    report = probe(glb, "--frames", ",".join(str(f) for f in frames))
    assert report["objects"] == ["face"]
    assert_plays_the_performance(report, performance, glb, frames)
    p, k = performance, performance.neutral_frame
    ref = rotation_matrix(*np.radians(p.rotation[k]))
    for i, sample in zip(frames, report["samples"], strict=True):
        assert p.success[i]
        turn = rotation_matrix(*np.radians(p.rotation[i])) @ ref.T
        dx, dy = (p.translation[i] - p.translation[k]) / p.scale[k]
        node = np.eye(4)
        node[:3, :3] = turn * (p.scale[i] / p.scale[k])
        node[:3, 3] = [dx, -dy, 0.0]
        change = np.eye(4)
        change[:3, :3] = AXES
        assert_allclose(sample["matrix_world"]["face"], change @ node @ change.T, atol=1e-3)
    moved = np.array([s["matrix_world"]["face"] for s in report["samples"]])
    assert np.ptp(moved[:, :3, :3], axis=0).max() > 0.1  # the head does turn


def test_plain_import_keeps_blenders_rate(candide, performance, tmp_path):
    """File > Import into Blender's default scene (24 fps, frames 1-250), as docs/blender.md
    warns: the range stays, the file's rate and range arrive as the scene's custom
    property ``facemime``, and video frame i plays at Blender frame 0.8 i."""
    [glb] = export(performance, tmp_path / "plain.glb", model=candide)
    frames = np.array([0, 5, 10, 25, 35])
    report = probe(glb, "--plain", "--frames", ",".join(str(0.8 * f) for f in frames))
    assert (report["fps"], report["frame_start"], report["frame_end"]) == (24, 1, 250)
    assert report["extras"]["fps"] == 30.0
    assert_plays_the_performance(report, performance, glb, frames)


def test_real_fit_plays_exactly_in_blender(candide, tmp_path, landmarker_path):
    """A real fit of a shared clip (25 units, a gaze, 72 frames at 30 fps): Blender plays
    every unit and the gaze on every frame within 1e-3, and the head with it."""
    clip = shared_file("data", "videos", "single_face.mp4")
    perf = tmp_path / "single.json"
    assert main(["fit", str(clip), "-o", str(perf), "-q"]) == 0
    p = Performance.load(perf)
    w = truth(p)
    assert (w.min(axis=0) < 0).sum() >= 10  # real fits are signed
    [glb] = export(p, tmp_path / "single.glb", model=candide, head_motion=True)
    report = probe(glb)
    assert (report["fps"], report["frame_start"], report["frame_end"]) == (30, 0, 71)
    assert_plays_the_performance(report, p, glb, np.arange(72))


def test_a_rig_plays_its_channels_in_blender(candide, performance, tmp_path):
    """The tests' skinned ARKit head with facemime's animation, imported with the recipe:
    the scene at the source's rate and range, and each of the face's 52 shape keys (named
    as ARKit's) plays its channel within 1e-3 on every frame, the teeth's jawOpen too."""
    from facemime.channels import ARKIT_NAMES, arkit_channels
    from facemime.export.rig import animate_rig, read_rig, write_rig
    from rigs import arkit_head

    rig = read_rig(arkit_head(tmp_path / "head.glb"))
    animate_rig(rig, performance)
    glb = write_rig(rig, tmp_path / "animated.glb")
    report = probe(glb)
    assert (report["fps"], report["frame_start"], report["frame_end"]) == (30, 0, 39)
    expected = arkit_channels(performance).filled()
    assert expected.max() > 0.3
    assert len(report["objects"]) == 2  # the face and the teeth (both have jawOpen)
    keys = report["samples"]
    for frame, sample in enumerate(keys):
        played = np.array([sample["keys"][n] for n in ARKIT_NAMES])
        np.testing.assert_allclose(played, expected[frame], atol=1e-3)
        assert sample["keys"]["customBite"] == 0.0
    assert all(slider == [0.0, 1.0] for slider in report["sliders"].values())
