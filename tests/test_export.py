"""Export: glTF morph-target animation and the OpenFace-style CSV, round trips, validator."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

import factories
from conftest import one_error_line, shared_file
from facemime.cli import main
from facemime.errors import InputError, UsageError
from facemime.export import export
from facemime.export.csvfile import (
    OPENFACE_FRAME_COLUMNS,
    OPENFACE_POSE_COLUMNS,
    csv_table,
    openface_action_units,
    openface_rotation,
)
from facemime.export.gltf import (
    build_gltf,
    head_track,
    merge_weights,
    normal_deltas,
    quaternions,
    split_names,
    split_weights,
    typical_scales,
    unit_scales,
    vertex_normals,
    weight_track,
)
from facemime.model.candide import rotation_matrix
from facemime.performance import Performance
from facemime.performance.series import fill_missing
from facemime.render.mouth import lip_backs
from facemime.retarget.target import Target
from jstools import describe, validate_gltf

UNITS = ("AUV0", "AUV11", "AUV2", "AUV3", "AUV14", "AUV5")
FAILED = (3, 10, 11, 12)


def make_performance(model, n=40, *, units=UNITS, seed=1832148575, fps=25.0,
                     failed=FAILED) -> Performance:
    """A seeded performance with full yaw/pitch/roll and some frames without a face."""
    rng = np.random.default_rng(seed)
    success = np.ones(n, bool)
    success[list(failed)] = False
    t = np.arange(n)
    rotation = np.column_stack([12 * np.sin(t / 7), 8 * np.cos(t / 5), 10 * np.sin(t / 9)])
    translation = np.column_stack([320 + 20 * np.sin(t / 6), 240 + 10 * np.cos(t / 4)])
    actions = rng.uniform(-0.3, 0.8, (n, len(units)))
    scale = 100 + 5 * np.sin(t / 8)
    per_frame = {"scale": scale, "rotation": rotation, "translation": translation,
                 "actions": actions, "residual": rng.uniform(1, 2, n), "eye_distance": 60 + 0 * t}
    for name, values in per_frame.items():
        values = np.array(values, dtype=float)
        values[~success] = np.nan
        per_frame[name] = values
    return factories.performance(model, n, units=units, fps=fps, success=success,
                                 model={"name": "CANDIDE-3", "version": model.version,
                                        "sha256": "x"}, **per_frame)


def make_target(model, seed=7) -> Target:
    """A target without the landmarker: a noise photo and the mean mask laid over it."""
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, (300, 260, 3), dtype=np.uint8)
    sigma = rng.uniform(-0.5, 0.5, model.n_shape_units)
    g = model.deform(sigma=sigma)
    uv = np.column_stack([130 + 80 * g[:, 0], 150 - 80 * g[:, 1]])
    return Target(name="noise.png", image=image, shape_units=sigma, scale=80.0,
                  rotation=np.zeros(3), translation=np.array([130.0, 150.0]), uv=uv,
                  rest_alpha=np.zeros(model.n_action_units))


@pytest.fixture(scope="module")
def performance(candide):
    return make_performance(candide)


@pytest.fixture(scope="module")
def target(candide):
    return make_target(candide)


def read_accessor(gltf, index: int) -> np.ndarray:
    """An accessor's values from a pygltflib document (float32/uint16, no sparse)."""
    accessor = gltf.accessors[index]
    view = gltf.bufferViews[accessor.bufferView]
    blob = gltf.binary_blob()
    dtype = {5126: np.float32, 5123: np.uint16, 5125: np.uint32}[accessor.componentType]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[accessor.type]
    start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
    data = np.frombuffer(blob, dtype=dtype, count=accessor.count * width, offset=start)
    return data.reshape(accessor.count, width) if width > 1 else data


def load_glb(path):
    import pygltflib

    return pygltflib.GLTF2().load(str(path))


def sampler_of(gltf, path: str):
    """(input times, output values) of the channel animating ``path`` of node 0."""
    animation = gltf.animations[0]
    [channel] = [c for c in animation.channels if c.target.path == path]
    assert channel.target.node == 0
    sampler = animation.samplers[channel.sampler]
    assert sampler.interpolation == "LINEAR"
    return read_accessor(gltf, sampler.input), read_accessor(gltf, sampler.output)


def target_scales(gltf) -> np.ndarray:
    """(J,) the scale of each signed unit, from the file's ``morph_targets`` records (two a
    unit, ``+`` then ``-``, with the same scale)."""
    records = gltf.meshes[0].extras["facemime"]["morph_targets"]
    assert [r["sign"] for r in records] == [1, -1] * (len(records) // 2)
    assert [r["scale"] for r in records[::2]] == [r["scale"] for r in records[1::2]]
    return np.array([r["scale"] for r in records[::2]])


def unit_weights(gltf) -> tuple[np.ndarray, np.ndarray]:
    """(times, (n, J) signed unit weights): the file's keyed split weights, each in [0, 1]
    and at most one of each pair non-zero, merged back with its scales."""
    times, keyed = sampler_of(gltf, "weights")
    keyed = keyed.reshape(len(times), -1)
    assert keyed.min() >= 0 and keyed.max() <= 1
    assert (keyed[:, 0::2] * keyed[:, 1::2] == 0).all()
    return times, merge_weights(keyed, target_scales(gltf))


# -- glTF round trips ---------------------------------------------------------------------
def test_glb_weights_are_the_action_units(candide, performance, tmp_path):
    """Re-loaded with pygltflib, the split morph weights at each fitted frame, merged with
    their scales, are its action units; every keyed weight is in [0, 1]."""
    [out] = export(performance, tmp_path / "a.glb", model=candide)
    gltf = load_glb(out)
    times, weights = unit_weights(gltf)
    assert_allclose(times, performance.time, rtol=0, atol=1e-6)
    assert weights.shape == (performance.n_frames, len(UNITS))
    for i in (0, 1, 7, 25, 39):
        assert_allclose(weights[i], performance.actions[i], rtol=0, atol=1e-6)
    # Frames without a face: held, then eased, exactly as the animation fills them.
    expected = fill_missing(performance.actions, performance.success, performance.time)
    assert_allclose(weights[list(FAILED)], expected[list(FAILED)], atol=1e-6)
    assert_allclose(weights[11], performance.actions[9], atol=1e-6)  # held (< 1 s)
    assert np.isfinite(weights).all()


def test_relative_weights_subtract_the_neutral_frame(candide, performance, tmp_path):
    """--relative: the weights are the action units minus the neutral frame's."""
    import dataclasses

    p = dataclasses.replace(performance, neutral_frame=7)
    [out] = export(p, tmp_path / "r.glb", model=candide, relative=True)
    _, weights = unit_weights(load_glb(out))
    assert_allclose(weights[7], 0.0, atol=1e-7)
    assert_allclose(weights[30], p.actions[30] - p.actions[7], atol=1e-6)


def test_glb_mesh_and_morph_targets(candide, performance, target, tmp_path):
    """Base mesh = g0 + S sigma_target; two morph targets a unit, +c_k A_k and -c_k A_k,
    named id+ / id- and the name, c_k the larger bound magnitude of data/pose_units.toml
    or the largest keyed magnitude where that is more."""
    [out] = export(performance, tmp_path / "a.glb", model=candide, target=target)
    gltf = load_glb(out)
    [mesh] = gltf.meshes
    prim, _mouth = mesh.primitives
    base = read_accessor(gltf, prim.attributes.POSITION)
    assert_allclose(base, candide.deform(sigma=target.shape_units), atol=1e-6)
    accessor = gltf.accessors[prim.attributes.POSITION]
    assert accessor.min == [float(x) for x in base.min(axis=0)]
    assert accessor.max == [float(x) for x in base.max(axis=0)]
    assert len(prim.targets) == 2 * len(UNITS)
    from facemime.fitting.pose import load_unit_set

    bounds = load_unit_set().subset(UNITS)
    largest = np.nanmax(np.abs(performance.actions), axis=0)
    scales = target_scales(gltf)
    assert_allclose(scales, np.maximum(np.maximum(-bounds.lower, bounds.upper), largest))
    assert (scales > np.maximum(-bounds.lower, bounds.upper)).sum() >= 2  # 0.8 > AUV3's 0.338
    for j, morph in enumerate(prim.targets):
        unit, sign = UNITS[j // 2], (1, -1)[j % 2]
        delta = read_accessor(gltf, morph["POSITION"])
        unit_move = candide.action_units[candide.action_unit_index(unit)]
        assert_allclose(delta, sign * scales[j // 2] * unit_move, atol=1e-6)
        acc = gltf.accessors[morph["POSITION"]]
        assert acc.min == [float(x) for x in delta.min(axis=0)]
        assert acc.max == [float(x) for x in delta.max(axis=0)]
        assert acc.name == unit + "+-"[j % 2]
    names = mesh.extras["targetNames"]
    assert names[:2] == ["AUV0+ Upper lip raiser (AU10)", "AUV0- Upper lip raiser (AU10)"]
    assert names[2].startswith("AUV11+ ") and "jaw" in names[2].lower()
    assert mesh.weights == [0.0] * 2 * len(UNITS)
    tri = read_accessor(gltf, prim.indices).reshape(-1, 3)
    mask = candide.oriented_triangles()
    np.testing.assert_array_equal(tri[:len(mask)], mask)
    np.testing.assert_array_equal(tri[len(mask):], lip_backs(mask))  # the lips two-sided
    uv = read_accessor(gltf, prim.attributes.TEXCOORD_0)
    assert uv.min() >= 0 and uv.max() <= 1 and np.ptp(uv, axis=0).min() > 0.5
    assert gltf.textures[gltf.materials[prim.material].pbrMetallicRoughness
                         .baseColorTexture.index].source == 1
    assert gltf.images[1].mimeType == "image/jpeg" and gltf.images[0].mimeType == "image/png"


def test_mouth_primitive_moves_with_the_mask(candide, performance, target, tmp_path):
    """The mouth's primitive: its morph targets are the units' exact displacements of it
    (jaw drop moves the lower teeth with the chin, upper teeth never), its cavity closed,
    textured with facemime's atlas."""
    from facemime.render.mouth import mouth_interior

    [out] = export(performance, tmp_path / "a.glb", model=candide, target=target)
    gltf = load_glb(out)
    _, mouth = gltf.meshes[0].primitives
    base = candide.deform(sigma=target.shape_units)
    vertices = read_accessor(gltf, mouth.attributes.POSITION)
    assert_allclose(vertices, mouth_interior(base, base).vertices, atol=1e-6)
    tri = read_accessor(gltf, mouth.indices).reshape(-1, 3)
    np.testing.assert_array_equal(tri, mouth_interior(base, base).triangles)
    assert len(mouth.targets) == 2 * len(UNITS)
    part = mouth_interior(base, base).part
    scales = target_scales(gltf)
    for j, morph in enumerate(mouth.targets):
        unit, sign = UNITS[j // 2], (1, -1)[j % 2]
        delta = read_accessor(gltf, morph["POSITION"])
        unit_move = sign * scales[j // 2] * candide.action_units[candide.action_unit_index(unit)]
        moved = base + 0.7 * unit_move
        assert_allclose(vertices + 0.7 * delta, mouth_interior(moved, base).vertices, atol=1e-5)
        if unit == "AUV11" and sign > 0:  # jaw drop: lower teeth down, upper teeth still
            assert (delta[part == 2, 1] < -0.05).all()
            assert_allclose(delta[part == 1], 0.0, atol=1e-7)
    material = gltf.materials[mouth.material]
    source = gltf.textures[material.pbrMetallicRoughness.baseColorTexture.index].source
    assert gltf.images[source].mimeType == "image/png"


def test_normals_are_unit_and_point_out(candide):
    """Area-weighted vertex normals: unit length, on the faces' side, +z where unused."""
    g = candide.deform()
    tri = candide.oriented_triangles()
    n = vertex_normals(g, tri)
    assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    face = np.cross(g[tri[:, 1]] - g[tri[:, 0]], g[tri[:, 2]] - g[tri[:, 0]])
    used = np.unique(tri)
    # Each vertex normal agrees with the (area-weighted) faces around it.
    for v in used[::7]:
        around = face[(tri == v).any(axis=1)].sum(axis=0)
        assert n[v] @ around > 0
    for v in candide.unused_vertices:
        assert_allclose(n[v], [0, 0, 1])
    # On the front of the face (the nose tip region, largest z) normals look at the camera.
    front = used[np.argsort(g[used, 2])[-5:]]
    assert (n[front, 2] > 0.5).all()


def test_quaternions_round_trip():
    """Quaternions of random rotations rebuild the matrices; unit length, w >= 0."""
    rng = np.random.default_rng(5)
    angles = rng.uniform(-np.pi, np.pi, (500, 3))
    r = rotation_matrix(*angles.T)
    q = quaternions(r)
    assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert (q[:, 3] >= 0).all()
    x, y, z, w = q.T
    rebuilt = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1).reshape(-1, 3, 3)
    assert_allclose(rebuilt, r, atol=1e-12)


def test_head_motion_channels(candide, performance, tmp_path):
    """Head motion: rotation, translation and scale relative to the neutral frame; the
    rotation the composed ``R_i R_k^T`` on every frame with a face."""
    [out] = export(performance, tmp_path / "h.glb", model=candide, head_motion=True)
    gltf = load_glb(out)
    _, q = sampler_of(gltf, "rotation")
    _, t = sampler_of(gltf, "translation")
    _, s = sampler_of(gltf, "scale")
    p, k = performance, performance.neutral_frame
    ref = rotation_matrix(*np.radians(p.rotation[k]))
    for i in np.flatnonzero(p.success):
        moved = rotation_matrix(*np.radians(p.rotation[i])) @ ref.T
        assert_allclose(q[i], quaternions(moved), atol=1e-6)
    for i in (0, 5, 20, 39):
        dx, dy = (p.translation[i] - p.translation[k]) / p.scale[k]
        assert_allclose(t[i], [dx, -dy, 0.0], atol=1e-5)
        assert_allclose(s[i], [p.scale[i] / p.scale[k]] * 3, rtol=1e-6)
    assert_allclose(q[k], [0, 0, 0, 1], atol=1e-7)
    assert np.isfinite(q).all() and np.isfinite(t).all() and np.isfinite(s).all()


def test_head_track_composes_rotations(performance):
    """A driver whose neutral frame is turned 45 degrees and which then nods by 20 and
    rolls by 10: the head track holds the rotation between the two poses, R_i R_k^T,
    which subtracting the angles misses by degrees."""
    import dataclasses

    k = performance.neutral_frame
    i = (k + 1) % performance.n_frames
    rotation = np.array(performance.rotation, dtype=np.float64)
    rotation[k], rotation[i] = [45.0, 0.0, 0.0], [45.0, 20.0, 10.0]
    p = dataclasses.replace(performance, rotation=rotation)
    _, q, _ = head_track(p)
    moved = rotation_matrix(*np.radians(rotation[i])) @ rotation_matrix(
        *np.radians(rotation[k])).T
    assert_allclose(q[i], quaternions(moved), atol=1e-9)
    subtracted = quaternions(rotation_matrix(*np.radians(rotation[i] - rotation[k])))
    assert 2 * np.degrees(np.arccos(min(1.0, abs(float(subtracted @ q[i]))))) > 5.0


def test_head_track_depth_shows_as_scale(candide):
    """The pose method's depth (mm, from the scale) does not move z: nearer shows once, as
    the node's scale."""
    n = 3
    p = factories.performance(
        candide, n, scale=np.array([100.0, 100.0, 125.0]),
        translation=np.array([[0.0, 0.0], [10.0, 20.0], [0.0, 0.0]]),
        depth_mm=np.array([500.0, 500.0, 400.0]))
    t, q, s = head_track(p)
    assert_allclose(t, [[0, 0, 0], [0.1, -0.2, 0], [0, 0, 0]])
    assert_allclose(q, [[0, 0, 0, 1]] * n)
    assert_allclose(s[:, 0], [1.0, 1.0, 1.25])


def test_no_morph_targets_for_unknown_units(candide, performance):
    """A performance listing a unit the model lacks is refused, naming it."""
    p = dataclasses.replace(performance,
                            action_unit_ids=("AUV0", "AUV99", "AUV2", "AUV3", "AUV14", "AUV5"))
    with pytest.raises(UsageError, match="AUV99"):
        build_gltf(p, candide)


@pytest.mark.filterwarnings("ignore:Conversion will leave")
def test_gltf_with_separate_files(candide, performance, target, tmp_path):
    """.gltf: JSON with relative URIs to NAME.bin and NAME.jpg, which pygltflib reads."""
    import pygltflib

    files = export(performance, tmp_path / "anim.gltf", model=candide, target=target,
                   head_motion=True)
    assert [f.name for f in files] == ["anim.gltf", "anim.bin", "anim.jpg"]
    doc = json.loads((tmp_path / "anim.gltf").read_text())
    assert doc["buffers"] == [{"byteLength": (tmp_path / "anim.bin").stat().st_size,
                               "uri": "anim.bin"}]
    assert doc["images"][1]["uri"] == "anim.jpg"
    assert "bufferView" in doc["images"][0]  # the mouth's atlas stays in the buffer
    assert (tmp_path / "anim.jpg").read_bytes()[:2] == b"\xff\xd8"
    gltf = pygltflib.GLTF2().load(str(tmp_path / "anim.gltf"))
    gltf.convert_buffers(pygltflib.BufferFormat.BINARYBLOB)
    _, weights = unit_weights(gltf)
    assert_allclose(weights[20], performance.actions[20], atol=1e-6)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["anim.bin", "anim.gltf", "anim.jpg"]


def test_unusable_times_leave_nothing(candide, performance, tmp_path):
    """Frame times that do not increase: an InputError, and no file at all."""
    p = dataclasses.replace(performance, time=np.zeros(performance.n_frames))
    with pytest.raises(InputError, match="increasing"):
        export(p, tmp_path / "x.gltf", model=candide)
    assert list(tmp_path.iterdir()) == []


# -- the validator on every variant -------------------------------------------------------
@pytest.mark.parametrize("textured", [False, True], ids=["untextured", "textured"])
@pytest.mark.parametrize("head_motion", [False, True], ids=["still", "head-motion"])
@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_validator_reports_nothing(candide, performance, target, tmp_path, textured,
                                   head_motion, suffix):
    """The Khronos glTF validator: 0 errors, 0 warnings (and no infos) on every variant."""
    out = tmp_path / f"anim{suffix}"
    export(performance, out, model=candide, target=target if textured else None,
           head_motion=head_motion)
    [report] = validate_gltf(out)
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, describe(report)
    assert issues["numInfos"] == 0, describe(report)
    info = report["info"]
    assert info["animationCount"] == 1 and info["drawCallCount"] == 2  # face, mouth
    assert info["maxAttributes"] == 3  # the mouth always has its texture coordinates
    assert info.get("hasMorphTargets") is True
    assert info["hasTextures"] is True  # the mouth's atlas, and the photo where textured
    assert len(info.get("resources", [])) >= 1


def test_validator_catches_a_broken_file(candide, performance, tmp_path):
    """The validator step can fail: a min/max made wrong is reported as an error."""
    out = tmp_path / "bad.gltf"
    export(performance, out, model=candide)
    doc = json.loads(out.read_text())
    doc["accessors"][0]["max"] = [9.0, 9.0, 9.0]
    out.write_text(json.dumps(doc))
    [report] = validate_gltf(out)
    assert report["issues"]["numErrors"] > 0
    assert "ACCESSOR_MAX_MISMATCH" in describe(report)


# -- CSV ----------------------------------------------------------------------------------
def test_csv_round_trip(candide, performance, tmp_path):
    """Re-read with the csv module (OpenFace's ", " skipped): OpenFace's columns, 1-based
    frames, the values back, zeros where no face."""
    [out] = export(performance, tmp_path / "p.csv")
    with open(out, newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    au_names, aus = openface_action_units(performance)
    assert tuple(rows[0]) == OPENFACE_FRAME_COLUMNS + OPENFACE_POSE_COLUMNS + tuple(au_names)
    body = rows[1:]
    assert len(body) == performance.n_frames
    assert [int(r[0]) for r in body] == list(range(1, performance.n_frames + 1))
    values = np.array([[float(x) for x in r] for r in body])
    p, ok = performance, performance.success
    assert_allclose(values[:, 1], 0)
    assert_allclose(values[:, 2], p.time, atol=1e-6)
    assert_allclose(values[:, 3], p.success.astype(float))
    assert_allclose(values[:, 4], p.success.astype(float))
    assert_allclose(values[ok, 8:11], openface_rotation(p.rotation)[ok], atol=1e-6)
    assert_allclose(values[ok, 11:], aus[ok], atol=1e-4)
    assert (values[list(FAILED), 5:] == 0).all()


def test_csv_loads_in_pandas(performance, tmp_path):
    """pandas.read_csv with skipinitialspace: the names, integer frames and flags, float
    values, zeros on failed frames."""
    pd = pytest.importorskip("pandas")
    [out] = export(performance, tmp_path / "p.csv")
    frame = pd.read_csv(out, skipinitialspace=True)
    header, _ = csv_table(performance)
    assert list(frame.columns) == header
    assert frame["frame"].dtype.kind == "i" and frame["success"].dtype.kind == "i"
    assert frame["AU26_r"].dtype.kind == "f" and not frame.isna().any().any()
    assert (frame.loc[~performance.success, "AU26_r"] == 0).all()


def test_openface_rotation_convention():
    """pose_R*: radians, R = Rx Ry Rz in camera axes (x right, y down, z away)."""
    rng = np.random.default_rng(11)
    deg = rng.uniform(-40, 40, (50, 3))
    abc = openface_rotation(deg)
    flip = np.diag([1.0, -1.0, -1.0])
    model = rotation_matrix(*np.radians(deg).T)
    a, b, c = abc.T
    zero = np.zeros_like(a)
    rx = rotation_matrix(zero, a, zero)  # rotation_matrix(yaw, pitch, roll): pitch is Rx
    ry = rotation_matrix(b, zero, zero)
    rz = rotation_matrix(zero, zero, c)
    assert_allclose(rx @ ry @ rz, flip @ model @ flip, atol=1e-12)
    # Roll alone: pose_Rz is minus the roll (y down flips the sense), pitch is pose_Rx.
    assert_allclose(openface_rotation([[0, 0, 10]]), [[0, 0, -np.radians(10)]], atol=1e-12)
    assert_allclose(openface_rotation([[0, 10, 0]]), [[np.radians(10), 0, 0]], atol=1e-12)
    assert_allclose(openface_rotation([[10, 0, 0]]), [[0, -np.radians(10), 0]], atol=1e-12)


def test_csv_uses_confidence_and_depth_when_present(performance):
    """A performance with ``confidence`` and a depth column fills those columns."""
    n = performance.n_frames
    depth = np.linspace(500, 600, n)
    p = dataclasses.replace(performance, depth_mm=depth, confidence=np.linspace(0.2, 0.9, n))
    header, table = csv_table(p)
    ok = performance.success
    assert header[3] == "confidence" and header[7] == "pose_Tz"
    assert_allclose(table[ok, 3], p.confidence[ok])
    assert (table[~ok, 3] == 0).all()
    assert_allclose(table[ok, 7], depth[ok])
    assert (table[~ok, 7] == 0).all()


# -- the command line ---------------------------------------------------------------------
def test_cli_export_all_formats(candide, performance, tmp_path, capsys):
    """export: one summary line per output; glb, gltf and csv."""
    perf = tmp_path / "perf.json"
    performance.save(perf)
    for name in ("a.glb", "b.gltf", "c.csv"):
        assert main(["export", str(perf), "-o", str(tmp_path / name)]) == 0
        out = capsys.readouterr().out.strip().splitlines()
        assert len(out) == 1 and f"{performance.n_frames} frames" in out[0] and name in out[0]
    assert (tmp_path / "b.bin").is_file() and not (tmp_path / "b.jpg").exists()


@pytest.mark.parametrize("doc, expected", [
    ({"format": "facemime.performance/2"}, "facemime.performance/1"),
    ({"format": "facemime.track/1"}, "not a facemime performance"),
    ({"format": "facemime.performance/1", "frames": {}}, "not a valid facemime performance"),
    ([1, 2, 3], "not a facemime performance"),
])
def test_cli_export_refuses_bad_performance(tmp_path, capsys, doc, expected):
    """Wrong format or version: exit 2, one line, nothing written."""
    perf = tmp_path / "perf.json"
    perf.write_text(json.dumps(doc))
    assert main(["export", str(perf), "-o", str(tmp_path / "a.glb")]) == 2
    assert expected in one_error_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["perf.json"]


def test_cli_export_errors(performance, tmp_path, capsys):
    """Missing target photo, wrong suffix, CSV with --target: one line each, no output."""
    perf = tmp_path / "perf.json"
    performance.save(perf)
    cases = [
        (["-o", str(tmp_path / "a.glb"), "--target", str(tmp_path / "nobody.jpg")],
         "does not exist"),
        (["-o", str(tmp_path / "a.obj")], "must end in .glb, .gltf, .csv"),
        (["-o", str(tmp_path / "a.csv"), "--head-motion"], "not to CSV"),
        (["-o", str(tmp_path / "missing" / "a.glb")], "does not exist"),
    ]
    for extra, expected in cases:
        assert main(["export", str(perf), *extra]) == 2
        assert expected in one_error_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["perf.json"]


def test_cli_export_real_target(tmp_path, capsys, landmarker_path):
    """A real photo as target: textured glTF that the validator passes."""
    photo = shared_file("data", "images", "audrey.jpg")
    from facemime.model.files import load_candide
    from facemime.retarget.animate import demo_performance

    perf = tmp_path / "demo.json"
    demo_performance(load_candide()).save(perf)
    out = tmp_path / "audrey.glb"
    assert main(["export", str(perf), "--target", str(photo), "--head-motion", "-o",
                 str(out), "-q"]) == 0
    assert "on audrey.jpg with head motion" in capsys.readouterr().out
    [report] = validate_gltf(out)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, \
        describe(report)
    assert report["info"]["hasTextures"] is True


def test_cli_export_a_smiling_photo_closes_its_lips(tmp_path, capsys, landmarker_path):
    """export --target PHOTO --relative, the astronaut (a photo smiling with her teeth):
    wherever the demo script's lips touch, the file's mask has hers touching too (within
    1e-4 model units; her photo's own lips are 0.07 to 0.09 apart, and so they stay
    without the contacts), as animate draws them."""
    skimage_data = pytest.importorskip("skimage.data")
    from PIL import Image

    from facemime.model.files import load_candide
    from facemime.retarget.animate import demo_performance
    from facemime.retarget.contacts import lip_gaps

    model = load_candide()
    demo = demo_performance(model)
    perf, photo = tmp_path / "demo.json", tmp_path / "astronaut.png"
    demo.save(perf)
    Image.fromarray(skimage_data.astronaut()).save(photo)
    out = tmp_path / "astronaut.glb"
    assert main(["export", str(perf), "--target", str(photo), "--relative", "-o", str(out),
                 "-q"]) == 0
    assert "on astronaut.png" in capsys.readouterr().out
    gltf = load_glb(out)
    assert gltf.meshes[0].extras["facemime"]["action_units"][:len(demo.action_unit_ids)] == \
        list(demo.action_unit_ids)
    ids = demo.action_unit_ids
    driver = model.deform(sigma=demo.shape_units, alpha=model.full_alpha(ids, demo.actions))
    touching = np.flatnonzero(lip_gaps(driver).max(axis=1) < 1e-6)
    assert len(touching) > 50
    posed = posed_from_file(gltf, touching)
    gaps = lip_gaps(posed)
    assert np.abs(gaps).max() < 1e-4, np.abs(gaps).max()
    rest = posed_from_file(gltf, [0])  # the script starts at its neutral: lips touching
    assert lip_gaps(rest).max() < 1e-4
    [report] = validate_gltf(out)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, \
        describe(report)


def test_morph_normals_follow_the_deformed_mask(candide):
    """Base normals plus the weighted normal deltas (secants at a typical weight),
    renormalised, follow the normals of the deformed mask at the weights a performance
    takes, far better than the base normals alone (observed median error 7.4 -> 1.3
    degrees over 20 random expressions)."""
    from facemime.fitting.pose import load_unit_set

    units = load_unit_set()
    index = [candide.action_unit_index(u) for u in units.ids]
    triangles = candide.oriented_triangles()
    base = candide.deform()
    top = np.minimum(units.upper, 1.0)
    deltas = normal_deltas(base, candide.action_units[index], triangles, reach=0.3 * top)
    n0 = vertex_normals(base, triangles)
    rng = np.random.default_rng(5)
    before, after = [], []
    for _ in range(20):
        weights = rng.uniform(0.0, 0.5, len(index)) * top
        truth = vertex_normals(base + np.einsum("k,kvc->vc", weights,
                                                candide.action_units[index]), triangles)
        guess = n0 + np.einsum("k,kvc->vc", weights, deltas)
        guess /= np.linalg.norm(guess, axis=1, keepdims=True)
        moved = np.flatnonzero(np.linalg.norm(truth - n0, axis=1) > 0.05)
        assert len(moved) >= 10
        angle = lambda a, b: np.degrees(np.arccos(np.clip((a * b).sum(1), -1, 1)))  # noqa: E731
        before.append(np.median(angle(truth[moved], n0[moved])))
        after.append(np.median(angle(truth[moved], guess[moved])))
    assert np.mean(after) < 0.25 * np.mean(before), (np.mean(before), np.mean(after))
    zero = normal_deltas(base, candide.action_units[index], triangles, reach=np.zeros(len(index)))
    assert np.isfinite(zero).all()  # no reach: the NORMAL_STEP fallback



def _looking(candide, n=40):
    """make_performance with a gaze: straight ahead but 20 degrees to the subject's left
    in frames 22-27 and 10 degrees up in 33-36 (the rest, a median, stays ahead)."""
    p = make_performance(candide, n=n)
    gaze = np.zeros((n, 2, 2))
    gaze[22:28, :, 0] = 20.0
    gaze[33:37, :, 1] = 10.0
    gaze[~p.success] = np.nan
    return dataclasses.replace(p, gaze=gaze)


def test_csv_has_openface_gaze_columns(candide, tmp_path):
    """With a gaze: OpenFace's gaze_0_x .. gaze_angle_y after success; at a frontal head
    looking 20 degrees to its left, gaze_angle_x is +20 degrees and the vectors point at
    the camera (z < 0); up is negative y."""
    import pandas as pd

    p = _looking(candide)
    p = dataclasses.replace(p, rotation=np.zeros_like(p.rotation))
    [out] = export(p, tmp_path / "g.csv", model=candide)
    df = pd.read_csv(out, skipinitialspace=True)
    assert list(df.columns[5:13]) == ["gaze_0_x", "gaze_0_y", "gaze_0_z", "gaze_1_x",
                                      "gaze_1_y", "gaze_1_z", "gaze_angle_x", "gaze_angle_y"]
    assert df.columns[13] == "pose_Tx"
    assert_allclose(df.loc[5, ["gaze_angle_x", "gaze_angle_y"]].astype(float), 0, atol=1e-6)
    assert_allclose(np.degrees(df.loc[25, "gaze_angle_x"]), 20, atol=1e-4)
    assert np.degrees(df.loc[35, "gaze_angle_y"]) == pytest.approx(-10, abs=1e-4)
    assert (df.loc[p.success, "gaze_0_z"] < 0).all()
    assert (df.loc[~p.success, "gaze_angle_x"] == 0).all()
    assert "gaze_0_x" not in pd.read_csv(export(make_performance(candide), tmp_path / "n.csv",
                                                model=candide)[0], skipinitialspace=True).columns


def test_gltf_gaze_morph_targets(candide, target, tmp_path):
    """With a gaze: four more morph targets move the eyeball quads, on the face and (as
    zeros) the mouth, animated by the shift over its largest; still valid."""
    from facemime.export.gltf import GAZE_TARGETS

    p = _looking(candide)
    [out] = export(p, tmp_path / "g.glb", model=candide, target=target)
    gltf = load_glb(out)
    face, mouth = gltf.meshes[0].primitives
    k = 2 * len(UNITS)
    assert len(face.targets) == len(mouth.targets) == k + 8
    assert gltf.meshes[0].extras["targetNames"][-8:] == split_names(GAZE_TARGETS)
    assert gltf.meshes[0].extras["targetNames"][k:k + 2] == ["gaze yaw left+", "gaze yaw left-"]
    assert_allclose(target_scales(gltf)[-4:], 1.0)
    yaw_left = read_accessor(gltf, face.targets[k]["POSITION"])
    assert (np.abs(yaw_left).sum(axis=1) > 0).sum() == 4  # the left eyeball's quad
    assert_allclose(read_accessor(gltf, face.targets[k + 1]["POSITION"]), -yaw_left)
    _, w = unit_weights(gltf)
    assert_allclose(w[5, -4:], 0, atol=1e-6)
    assert 0.5 < w[25, len(UNITS)] <= 1 and abs(w[25, len(UNITS) + 1]) < 1e-6
    [report] = validate_gltf(export(p, tmp_path / "v.glb", model=candide, target=target)[0])
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, \
        describe(report)


# -- the split, scaled morph targets ------------------------------------------------------
def posed_from_file(gltf, frames) -> np.ndarray:
    """(len(frames), V, 3) the face primitive at keyed frames: base + sum_j w_j D_j, as
    any glTF viewer computes it from the file alone."""
    face = gltf.meshes[0].primitives[0]
    base = read_accessor(gltf, face.attributes.POSITION).astype(np.float64)
    targets = np.stack([read_accessor(gltf, t["POSITION"]) for t in face.targets])
    times, keyed = sampler_of(gltf, "weights")
    keyed = keyed.reshape(len(times), -1).astype(np.float64)
    return base + np.einsum("fj,jvc->fvc", keyed[list(frames)], targets)


@pytest.mark.parametrize("relative", [False, True], ids=["fitted", "relative"])
def test_posed_mesh_is_the_models_deform(candide, performance, target, tmp_path, relative):
    """The mesh the file poses at each sampled frame (its split targets and weights)
    equals the model's deform() at that frame's action units, within 1e-5 model units:
    the scales and the split change nothing a viewer shows (the bare mask, relative: a
    target's face relative is animate's, below)."""
    p = dataclasses.replace(performance, neutral_frame=7)
    face = None if relative else target
    [out] = export(p, tmp_path / "d.glb", model=candide, target=face, relative=relative)
    frames = (0, 3, 7, 11, 16, 25, 39)
    alpha = weight_track(p, relative=relative)
    sigma = np.zeros(candide.n_shape_units) if face is None else face.shape_units
    expected = np.stack([candide.deform(sigma=sigma,
                                        alpha=candide.full_alpha(UNITS, alpha[i]))
                         for i in frames])
    assert_allclose(posed_from_file(load_glb(out), frames), expected, rtol=0, atol=1e-5)
    assert np.abs(alpha[list(frames)]).max() > 0.3  # the frames are not all near neutral


def test_a_targets_file_poses_what_animate_draws(candide, performance, target, tmp_path):
    """With a target and --relative the file poses the target's masks as animate draws
    them (its rest units, the driver's motion, the contacts: lips that touch), within
    1e-5 model units; the units the contacts move are morph targets of their own."""
    from facemime.performance.series import ease_low_confidence
    from facemime.retarget.animate import target_meshes
    from facemime.retarget.contacts import lip_gaps

    rest = np.zeros(candide.n_action_units)
    rest[candide.action_unit_index("AUV11")] = 0.2  # a photo with its jaw a little open
    face = dataclasses.replace(target, rest_alpha=rest)
    p = dataclasses.replace(performance, neutral_frame=7)
    [out] = export(p, tmp_path / "t.glb", model=candide, target=face, relative=True)
    gltf = load_glb(out)
    units = gltf.meshes[0].extras["facemime"]["action_units"]
    assert units[:len(UNITS)] == list(UNITS)
    assert {"FAP5", "FAP10", "FAP11", "FAP59", "FAP60"} <= set(units[len(UNITS):])
    frames = (0, 3, 7, 11, 16, 25, 39)
    drawn = target_meshes(ease_low_confidence(p), candide, face)[list(frames)]
    plain = target_meshes(ease_low_confidence(p), candide, face, contacts=False)[list(frames)]
    posed = posed_from_file(gltf, frames)
    assert_allclose(posed, drawn, rtol=0, atol=1e-5)
    assert np.abs(posed - plain).max() > 0.01  # the contacts are in the file
    assert lip_gaps(posed).min() >= -1e-5  # never crossed
    [report] = validate_gltf(out)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0
    [bare] = export(p, tmp_path / "b.glb", model=candide, target=face, relative=True,
                    contacts=False)
    assert_allclose(posed_from_file(load_glb(bare), frames), plain, rtol=0, atol=1e-5)


def test_split_weights_round_trip():
    """split_weights: non-negative, one of each pair zero, <= 1 at the scale of the
    largest magnitude, and merge_weights gives the signed values back exactly."""
    rng = np.random.default_rng(1832148575)
    w = rng.uniform(-2, 2, (50, 5))
    w[3, 1] = 0.0
    scales = np.abs(w).max(axis=0)
    split = split_weights(w, scales)
    assert split.shape == (50, 10) and split.min() >= 0 and split.max() == 1.0
    assert (split[:, ::2] * split[:, 1::2] == 0).all()
    assert_allclose(split[:, 1::2], np.maximum(-w, 0) / scales)
    assert_allclose(merge_weights(split, scales), w, rtol=0, atol=1e-15)
    assert split_names(["AUV2", "gaze yaw left"], ["Lip stretcher", ""]) == [
        "AUV2+ Lip stretcher", "AUV2- Lip stretcher", "gaze yaw left+", "gaze yaw left-"]


def test_typical_scales_follow_the_stated_rules(candide):
    """A pose unit: the larger bound magnitude; another AUV: 1; another FAP: the median
    of the listed FAP units with its FAPU tag, or of all listed FAP units; and the
    keyed range where it is larger."""
    from facemime.fitting.pose import load_unit_set

    listed = load_unit_set()
    bound = dict(zip(listed.ids, np.maximum(-listed.lower, listed.upper), strict=True))
    mns = [bound[u] for u in listed.ids if u.startswith("FAP")
           and candide.action_unit_fapu[candide.action_unit_index(u)] == "MNS"]
    faps = [bound[u] for u in listed.ids if u.startswith("FAP")]
    assert len(mns) == 4  # FAP59, FAP60, FAP4, FAP5
    ids = ["AUV2", "FAP31", "AUV7", "FAP3", "FAP37"]  # FAP3 is MNS, FAP37 ES (none listed)
    assert_allclose(typical_scales(candide, ids),
                    [1.516, 0.086, 1.0, np.median(mns), np.median(faps)])
    assert 0.03 < np.median(mns) < 0.05
    keyed = np.array([[0.1, -0.2, 0.5, 0.0, 0.0], [2.0, 0.01, -0.4, 0.0, 0.0]])
    assert_allclose(unit_scales(candide, ids, keyed),
                    [2.0, 0.2, 1.0, np.median(mns), np.median(faps)])


def test_weight_one_stays_near_the_face(candide, tmp_path):
    """Each target at weight 1 moves the mask less than 0.4 model units (the mask is 1.9
    tall), and the bounding box three.js gives the morphed mesh (the neutral box widened
    by every target's own min and max, BufferGeometry.computeBoundingBox) grows by less
    than 0.4 mask heights on any axis; the old raw units (a FAP moves its vertex by 1
    model unit at weight 1) grow it by more than a mask height: twice as tall."""
    p = make_performance(candide, units=("AUV0", "AUV11", "FAP59", "FAP31", "FAP19"))
    actions = np.array(p.actions) * [1, 1, 0.02, 0.05, 0.04]  # a real fit's FAP range
    p = dataclasses.replace(p, actions=actions)
    gltf = load_glb(export(p, tmp_path / "s.glb", model=candide)[0])
    face = gltf.meshes[0].primitives[0]
    base = read_accessor(gltf, face.attributes.POSITION)
    height = np.ptp(base[:, 1])

    def growth(moves: np.ndarray) -> float:
        low = np.minimum(moves.min(axis=(0, 1)), 0)
        high = np.maximum(moves.max(axis=(0, 1)), 0)
        return float(np.max(high - low) / height)

    targets = np.stack([read_accessor(gltf, t["POSITION"]) for t in face.targets])
    assert np.linalg.norm(targets, axis=2).max() < 0.4  # AUV11 at 1.308: 0.365
    assert growth(targets) < 0.4, growth(targets)
    raw = candide.action_units[[candide.action_unit_index(u) for u in p.action_unit_ids]]
    assert growth(raw) > 1.0 and np.linalg.norm(raw, axis=2).max() >= 1.0, growth(raw)


def test_scene_extras_hold_the_frame_rate_and_range(candide, performance):
    """scenes[0].extras.facemime: the source's fps and the first and last frame numbers
    (time x fps), where Blender's importer puts them on the scene."""
    start = dataclasses.replace(performance, time=np.asarray(performance.time) + 2.0)
    for p, first in ((performance, 0), (start, 50)):
        doc = build_gltf(p, candide).document
        assert doc["scenes"][0]["extras"]["facemime"] == {
            "fps": 25.0, "frame_start": first, "frame_end": first + 39, "frames": 40}
