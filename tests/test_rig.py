"""Exporting onto the user's rig (facemime.export.rig): found by name, all else kept."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from facemime.channels import ARKIT_NAMES, VRM_PRESETS, arkit_channels, vrm_expressions
from facemime.errors import InputError, UsageError
from facemime.export.rig import (
    animate_rig,
    canonical_name,
    read_rig,
    read_target_map,
    write_rig,
)
from facemime.model.candide import rotation_matrix
from factories import performance
from jstools import describe, validate_gltf
from rigs import VRM_TARGETS, arkit_head, vrm_head


@pytest.fixture
def driver(candide):
    rng = np.random.default_rng(52)
    n = 30
    units = ("AUV11", "AUV6", "FAP19", "FAP20", "AUV14", "AUV2", "FAP59", "FAP60", "AUV0")
    actions = rng.uniform(-0.2, 0.8, (n, len(units))) * [1, 1, 0.05, 0.05, 1, 1, 0.02, 0.02, 1]
    actions[0] = 0
    rotation = np.column_stack([20 * np.sin(np.arange(n) / 5), 10 * np.cos(np.arange(n) / 7),
                                np.linspace(-5, 5, n)])
    gaze = rng.uniform(-15, 15, (n, 2, 2))
    success = np.ones(n, bool)
    success[[7, 8]] = False
    return performance(candide, n, units=units, actions=actions, rotation=rotation,
                       gaze=gaze, success=success, method="pose", fps=30.0)


def _accessor(rig, index: int) -> np.ndarray:
    doc = rig.document
    accessor = doc["accessors"][index]
    view = doc["bufferViews"][accessor["bufferView"]]
    start = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[accessor["type"]]
    data = np.frombuffer(bytes(rig.blob[start:start + 4 * width * accessor["count"]]), "<f4")
    return data.reshape(accessor["count"], width) if width > 1 else data


def _animation_of(rig, name="facemime") -> dict:
    return next(a for a in rig.document["animations"] if a["name"] == name)


def test_names_are_matched_loosely():
    for name, expected in [("eyeBlinkLeft", "eyeblinkleft"), ("EyeBlink_L", "eyeblinkleft"),
                           ("blendShape1.jawOpen", "jawopen"), ("BS_mouthSmile_R",
                                                                "mouthsmileright"),
                           ("A01_Brow_Inner_Up", "browinnerup"), ("ARKit_JawOpen", "jawopen"),
                           ("Face:cheek_Puff", "cheekpuff")]:
        assert canonical_name(name) == expected, name


def test_onto_an_arkit_head(driver, tmp_path):
    """Every one of the 52 found, the weights those of the channels, the teeth's jawOpen
    driven and its other target not; the file otherwise as it was; the validator clean."""
    source = arkit_head(tmp_path / "head.glb")
    before = read_rig(source)
    rig = read_rig(source)
    binding = animate_rig(rig, driver)
    out = write_rig(rig, tmp_path / "animated.glb")
    assert binding.by == "arkit" and binding.matched == ARKIT_NAMES
    after = read_rig(out)
    # what was there is there, unchanged
    old, new = before.document, after.document
    for key in ("nodes", "meshes", "materials", "skins", "extensionsUsed", "asset"):
        assert new[key] == old[key], key
    assert new["scenes"][0].pop("extras") == {"facemime": {
        "fps": 30.0, "frame_start": 0, "frame_end": 29, "frames": 30}}
    assert new["scenes"] == old["scenes"]
    assert new["accessors"][:len(old["accessors"])] == old["accessors"]
    assert new["bufferViews"][:len(old["bufferViews"])] == old["bufferViews"]
    assert bytes(after.blob[:len(before.blob)]) == bytes(before.blob)
    assert [a["name"] for a in new["animations"]] == ["facemime", "idle"]
    assert new["animations"][1] == old["animations"][0]
    # the weights
    animation = _animation_of(after)
    targets = {c["target"]["node"]: animation["samplers"][c["sampler"]]
               for c in animation["channels"]}
    assert set(targets) == {3, 4}  # Face and Teeth
    times = _accessor(after, targets[3]["input"])
    np.testing.assert_allclose(times, driver.time - driver.time[0], atol=1e-6)
    face = _accessor(after, targets[3]["output"]).reshape(len(times), 52)
    filled = arkit_channels(driver).filled()
    np.testing.assert_allclose(face, filled, atol=1e-6)
    assert face.max() > 0.3 and (face >= 0).all() and (face <= 1).all()
    teeth = _accessor(after, targets[4]["output"]).reshape(len(times), 2)
    np.testing.assert_allclose(teeth[:, 0], filled[:, ARKIT_NAMES.index("jawOpen")], atol=1e-6)
    assert (teeth[:, 1] == 0).all()
    report = validate_gltf(out)[0]
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, \
        describe(report)


def test_exporters_names_and_a_map(driver, tmp_path):
    """Targets named as Maya and Character Creator name them are found; one named
    otherwise is found through a map file."""
    names = [f"blendShape1.{n[0].upper()}{n[1:]}" for n in ARKIT_NAMES]
    names[ARKIT_NAMES.index("jawOpen")] = "MouthOpenWide"
    source = arkit_head(tmp_path / "maya.glb", names)
    rig = read_rig(source)
    jaw = ARKIT_NAMES.index("jawOpen")
    assert animate_rig(read_rig(source), driver).nodes[3][jaw] is None
    (tmp_path / "map.toml").write_text('MouthOpenWide = "jawOpen"\n', "utf-8")
    binding = animate_rig(rig, driver, target_map=read_target_map(tmp_path / "map.toml"))
    assert binding.nodes[3] == list(ARKIT_NAMES)
    (tmp_path / "bad.toml").write_text('MouthOpenWide = "jawDrop"\n', "utf-8")
    with pytest.raises(InputError, match="not an ARKit channel"):
        read_target_map(tmp_path / "bad.toml")


def test_onto_a_vrm(driver, tmp_path):
    """A VRM 1.0 head with VRoid's names: driven through its preset binds with VRM's
    presets from the channels; written as .vrm, its VRMC_vrm extension kept."""
    source = vrm_head(tmp_path / "avatar.vrm")
    rig = read_rig(source)
    extension = copy.deepcopy(rig.document["extensions"])
    binding = animate_rig(rig, driver)
    assert binding.by == "vrm" and set(binding.matched) == set(VRM_TARGETS.values())
    out = write_rig(rig, tmp_path / "animated.vrm")
    after = read_rig(out)
    assert after.document["extensions"] == extension and after.is_vrm
    animation = _animation_of(after)
    sampler = animation["samplers"][animation["channels"][0]["sampler"]]
    weights = _accessor(after, sampler["output"]).reshape(driver.n_frames, -1)
    presets = vrm_expressions(arkit_channels(driver)).filled()
    for index, preset in enumerate(VRM_TARGETS.values()):
        np.testing.assert_allclose(weights[:, index], presets[:, VRM_PRESETS_INDEX[preset]],
                                   atol=1e-6)
    report = validate_gltf(out)[0]
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, \
        describe(report)


VRM_PRESETS_INDEX = {p: i for i, p in enumerate(VRM_PRESETS)}


def _quaternion_matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_head_motion_turns_the_head_bone(driver, tmp_path):
    """The head joint's world rotation each frame is its rest turned by the driver's
    rotation relative to the neutral frame (its rest roll kept under it)."""
    for make, path in ((arkit_head, "head.glb"), (vrm_head, "avatar.vrm")):
        rig = read_rig(make(tmp_path / path))
        rest = _quaternion_matrix(rig.document["nodes"][2]["rotation"])
        animate_rig(rig, driver, head_motion=True)
        animation = _animation_of(rig)
        channel = next(c for c in animation["channels"] if c["target"]["path"] == "rotation")
        assert channel["target"]["node"] == 2
        q = _accessor(rig, animation["samplers"][channel["sampler"]]["output"])
        r = rotation_matrix(*np.radians(driver.rotation).T)
        for f in (0, 3, 12, 29):
            expected = r[f] @ r[driver.neutral_frame].T @ rest
            np.testing.assert_allclose(_quaternion_matrix(q[f]), expected, atol=1e-5)
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-6)
        out = write_rig(rig, tmp_path / f"moved{path[-4:]}")
        report = validate_gltf(out)[0]
        assert report["issues"]["numErrors"] == 0, describe(report)
        assert report["issues"]["numWarnings"] == 0, describe(report)


def test_refusals(driver, tmp_path):
    plain = read_rig(arkit_head(tmp_path / "plain.glb", [f"shape{i}" for i in range(52)]))
    plain.document["meshes"][1]["extras"]["targetNames"] = ["open", "bite"]
    with pytest.raises(UsageError, match="no morph target is named as an ARKit channel"):
        animate_rig(plain, driver)
    (tmp_path / "notgltf.glb").write_bytes(b"not a glb at all, really not")
    with pytest.raises(InputError, match="not a glTF 2.0 binary"):
        read_rig(tmp_path / "notgltf.glb")
    with pytest.raises(InputError, match="a rig is"):
        read_rig(tmp_path / "head.obj")
    rig = read_rig(arkit_head(tmp_path / "head.glb"))
    doc = rig.document
    for node in doc["nodes"]:
        node["name"] = "bone"
    with pytest.raises(UsageError, match="no head node"):
        animate_rig(rig, driver, head_motion=True)


def test_a_gltf_with_its_bin_beside_it(driver, tmp_path):
    """A .gltf whose buffer is a file beside it: read, embedded, written as .glb."""
    glb = read_rig(arkit_head(tmp_path / "head.glb"))
    doc = copy.deepcopy(glb.document)
    doc["buffers"] = [{"byteLength": len(glb.blob), "uri": "head%20data.bin"}]
    (tmp_path / "head data.bin").write_bytes(bytes(glb.blob))
    (tmp_path / "head.gltf").write_text(json.dumps(doc), "utf-8")
    rig = read_rig(tmp_path / "head.gltf")
    assert bytes(rig.blob[:len(glb.blob)]) == bytes(glb.blob)
    animate_rig(rig, driver)
    out = write_rig(rig, tmp_path / "from_gltf.glb")
    report = validate_gltf(out)[0]
    assert report["issues"]["numErrors"] == 0, describe(report)


# -- the command line ---------------------------------------------------------------
def test_cli_onto_a_rig_and_livelink(driver, tmp_path, capsys):
    from conftest import one_error_line
    from facemime.cli import main

    perf = driver.save(tmp_path / "p.json")
    head = arkit_head(tmp_path / "head.glb")
    out = tmp_path / "animated.glb"
    assert main(["export", str(perf), "--rig", str(head), "-o", str(out), "--head-motion",
                 "--channels", "fit"]) == 0
    assert "onto head.glb (52 ARKit channels) with head motion" in capsys.readouterr().out
    rig = read_rig(out)
    assert [c["target"]["path"] for c in _animation_of(rig)["channels"]] == [
        "weights", "weights", "rotation"]
    assert main(["export", str(perf), "-o", str(tmp_path / "take.csv"), "--layout",
                 "livelink"]) == 0
    assert (tmp_path / "take.csv").read_text().startswith("Timecode,BlendShapeCount,")
    for args, message in [
        (["--rig", str(head), "-o", str(tmp_path / "x.gltf")], "output is .glb or .vrm"),
        (["--rig", str(head), "-o", str(tmp_path / "x.glb"), "--relative"], "do not apply"),
        (["--rig", str(tmp_path / "head.fbx"), "-o", str(tmp_path / "x.glb")], "--rig takes"),
        (["-o", str(tmp_path / "x.csv"), "--channels", "blend"], "--channels applies"),
        (["-o", str(tmp_path / "x.glb"), "--map", "m.toml"], "goes with --rig"),
        (["--rig", str(head), "-o", str(tmp_path / "x.glb"), "--channels", "mediapipe"],
         "no MediaPipe scores"),
    ]:
        assert main(["export", str(perf), *args]) == 2, args
        assert message in one_error_line(capsys.readouterr().err), args
    assert not (tmp_path / "x.glb").exists() and not (tmp_path / "x.csv").exists()
    for args, message in [
        (["--rig", str(head), "--target", str(head)], "do not apply"),
        (["--map", "m.toml"], "go with --rig"),
        (["--rig", str(tmp_path / "none.glb")], "none.glb"),
    ]:
        assert main(["view", str(perf), "--no-browser", *args]) == 2, args
        assert message in one_error_line(capsys.readouterr().err), args
