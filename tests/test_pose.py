"""The pose method: canonical mesh, dense table, Gauss-Newton pose fit, identity, fit().

Synthetic ground truth: CANDIDE-3 posed with known rotation (yaw -60..60, pitch -30..30,
roll -45..45 degrees), scale, translation, shape and action units, projected by the
method's own camera (scaled orthographic), with and without noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_file
from facemime.candide import rotation_matrix
from facemime.canonical import N_CANONICAL, canonical_mesh, parse_geometry_metadata, wire_fields
from facemime.correspondence import load_correspondences
from facemime.errors import ModelError, UsageError
from facemime.fitting import fit, fit_points, fit_pose_points, mediapipe_rotation
from facemime.fitting.dense import MAX_DISTANCE, derive_dense_table, format_table, vertex_regions
from facemime.fitting.identity import choose_neutral_frames, fit_identity, visible_shape_units
from facemime.fitting.pose import (
    PoseProblem,
    UnitSet,
    euler_degrees,
    load_unit_set,
    rotate_small,
    solve_pose,
)
from facemime.landmarks import Track
from facemime.tracker import track as run_track

FLIP = np.array([1.0, -1.0, 1.0])


@pytest.fixture(scope="module")
def mesh(landmarker_path):
    return canonical_mesh(landmarker_path)


@pytest.fixture(scope="module")
def dense():
    return load_correspondences("mediapipe_candide_dense")


def synthetic(model, table, units, n, *, seed=0, noise=0.0, yaw=60.0, pitch=30.0, roll=45.0,
              sigma=None, alpha_scale=0.6):
    """Posed points at the table's vertices, with the truth that made them."""
    rng = np.random.default_rng(seed)
    angles = np.stack([rng.uniform(-yaw, yaw, n), rng.uniform(-pitch, pitch, n),
                       rng.uniform(-roll, roll, n)], axis=1)
    rotation = rotation_matrix(*np.radians(angles.T))
    lo, hi = np.maximum(units.lower, -0.3), np.minimum(units.upper, alpha_scale)
    alpha = rng.uniform(lo, np.maximum(hi, lo), (n, len(units.ids)))
    sigma = np.zeros(model.n_shape_units) if sigma is None else sigma
    full = model.full_alpha(units.ids, alpha)
    points = model.deform(sigma=sigma, alpha=full)[:, table.vertices]
    scale = rng.uniform(150, 250, n)
    t = np.column_stack([rng.uniform(200, 400, (n, 2)), rng.uniform(-20, 20, n)])
    observed = scale[:, None, None] * (points @ rotation.transpose(0, 2, 1)) * FLIP \
        + t[:, None]
    observed = observed + rng.normal(0.0, noise, observed.shape) * np.array([1, 1, 3])
    return observed, {"angles": angles, "rotation": rotation, "alpha": alpha,
                      "scale": scale, "t": t}


def no_penalty(units):
    return UnitSet(units.ids, units.lower, units.upper, np.zeros(len(units.ids)))


# -- the canonical mesh inside the .task bundle ---------------------------------------------
def test_canonical_mesh_from_the_bundle(mesh):
    """468 vertices in cm, symmetric about x = 0, eye corners where MediaPipe has them."""
    assert mesh.vertices.shape == (N_CANONICAL, 3) and mesh.uv.shape == (N_CANONICAL, 2)
    assert mesh.triangles.shape[1] == 3 and mesh.triangles.max() < N_CANONICAL
    assert len(mesh.triangles) == 898
    # the subject's left outer eye corner (263) mirrors the right (33)
    np.testing.assert_allclose(mesh.vertices[263] * [-1, 1, 1], mesh.vertices[33], atol=1e-5)
    assert mesh.vertices[263, 0] > 3.0 and mesh.vertices[1, 2] > mesh.vertices[263, 2]
    assert 10 <= len(mesh.procrustes_landmarks) == len(mesh.procrustes_weights)


def test_wire_format_reader():
    """Varints, packed floats and nested messages decode; garbage is refused."""
    inner = bytes([0x08, 0x05, 0x15]) + np.float32(0.25).tobytes()  # 1: 5, 2: 0.25f
    data = bytes([0x12, len(inner)]) + inner + bytes([0x18, 0x96, 0x01])  # 2: msg, 3: 150
    fields = list(wire_fields(data))
    assert fields[1] == (3, 0, 150) and fields[0][:2] == (2, 2)
    assert list(wire_fields(fields[0][2]))[0] == (1, 0, 5)
    with pytest.raises(ValueError, match="runs past"):
        list(wire_fields(bytes([0x12, 0x05, 0x01])))
    with pytest.raises(ValueError, match="468 vertices"):
        parse_geometry_metadata(data)


def test_canonical_mesh_errors(tmp_path):
    with pytest.raises(ModelError, match="cannot read"):
        canonical_mesh(tmp_path / "missing.task")
    bad = tmp_path / "bad.task"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="cannot read"):
        canonical_mesh(bad)


# -- the dense table ------------------------------------------------------------------------
def test_dense_table_is_its_derivation(candide, mesh, dense):
    """The shipped file is exactly what the derivation writes, and keeps the report's 24."""
    derived = derive_dense_table(candide, mesh)
    np.testing.assert_array_equal(derived.vertices, dense.vertices)
    np.testing.assert_array_equal(derived.landmarks, dense.landmarks)
    assert derived.labels == dense.labels
    paper = load_correspondences("mediapipe_candide_paper")
    pairs = set(zip(dense.vertices.tolist(), dense.landmarks.tolist(), strict=True))
    assert set(zip(paper.vertices.tolist(), paper.landmarks.tolist(), strict=True)) <= pairs
    assert 70 <= len(dense) <= 113
    text = format_table(derived, "header")
    assert text.count("\n") == len(derived) + 2


def test_dense_table_is_mirror_symmetric(candide, mesh, dense):
    """A vertex's mirror image takes the mirror landmark; midline vertices take midline ones."""
    v, c = candide.vertices, mesh.vertices
    pairs = dict(zip(dense.vertices.tolist(), dense.landmarks.tolist(), strict=True))
    regions = vertex_regions(candide)
    checked = 0
    for vertex, landmark in pairs.items():
        mirror = [u for u in np.flatnonzero(np.linalg.norm(v - v[vertex] * [-1, 1, 1], axis=1)
                                            < 1e-9) if regions[u] == regions[vertex]]
        if not mirror or mirror[0] not in pairs:
            continue
        mirror_landmark = int(np.argmin(np.linalg.norm(c - c[landmark] * [-1, 1, 1], axis=1)))
        assert pairs[mirror[0]] == mirror_landmark, (vertex, landmark)
        checked += 1
    assert checked >= len(dense) - 6


def test_dense_regions_follow_the_action_units(candide, dense):
    """Lids and lips are told apart by what CANDIDE's units do to the vertices."""
    regions = dict(zip(range(candide.n_vertices), vertex_regions(candide), strict=True))
    assert regions[21] == regions[54] == "upper_lid"  # moved down by eyes closed
    assert regions[22] == regions[55] == "lower_lid"
    assert regions[87] == "upper_lip" and regions[40] == "lower_lip"  # closed mouth: coincide
    assert regions[88] == regions[89] == "lip_corners"
    pairs = dict(zip(dense.vertices.tolist(), dense.landmarks.tolist(), strict=True))
    assert pairs[87] == 13 and pairs[40] == 14  # MediaPipe's inner lips, upper and lower
    assert MAX_DISTANCE <= 0.1


# -- the Gauss-Newton fit -----------------------------------------------------------------
@pytest.mark.parametrize("unit_ids", [("AUV0", "AUV11", "AUV2", "AUV3", "AUV14", "AUV5"),
                                      None])
def test_noise_free_pose_and_units_recovered(candide, dense, unit_ids):
    """Exact points give back pose and every unit (no penalty), from a start 5 deg off."""
    units = load_unit_set()
    units = no_penalty(units if unit_ids is None else units.subset(unit_ids))
    observed, truth = synthetic(candide, dense, units, 200, seed=3)
    problem = PoseProblem.build(candide, dense.vertices, np.zeros(candide.n_shape_units), units)
    rng = np.random.default_rng(4)
    start = rotate_small(np.radians(rng.normal(0, 5, (200, 3))), truth["rotation"])
    result = solve_pose(observed, problem, start, iterations=40, tolerance=1e-14)
    np.testing.assert_allclose(euler_degrees(result.rotation), truth["angles"], atol=1e-6)
    np.testing.assert_allclose(result.actions, truth["alpha"], atol=1e-6)
    np.testing.assert_allclose(result.scale, truth["scale"], rtol=1e-8)
    np.testing.assert_allclose(result.translation, truth["t"], atol=1e-5)
    assert result.residual.max() < 1e-6


def test_noisy_pose_within_bounds(candide, dense):
    """0.5 px of noise on a face about 200 px across: pose within 1 degree, scale 1%."""
    units = load_unit_set()
    observed, truth = synthetic(candide, dense, units, 300, seed=5, noise=0.5)
    problem = PoseProblem.build(candide, dense.vertices, np.zeros(candide.n_shape_units), units)
    start = rotate_small(np.radians(np.random.default_rng(6).normal(0, 5, (300, 3))),
                         truth["rotation"])
    result = solve_pose(observed, problem, start)
    error = np.abs(euler_degrees(result.rotation) - truth["angles"])
    assert np.percentile(error, 95, axis=0).max() < 1.0, np.percentile(error, 95, axis=0)
    assert np.percentile(np.abs(result.scale / truth["scale"] - 1), 95) < 0.01
    assert np.all(result.actions >= units.lower - 1e-9)
    assert np.all(result.actions <= units.upper + 1e-9)
    # Without the penalties the fit is the least-squares optimum: nearer the noisy points
    # than the truth that made them.
    free = solve_pose(observed, PoseProblem.build(candide, dense.vertices,
                                                  np.zeros(candide.n_shape_units),
                                                  no_penalty(units)), start)
    assert np.median(free.residual) < 0.75  # sqrt(2) x 0.5 px: the noise in x and y


def test_bounds_are_kept(candide, dense):
    """A unit pushed past its bound by the data stops at the bound."""
    units = no_penalty(load_unit_set().subset(("AUV11", "AUV0")))
    tight = UnitSet(units.ids, np.array([0.0, 0.0]), np.array([0.2, 1.0]), np.zeros(2))
    observed, truth = synthetic(candide, dense, units, 20, seed=7, yaw=10, pitch=10, roll=10)
    truth_jaw = truth["alpha"][:, 0]
    problem = PoseProblem.build(candide, dense.vertices, np.zeros(candide.n_shape_units), tight)
    result = solve_pose(observed, problem, truth["rotation"])
    assert np.all(result.actions[:, 0] <= 0.2 + 1e-9)
    over = truth_jaw > 0.25
    assert over.any() and np.allclose(result.actions[over, 0], 0.2)


def test_paper_method_error_grows_with_yaw_pose_does_not(candide, dense):
    """Same faces, turned more and more: the report's 2D method's action-unit error grows
    with yaw, the pose method's stays small (the table in docs/performance.md)."""
    units = load_unit_set().subset(("AUV0", "AUV11", "AUV2", "AUV3", "AUV14", "AUV5"))
    paper = load_correspondences("mediapipe_candide_paper")
    rows = paper.rows_of(tuple(paper.vertices))
    where = {int(v): i for i, v in enumerate(dense.vertices)}
    paper_rows = np.array([where[int(v)] for v in paper.vertices])
    errors = {}
    for yaw in (0.0, 20.0, 40.0):
        observed, truth = synthetic(candide, dense, no_penalty(units), 60, seed=8, noise=0.3,
                                    yaw=1e-9, pitch=1e-9, roll=1e-9)
        rotation = rotation_matrix(np.radians(yaw), 0.0, 0.0)
        # re-pose the same faces at this yaw
        full = candide.full_alpha(units.ids, truth["alpha"])
        points = candide.deform(alpha=full)[:, dense.vertices]
        observed = truth["scale"][:, None, None] * (points @ rotation.T) * FLIP \
            + truth["t"][:, None]
        observed += np.random.default_rng(9).normal(0, 0.3, observed.shape)
        pose = fit_pose_points(observed, candide, correspondences=dense, units=units,
                               neutral_frames=[0], smoothing="none",
                               rotation=np.broadcast_to(rotation, (60, 3, 3)))
        flat = fit_points(observed[:, paper_rows[rows], :2], candide, neutral_frame=0)
        true_rel = truth["alpha"] - truth["alpha"][0]
        errors[yaw] = (np.abs((pose.actions - pose.actions[0]) - true_rel).mean(),
                       np.abs((flat.actions - flat.actions[0]) - true_rel).mean())
    assert errors[40.0][1] > 2 * errors[0.0][1], errors
    assert errors[40.0][0] < 0.5 * errors[40.0][1], errors
    assert errors[40.0][0] < 2 * errors[0.0][0] + 0.02, errors


# -- identity from several frames -----------------------------------------------------------
def test_identity_from_several_frames(candide, dense):
    """Shape units fitted jointly on five posed neutral frames come back closely."""
    rng = np.random.default_rng(11)
    keep = visible_shape_units(candide, dense.vertices)
    sigma = np.zeros(candide.n_shape_units)
    sigma[keep] = rng.uniform(-0.3, 0.3, keep.sum())
    empty = UnitSet((), np.zeros(0), np.zeros(0), np.zeros(0))
    observed, truth = synthetic(candide, dense, empty, 5, seed=12, yaw=10, pitch=10, roll=10,
                                sigma=sigma, noise=0.3)
    start = rotate_small(np.radians(rng.normal(0, 3, (5, 3))), truth["rotation"])
    fitted, poses = fit_identity(observed, candide, dense.vertices, start, rounds=6)
    assert np.abs(fitted - sigma)[keep].max() < 0.08, np.abs(fitted - sigma)
    np.testing.assert_allclose(poses.scale, truth["scale"], rtol=0.01)


def test_choose_neutral_frames_apart_and_frontal():
    n = 40
    success = np.ones(n, bool)
    success[5] = False
    blend = np.full((n, 52), 0.2)
    blend[[3, 4, 5, 20, 30], 1:] = 0.0  # least expression (5 has no face)
    transform = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    turned = rotation_matrix(np.radians(30.0), 0.0, 0.0)
    transform[30, :3, :3] = turned  # not frontal
    names = ("_neutral",) + tuple(f"s{i}" for i in range(51))
    chosen = choose_neutral_frames(success, blend, names, transform, count=3, min_gap=5)
    assert chosen[0] == 3 and 20 in chosen.tolist() and 4 not in chosen.tolist()
    assert 30 not in chosen.tolist() and 5 not in chosen.tolist()
    assert len(chosen) == 3 and np.min(np.diff(np.sort(chosen))) >= 5


def test_mediapipe_rotation():
    """Rotation parts of the matrices, made orthonormal; identity where missing."""
    r = rotation_matrix(np.radians(20.0), np.radians(-10.0), np.radians(5.0))
    m = np.full((3, 4, 4), np.nan)
    m[0] = np.eye(4)
    m[0, :3, :3] = 1.02 * r  # a little scale
    m[2] = np.eye(4)
    out = mediapipe_rotation(m)
    np.testing.assert_allclose(out[0], r, atol=1e-12)
    np.testing.assert_allclose(out[1], np.eye(3))
    np.testing.assert_allclose(euler_degrees(out[0]), [20.0, -10.0, 5.0], atol=1e-9)


# -- fit() on tracks ------------------------------------------------------------------------
def synthetic_track(model, dense, n=30, seed=13):
    """A track whose landmarks at the dense table are a posed, moving CANDIDE."""
    units = load_unit_set().subset(("AUV11", "AUV0"))
    observed, truth = synthetic(model, dense, no_penalty(units), n, seed=seed, yaw=25,
                                pitch=10, roll=10)
    truth["alpha"][0] = 0.0
    full = model.full_alpha(units.ids, truth["alpha"])
    points = model.deform(alpha=full)[:, dense.vertices]
    observed = truth["scale"][:, None, None] * (points @ truth["rotation"].transpose(0, 2, 1)) \
        * FLIP + truth["t"][:, None]
    landmarks = np.zeros((n, 478, 3), np.float32)
    landmarks[:, dense.landmarks] = observed * np.array([1, 1, -1])
    transform = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    transform[:, :3, :3] = truth["rotation"]
    blend = np.full((n, 52), 0.3, np.float32)
    blend[0] = 0.0
    track = Track(landmarks=landmarks, success=np.ones(n, bool), blendshapes=blend,
                  blendshape_names=("_neutral",) + tuple(f"b{i}" for i in range(51)),
                  transform=transform.astype(np.float32), time=np.arange(n) / 25.0,
                  fps=25.0, width=1000, height=1000, source="synthetic.mp4", mode="video")
    return track, truth, units


def test_fit_pose_method_on_a_track(candide, dense):
    """fit(): the default method is pose; PERF fields, conventions and a save round trip."""
    track, truth, units = synthetic_track(candide, dense)
    perf = fit(track, candide, action_units=units.ids, smoothing="none", neutral_frame=0)
    assert perf.method == "pose" and perf.translation.shape == (30, 3)
    np.testing.assert_allclose(perf.rotation, truth["angles"], atol=0.05)
    np.testing.assert_allclose(perf.actions, truth["alpha"], atol=0.01)
    np.testing.assert_allclose(perf.translation[:, :2], truth["t"][:, :2], atol=0.5)
    depth = 1000 * 500.0 / 640 * 90.0 / 0.94 / truth["scale"]  # focal 500 px at 640 px wide
    np.testing.assert_allclose(perf.translation[:, 2], depth, rtol=0.01)
    assert (perf.confidence > 0.95).all() and not perf.low_confidence.any()
    auto = fit(track, candide, action_units=units.ids)
    assert auto.extra["smoothing"]["mode"] == "offline"
    # half a second apart at 25 fps: three fit in 30 frames
    assert len(auto.neutral_frames) == 3 and np.diff(sorted(auto.neutral_frames)).min() >= 12
    turned = np.abs(truth["angles"][list(auto.neutral_frames), :2]).max(axis=1)
    assert (turned <= np.quantile(np.abs(truth["angles"][:, :2]).max(axis=1), 0.5)).all()


def test_fit_pose_errors(candide, dense):
    track, _, _ = synthetic_track(candide, dense, n=5)
    with pytest.raises(UsageError, match="smoothing is part of the pose method"):
        fit(track, candide, method="paper", smoothing="offline")
    with pytest.raises(UsageError, match="AUV99"):
        fit(track, candide, action_units=["AUV99"])
    with pytest.raises(UsageError, match="out of range"):
        fit(track, candide, neutral_frame=9)
    with pytest.raises(UsageError, match="move none of the"):
        fit(track, candide, action_units=["FAP18"])  # depress_chin: no point on it


def test_fit_pose_real_video(candide):
    """default.wmv: every frame fitted, residual under 5% of the eye-corner distance on
    at least 95% of them, five neutral frames, smoothing lowers the jitter."""
    track = run_track(shared_file("data", "videos", "default.wmv"))
    perf = fit(track, candide)
    assert perf.n_fitted == 288 and len(perf.neutral_frames) == 5
    q = perf.normalised_residual()[perf.success]
    assert np.mean(q < 0.05) >= 0.95, np.mean(q < 0.05)
    yaw, pitch, roll = np.nanpercentile(np.abs(perf.rotation), 95, axis=0)
    assert yaw < 20 and pitch < 25 and roll < 15  # a frontal talking head
    jitter = perf.extra["smoothing"]["jitter"]
    assert np.nanmean(jitter["smoothed"][7:]) < np.nanmean(jitter["raw"][7:])


def test_animation_eases_over_low_confidence_frames(candide, dense):
    """A frame fitted badly (its points scrambled) is marked, and the driver's relative
    action units pass over it in a straight line instead of jumping."""
    from facemime.retarget import ease_over, relative_actions

    track, _, units = synthetic_track(candide, dense, n=12, seed=21)
    landmarks = track.landmarks.copy()
    rows = dense.landmarks
    landmarks[6, rows] = landmarks[6, rows[::-1]]  # nonsense: every point somewhere else
    bad = Track(landmarks=landmarks, success=track.success, blendshapes=track.blendshapes,
                blendshape_names=track.blendshape_names, transform=track.transform,
                time=track.time, fps=track.fps, width=track.width, height=track.height,
                source=track.source)
    perf = fit(bad, candide, action_units=units.ids, smoothing="none", neutral_frame=0)
    assert perf.low_confidence.tolist() == [i == 6 for i in range(12)]
    eased = relative_actions(perf)
    raw = perf.actions - perf.actions[0]
    np.testing.assert_allclose(eased[6], 0.5 * (raw[5] + raw[7]), atol=1e-12)
    np.testing.assert_array_equal(np.delete(eased, 6, axis=0), np.delete(raw, 6, axis=0))
    edge = ease_over(np.arange(4.0)[:, None], np.array([True, False, False, True]))
    np.testing.assert_array_equal(edge[:, 0], [1.0, 1.0, 2.0, 2.0])
