"""The pose method: canonical mesh, dense table, Gauss-Newton pose fit, identity, fit().

Synthetic ground truth: CANDIDE-3 posed with known rotation (yaw -60..60, pitch -30..30,
roll -45..45 degrees), scale, translation, shape and action units, projected by the
method's own camera (scaled orthographic), with and without noise.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import shared_file
from facemime.data import parse_data
from facemime.errors import ModelError, UsageError
from facemime.fitting import fit, fit_points, fit_pose_points, mediapipe_rotation
from facemime.fitting.correspondence import (
    correspondences_from_data,
    format_correspondences,
    load_correspondences,
)
from facemime.fitting.dense import derive_dense_table, vertex_regions
from facemime.fitting.identity import fit_identity, visible_shape_units
from facemime.fitting.neutral import estimate_neutral
from facemime.fitting.pose import (
    PoseProblem,
    UnitSet,
    euler_degrees,
    load_unit_set,
    rotate_small,
    solve_pose,
)
from facemime.model.candide import rotation_matrix
from facemime.performance import Performance
from facemime.tracking.canonical import (
    N_CANONICAL,
    canonical_mesh,
    parse_geometry_metadata,
    wire_fields,
)
from facemime.tracking.track import Track
from facemime.tracking.tracker import track as run_track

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
    text = format_correspondences(derived, "header")
    assert text.count("\n") == len(derived) + 4  # header, blank, "points = [", rows, "]"
    again = correspondences_from_data(parse_data(text, "t.toml"), "mediapipe_candide_dense")
    assert again.vertices.tolist() == derived.vertices.tolist()
    assert again.landmarks.tolist() == derived.landmarks.tolist()
    assert again.labels == derived.labels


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


def test_warm_start_from_the_last_frame(candide, dense):
    """A warm start from the previous frame's fit (the live loop's) lands as near the
    next frame's optimum as a cold start does (the fitted mask within 1e-3 model units,
    rotation within 0.02 degrees, on 0.5 px of noise) in fewer steps: at least two, where
    a cold start takes three (measured means 2.8 and 3.2). Masks, not units: "eyes
    closed" is nearly the sum of the four lid units, so along that direction only the
    penalties choose, and a stop short of the optimum there moves no vertex much."""
    units = load_unit_set()
    problem = PoseProblem.build(candide, dense.vertices, np.zeros(candide.n_shape_units), units)
    observed, truth = synthetic(candide, dense, units, 100, seed=21, noise=0.5)
    first = solve_pose(observed, problem, truth["rotation"])
    # The next frame: the head turned by about a degree, the units moved by 0.02.
    rng = np.random.default_rng(22)
    turn = rotate_small(np.radians(rng.normal(0, 1.0, (100, 3))), truth["rotation"])
    alpha = np.clip(truth["alpha"] + rng.normal(0, 0.02, truth["alpha"].shape),
                    units.lower, units.upper)
    points = candide.deform(alpha=candide.full_alpha(units.ids, alpha))[:, dense.vertices]
    following = truth["scale"][:, None, None] * (points @ turn.transpose(0, 2, 1)) * FLIP \
        + truth["t"][:, None] + rng.normal(0.0, 0.5, observed.shape) * np.array([1, 1, 3])
    cold = solve_pose(following, problem, first.rotation)
    warm = solve_pose(following, problem, first.rotation, warm=first)
    best = solve_pose(following, problem, first.rotation, iterations=60, tolerance=1e-13)
    def mask(fit):
        return candide.deform(alpha=candide.full_alpha(units.ids, fit.actions))

    for result in (warm, cold):  # measured: warm 5.6e-4 and 0.009 degrees, cold 6.3e-4, 0.005
        np.testing.assert_allclose(mask(result), mask(best), atol=1e-3)
        np.testing.assert_allclose(euler_degrees(result.rotation), euler_degrees(best.rotation),
                                   atol=0.02)
    assert cold.iterations.min() >= 3 and warm.iterations.min() >= 2
    assert warm.iterations.mean() < cold.iterations.mean() - 0.3, \
        (warm.iterations.mean(), cold.iterations.mean())
    with pytest.raises(ValueError, match="same 5 frames"):
        solve_pose(following[:5], problem, first.rotation[:5], warm=first)


def test_each_frame_is_solved_alone(candide, dense):
    """Frames are batched for speed only: a clip of more frames than the solver steps
    together (frames stopping early hand their place to later ones) fits each frame as
    it fits alone or in another order, to rounding; the warm start given is not written."""
    from facemime.fitting import pose

    units = load_unit_set()
    problem = PoseProblem.build(candide, dense.vertices, np.zeros(candide.n_shape_units), units)
    n = 2 * pose._POOL + 17
    observed, truth = synthetic(candide, dense, units, n, seed=31, noise=0.5)
    start = rotate_small(np.radians(np.random.default_rng(32).normal(0, 3, (n, 3))),
                         truth["rotation"])
    whole = solve_pose(observed, problem, start)
    assert len(set(whole.iterations)) > 1  # frames stop after different numbers of steps
    order = np.random.default_rng(33).permutation(n)
    shuffled = solve_pose(observed[order], problem, start[order])
    alone = [(solve_pose(observed[i:i + 1], problem, start[i:i + 1]), [i]) for i in (0, 70, n - 1)]
    for got, rows in [(shuffled, order), *alone]:
        np.testing.assert_array_equal(got.iterations, whole.iterations[rows])
        for name in ("rotation", "scale", "translation", "actions", "residual"):
            np.testing.assert_allclose(getattr(got, name), getattr(whole, name)[rows],
                                       rtol=1e-9, atol=1e-9)
    kept = whole.actions.copy(), whole.scale.copy(), whole.translation.copy()
    solve_pose(observed, problem, start, warm=whole)
    for before, after in zip(kept, (whole.actions, whole.scale, whole.translation), strict=True):
        np.testing.assert_array_equal(before, after)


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


REPORT_UNITS = ("AUV0", "AUV11", "AUV2", "AUV3", "AUV14", "AUV5")
YAWS = (0.0, 15.0, 30.0, 45.0, 60.0)


def yaw_table(model, dense, *, noise=0.5, n=100, seed=8):
    """Both methods on the same synthetic faces at growing yaw.

    Each row: ``n`` faces with random shape units, the report's six action units,
    yaw of +-``yaw`` (random sign), pitch within +-10 and roll within +-30 degrees, scale
    150-250 px per unit, ``noise`` px of noise (x3 in depth); the first five faces
    neutral (alpha = 0) and frontal-ish (yaw 0, pitch and roll within 5 degrees: the
    identity frames of both methods). The pose method starts 5 degrees off the truth, as
    from MediaPipe's matrix. Returns rows of ``yaw, pose angle error (median |deg| of
    yaw, pitch, roll), pose unit error, paper roll error, paper unit error`` (units:
    mean |alpha - truth| over the six).
    """
    units = load_unit_set().subset(REPORT_UNITS)
    paper = load_correspondences("mediapipe_candide_paper")
    where = {int(v): i for i, v in enumerate(dense.vertices)}
    paper_rows = np.array([where[int(v)] for v in paper.vertices])
    keep = visible_shape_units(model, dense.vertices)
    rows = []
    for yaw in YAWS:
        rng = np.random.default_rng(seed)
        sigma = np.zeros(model.n_shape_units)
        sigma[keep] = rng.uniform(-0.2, 0.2, keep.sum())
        angles = np.column_stack([yaw * rng.choice([-1.0, 1.0], n), rng.uniform(-10, 10, n),
                                  rng.uniform(-30, 30, n)])
        angles[:5] = rng.uniform(-5, 5, (5, 3))
        alpha = rng.uniform(np.maximum(units.lower, -0.3), np.minimum(units.upper, 0.6),
                            (n, len(units.ids)))
        alpha[:5] = 0.0
        rotation = rotation_matrix(*np.radians(angles.T))
        points = model.deform(sigma=sigma, alpha=model.full_alpha(units.ids, alpha))
        scale = rng.uniform(150, 250, n)
        t = np.column_stack([rng.uniform(300, 700, (n, 2)), np.zeros(n)])
        observed = scale[:, None, None] * (points[:, dense.vertices]
                                           @ rotation.transpose(0, 2, 1)) * FLIP + t[:, None]
        observed += rng.normal(0.0, noise, observed.shape) * np.array([1.0, 1.0, 3.0])
        start = rotate_small(np.radians(rng.normal(0, 5 / np.sqrt(3), (n, 3))), rotation)
        pose = fit_pose_points(observed, model, correspondences=dense, units=units,
                               neutral_frames=range(5), smoothing="none", rotation=start)
        flat = fit_points(observed[:, paper_rows, :2], model, neutral_frame=0)
        turned = slice(5, None)
        rows.append((
            yaw,
            np.median(np.abs(pose.rotation - angles)[turned], axis=0),
            float(np.abs(pose.actions - alpha)[turned].mean()),
            float(np.median(np.abs(flat.rotation[:, 2] - angles[:, 2])[turned])),
            float(np.abs(flat.actions - alpha)[turned].mean()),
        ))
    return rows


def test_paper_method_error_grows_with_yaw_pose_does_not(candide, dense):
    """Same faces, turned more and more: the report's 2D method's action-unit error grows
    with yaw, the pose method's stays small (the table in docs/performance.md)."""
    rows = {row[0]: row for row in yaw_table(candide, dense)}
    for yaw, angle_error, pose_units, _, _ in rows.values():
        assert angle_error.max() < 1.0, (yaw, angle_error)  # degrees, with 0.5 px noise
        assert pose_units < 0.05, (yaw, pose_units)
    assert rows[45.0][4] > 3 * rows[0.0][4] and rows[60.0][4] > rows[30.0][4], rows
    assert rows[45.0][2] < 0.3 * rows[45.0][4], rows
    assert rows[60.0][2] < 2.5 * rows[0.0][2], rows


# -- identity from several frames -----------------------------------------------------------
def test_identity_from_several_frames(candide, dense):
    """Shape units fitted jointly on five posed neutral frames come back closely: within
    0.08 where the image shows them; "Nose z-extension" (SU7) moves the nose only towards
    the camera, seen through the down-weighted depth and a little through the turned
    frames, and the ridge holds it nearer zero (observed error 0.17 of 0.3)."""
    rng = np.random.default_rng(11)
    keep = visible_shape_units(candide, dense.vertices)
    sigma = np.zeros(candide.n_shape_units)
    sigma[keep] = rng.uniform(-0.3, 0.3, keep.sum())
    empty = UnitSet((), np.zeros(0), np.zeros(0), np.zeros(0))
    observed, truth = synthetic(candide, dense, empty, 5, seed=12, yaw=10, pitch=10, roll=10,
                                sigma=sigma, noise=0.3)
    start = rotate_small(np.radians(rng.normal(0, 3, (5, 3))), truth["rotation"])
    fitted, poses = fit_identity(observed, candide, dense.vertices, start, rounds=6)
    error = np.abs(fitted - sigma)
    depth_only = candide.shape_unit_index("SU7")
    seen = keep.copy()
    seen[depth_only] = False
    assert error[seen].max() < 0.08, error
    assert error[depth_only] < 0.25 and abs(fitted[depth_only]) < abs(sigma[depth_only])
    np.testing.assert_allclose(poses.scale, truth["scale"], rtol=0.01)


def test_mediapipe_rotation():
    """Rotation parts of the matrices, made orthonormal; a gap takes its nearer neighbour
    (the earlier one on a tie)."""
    r = rotation_matrix(np.radians(20.0), np.radians(-10.0), np.radians(5.0))
    m = np.full((3, 4, 4), np.nan)
    m[0] = np.eye(4)
    m[0, :3, :3] = 1.02 * r  # a little scale
    m[2] = np.eye(4)
    out = mediapipe_rotation(m)
    np.testing.assert_allclose(out[0], r, atol=1e-12)
    np.testing.assert_allclose(out[1], out[0])
    np.testing.assert_allclose(out[2], np.eye(3))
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


def test_fit_pose_method_on_a_track(candide, dense, tmp_path):
    """fit(): the default method is pose; PERF fields, conventions and a save round trip."""
    track, truth, units = synthetic_track(candide, dense)
    perf = fit(track, candide, action_units=units.ids, smoothing="none", neutral_frame=0)
    assert perf.method == "pose" and perf.translation.shape == (30, 2)
    np.testing.assert_allclose(perf.rotation, truth["angles"], atol=0.05)
    np.testing.assert_allclose(perf.actions, truth["alpha"], atol=0.01)
    np.testing.assert_allclose(perf.translation[:, :2], truth["t"][:, :2], atol=0.5)
    depth = 1000 * 500.0 / 640 * 90.0 / 0.94 / truth["scale"]  # focal 500 px at 640 px wide
    np.testing.assert_allclose(perf.depth_mm, depth, rtol=0.01)
    assert (perf.confidence > 0.95).all() and not perf.low_confidence.any()
    # PERF.json keeps its schema: the depth is the third column of translation
    doc = json.loads(perf.save(tmp_path / "p.json").read_text())
    assert np.array(doc["frames"]["translation"]).shape == (30, 3)
    assert doc["camera"]["focal_px"] == pytest.approx(500.0 / 640 * track.width)
    assert doc["smoothing"] == {"mode": "none"}
    assert doc["low_confidence_threshold"] == perf.low_confidence_threshold > 0
    back = Performance.load(tmp_path / "p.json")
    np.testing.assert_array_equal(back.depth_mm, perf.depth_mm)
    np.testing.assert_array_equal(back.translation, perf.translation)
    assert back.camera == perf.camera and back.neutral_frames == perf.neutral_frames == (0,)
    assert back.extra == {}
    auto = fit(track, candide, action_units=units.ids)
    assert auto.smoothing.mode == "offline"
    # half a second apart at 25 fps: at most three fit in 30 frames; only frames at rest
    # in every region are taken (the synthetic jaw drop parts the lips of the others)
    assert 1 <= len(auto.neutral_frames) <= 3 and auto.neutrality["face"].ok
    assert np.diff(sorted(auto.neutral_frames)).min(initial=12) >= 12
    turned = np.abs(truth["angles"][list(auto.neutral_frames), :2]).max(axis=1)
    assert (turned <= np.quantile(np.abs(truth["angles"][:, :2]).max(axis=1), 0.5)).all()


def test_fit_pose_errors(candide, dense):
    track, _, _ = synthetic_track(candide, dense, n=5)
    with pytest.raises(UsageError, match="smoothing is for the pose method"):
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
    raw, smoothed = perf.smoothing.jitter_of(perf.action_unit_ids)
    assert np.nanmean(smoothed) < np.nanmean(raw)


def test_animation_eases_over_low_confidence_frames(candide, dense):
    """A frame fitted badly (its points scrambled) is marked, and the driver's relative
    action units pass over it in a straight line instead of jumping."""
    from facemime.performance.series import ease_low_confidence, ease_over, relative_actions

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
    eased = relative_actions(ease_low_confidence(perf))
    raw = perf.actions - perf.actions[0]
    np.testing.assert_allclose(eased[6], 0.5 * (raw[5] + raw[7]), atol=1e-12)
    np.testing.assert_allclose(np.delete(eased, 6, axis=0), np.delete(raw, 6, axis=0),
                               atol=1e-12)
    edge = ease_over(np.arange(4.0)[:, None], np.array([True, False, False, True]))
    np.testing.assert_array_equal(edge[:, 0], [1.0, 1.0, 2.0, 2.0])




# -- the command line -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def grid_npz(landmarker_path, tmp_path_factory):
    clip = shared_file("data", "videos", "grid", "id2_vcd_swwp2s.mpg")
    return run_track(clip, landmarker=landmarker_path).save(
        tmp_path_factory.mktemp("pose_cli") / "grid.npz")


def test_cli_fit_pose_default(grid_npz, candide_path, tmp_path, capsys):
    """'fit' uses the pose method: the summary names the neutral frames, the frames of low
    confidence and the jitter before and after smoothing; the CSV has the depth."""
    from facemime.cli import main
    from facemime.performance import Performance

    out, table = tmp_path / "PERF.json", tmp_path / "perf.csv"
    assert main(["fit", str(grid_npz), "-o", str(out), "--csv", str(table),
                 "--candide", str(candide_path), "-q"]) == 0
    summary = capsys.readouterr().out.strip()
    perf = Performance.load(out)
    assert perf.method == "pose" and perf.action_unit_ids == load_unit_set().ids
    assert "(pose method), neutral frame" in summary and "low confidence" in summary
    raw, smoothed = (float(x) for x in summary.split("action-unit jitter ")[1]
                     .split(" per frame")[0].split(" -> "))
    assert smoothed < raw
    # GRID's speaker rests in every region only in frames 59-70: one frame half a second
    # apart from the others (docs/performance.md, Identity)
    assert perf.smoothing.mode == "offline" and len(perf.neutral_frames) >= 1
    header = table.read_text(encoding="utf-8").splitlines()[0].split(",")
    assert header[11] == "depth_mm" and header[12:] == list(perf.action_unit_ids)
    causal = tmp_path / "causal.json"
    assert main(["fit", str(grid_npz), "-o", str(causal), "--smooth", "causal",
                 "--neutral-count", "1", "--candide", str(candide_path), "-q"]) == 0
    again = Performance.load(causal)
    assert again.smoothing.mode == "causal" and len(again.neutral_frames) == 1


@pytest.mark.parametrize("args, message", [
    (["--method", "paper", "--smooth", "offline"], "--smooth is for the pose method"),
    (["--neutral-count", "0"], "--neutral-count must be >= 1"),
    (["--actions", "FAP18"], "move none of the"),
])
def test_cli_fit_pose_bad_options(grid_npz, candide_path, tmp_path, capsys, args, message):
    from conftest import one_error_line
    from facemime.cli import main

    out = tmp_path / "PERF.json"
    assert main(["fit", str(grid_npz), "-o", str(out), *args, "--candide", str(candide_path),
                 "-q"]) == 2
    assert message in one_error_line(capsys.readouterr().err)
    assert not out.exists()


def test_residual_is_that_of_the_stored_mask(candide, dense):
    """The residual reported is the stored (smoothed) mask's: the unsmoothed fit is the
    least-squares optimum (no penalties here), so smoothing can only raise it; the
    confidence stays the raw fit's."""
    units = no_penalty(load_unit_set().subset(REPORT_UNITS))
    observed, truth = synthetic(candide, dense, units, 40, seed=31, noise=0.8, yaw=20,
                                pitch=10, roll=10)
    kwargs = {"units": units, "rotation": truth["rotation"], "time": np.arange(40) / 25}
    raw = fit_pose_points(observed, candide, smoothing="none", **kwargs)
    smoothed = fit_pose_points(observed, candide, smoothing="offline", **kwargs)
    assert np.all(smoothed.residual >= raw.residual - 1e-3)
    assert smoothed.residual.mean() > raw.residual.mean() + 0.01
    np.testing.assert_array_equal(smoothed.confidence, raw.confidence)


# -- conventions, the normal equations, edge cases -------------------------------------------
def test_signs_follow_the_documented_convention(candide):
    """Positive yaw turns the face to the image's right, positive pitch down, positive
    roll counter-clockwise as seen (docs/performance.md), through model_to_image."""
    from facemime.model.candide import model_to_image

    g = candide.vertices
    nose, left_eye, right_eye = 5, 20, 53

    def image(yaw=0.0, pitch=0.0, roll=0.0):
        return model_to_image(g, 100.0, np.array([yaw, pitch, roll]), np.array([300.0, 300.0]))

    rest, turned = image(), image(yaw=20.0)
    centre = lambda p: 0.5 * (p[left_eye] + p[right_eye])  # noqa: E731
    assert turned[nose, 0] - centre(turned)[0] > rest[nose, 0] - centre(rest)[0] + 5
    down = image(pitch=20.0)
    assert down[nose, 1] - centre(down)[1] > rest[nose, 1] - centre(rest)[1] + 3
    tilted = image(roll=20.0)
    # counter-clockwise on screen (y down): the subject's left eye (image right) rises
    assert tilted[left_eye, 1] < tilted[right_eye, 1] - 5
    assert rest[left_eye, 0] > rest[right_eye, 0]  # the subject's left is the image's right


def test_normal_equations_match_finite_differences(candide, dense):
    """J'WJ and J'We of the sparse assembly against a dense central-difference Jacobian."""
    from facemime.fitting.pose import _normal_equations, _State, _weights

    units = load_unit_set()
    problem = PoseProblem.build(candide, dense.vertices, np.zeros(candide.n_shape_units), units)
    rng = np.random.default_rng(41)
    n, k = 3, len(units.ids)
    rotation = rotation_matrix(*np.radians(rng.uniform(-30, 30, (3, n))))
    scale = rng.uniform(100, 200, n)
    b = rng.uniform(-0.2, 0.5, (n, k)) * scale[:, None]
    t = rng.uniform(100, 300, (n, 3))
    observed = _State(problem, rotation, scale, b, t).pred + rng.normal(0, 2, (n, len(dense), 3))
    weight = _weights(problem, rotation, rng.uniform(0.2, 1.0, len(dense)))
    hessian, gradient = _normal_equations(problem, _State(problem, rotation, scale, b, t),
                                          observed, weight)

    def predict(delta):  # parameters ordered (omega, s, t, b)
        state = _State(problem, rotate_small(delta[:, :3], rotation), scale + delta[:, 3],
                       b + delta[:, 7:], t + delta[:, 4:7])
        return state.pred.reshape(n, -1)

    p = 7 + k
    jac = np.zeros((n, 3 * len(dense), p))
    for c in range(p):
        step = np.zeros((n, p))
        step[:, c] = 1e-6
        jac[:, :, c] = (predict(step) - predict(-step)) / 2e-6
    w = weight.reshape(n, -1)
    reg = np.zeros(p)
    reg[7:] = problem.penalty * problem.size ** 2
    expected_h = np.einsum("nra,nr,nrb->nab", jac, w, jac) + np.diag(reg)
    e = observed.reshape(n, -1) - predict(np.zeros((n, p)))
    expected_g = np.einsum("nra,nr,nr->na", jac, w, e) - reg * np.c_[np.zeros((n, 7)), b]
    np.testing.assert_allclose(hessian, expected_h, rtol=1e-6, atol=1e-6 * np.abs(expected_h).max())
    np.testing.assert_allclose(gradient, expected_g, rtol=1e-6,
                               atol=1e-6 * np.abs(expected_g).max())


def test_mediapipe_rotation_reflection_and_gaps():
    """A reflected or noisy matrix gives the nearest rotation; gaps take the nearest frame's."""
    r = rotation_matrix(np.radians(15.0), np.radians(5.0), np.radians(-10.0))
    m = np.full((5, 4, 4), np.nan)
    m[1] = np.eye(4)
    m[1, :3, :3] = r + np.random.default_rng(3).normal(0, 1e-3, (3, 3))
    m[4] = np.eye(4)
    m[4, :3, :3] = r @ np.diag([1.0, 1.0, -1.0])  # a reflection
    out = mediapipe_rotation(m)
    for i in range(5):
        np.testing.assert_allclose(out[i] @ out[i].T, np.eye(3), atol=1e-12)
        assert np.linalg.det(out[i]) == pytest.approx(1.0)
    np.testing.assert_allclose(out[1], r, atol=5e-3)
    np.testing.assert_array_equal(out[0], out[1])  # nearest has a matrix: frame 1
    np.testing.assert_array_equal(out[2], out[1])
    np.testing.assert_array_equal(out[3], out[4])
    np.testing.assert_allclose(mediapipe_rotation(np.full((2, 4, 4), np.nan)),
                               np.broadcast_to(np.eye(3), (2, 3, 3)))


def test_sparse_success_saves_and_smoothing_needs_time(candide, dense, tmp_path):
    """Fitted frames with none adjacent: no jitter figure, and the file still saves.
    Without time stamps the library does not smooth (its cutoffs are in Hz)."""
    from facemime.performance import Performance

    track, _, units = synthetic_track(candide, dense, n=12, seed=23)
    success = np.zeros(12, bool)
    success[[2, 7]] = True
    sparse = Track(landmarks=np.where(success[:, None, None], track.landmarks, np.nan),
                   success=success, blendshapes=track.blendshapes,
                   blendshape_names=track.blendshape_names, transform=track.transform,
                   time=track.time, fps=track.fps, width=track.width, height=track.height,
                   source=track.source)
    perf = fit(sparse, candide, action_units=units.ids)
    assert perf.n_fitted == 2
    assert np.isnan(perf.smoothing.raw).all() and len(perf.smoothing.raw) == 7 + len(units.ids)
    again = Performance.load(perf.save(tmp_path / "sparse.json"))
    assert again.n_fitted == 2 and np.isnan(again.smoothing.raw).all()
    assert again.smoothing.channels == perf.smoothing.channels
    observed = pose_observations_of(track, dense)
    assert fit_pose_points(observed, candide, units=units).smoothing.mode == "none"
    with pytest.raises(UsageError, match="neutral_count"):
        fit(track, candide, neutral_count=0)
    with pytest.raises(ValueError, match="count"):
        estimate_neutral(track.success, track.blendshapes, track.blendshape_names,
                         track.landmarks, track.transform, count=0)


def pose_observations_of(track, table):
    from facemime.fitting import pose_observations

    return pose_observations(track.landmarks, table)


def test_unit_set_without_reasons():
    units = load_unit_set()
    bare = UnitSet(units.ids, units.lower, units.upper, units.penalty)
    assert bare.reasons == ("",) * len(units.ids)
    picked = bare.subset(("AUV11", "FAP99"))
    assert picked.ids == ("AUV11", "FAP99") and picked.upper[1] == 2.0
    with pytest.raises(ValueError, match="reasons"):
        UnitSet(units.ids, units.lower, units.upper, units.penalty, ("one",))


def test_low_confidence_eased_in_head_pose_and_export(candide, dense):
    """A marked frame's head pose and weights are eased over for animation and glTF."""
    from facemime.export.gltf import head_track, weight_track
    from facemime.performance.series import ease_low_confidence

    track, _, units = synthetic_track(candide, dense, n=12, seed=21)
    landmarks = track.landmarks.copy()
    rows = dense.landmarks
    landmarks[6, rows] = landmarks[6, rows[::-1]]
    bad = Track(landmarks=landmarks, success=track.success, blendshapes=track.blendshapes,
                blendshape_names=track.blendshape_names, transform=track.transform,
                time=track.time, fps=track.fps, width=track.width, height=track.height,
                source=track.source)
    perf = fit(bad, candide, action_units=units.ids, smoothing="none", neutral_frame=0)
    eased = ease_low_confidence(perf)
    assert eased.low_confidence[6]  # still marked
    for name in ("rotation", "translation", "actions"):
        value = getattr(eased, name)
        np.testing.assert_allclose(value[6], 0.5 * (value[5] + value[7]), atol=1e-9)
    np.testing.assert_allclose(weight_track(perf)[6], eased.actions[6])
    translation, _, _ = head_track(perf)
    np.testing.assert_allclose(translation[6], 0.5 * (translation[5] + translation[7]),
                               atol=1e-9)


def _main() -> None:  # pragma: no cover - python tests/test_pose.py
    import sys

    from facemime.model.files import load_candide

    model, table = load_candide(), load_correspondences("mediapipe_candide_dense")
    out = sys.stdout
    for noise in (0.0, 0.5):
        out.write(f"\nnoise {noise} px\n\n| yaw | pose: yaw, pitch, roll error (deg) | "
                  "pose: unit error | paper: roll error (deg) | paper: unit error |\n"
                  "|---|---|---|---|---|\n")
        for yaw, angles, pose_units, paper_roll, paper_units in yaw_table(model, table,
                                                                          noise=noise):
            out.write(f"| {yaw:.0f} | {angles[0]:.2f}, {angles[1]:.2f}, {angles[2]:.2f} | "
                      f"{pose_units:.3f} | {paper_roll:.2f} | {paper_units:.3f} |\n")


if __name__ == "__main__":  # pragma: no cover
    _main()


def test_frame_confidence_from_residual_and_view():
    """confidence = fit * view: the residual's Gaussian (0.88 at 2.5% of the eye-corner
    distance, 0.61 at 5%, 0.14 at 10%), the share of points in the frame ramped from 0 at
    half to 1 at all; 0 without a fit; and the points inside a frame counted."""
    from facemime.fitting.confidence import frame_confidence, inside_fraction

    q = np.array([0.0, 0.025, 0.05, 0.1, 0.05, 0.05, 0.05, np.nan])
    inside = np.array([1.0, 1.0, 1.0, 1.0, 0.75, 0.5, 0.2, 1.0])
    c = frame_confidence(q, inside)
    np.testing.assert_allclose(c[:4], [1.0, 0.8825, 0.6065, 0.1353], atol=1e-4)
    np.testing.assert_allclose(c[4:], [0.6065 * 0.5, 0.0, 0.0, 0.0], atol=1e-4)
    points = np.array([[[10, 10], [50, 20], [-1, 5], [30, 41]]], dtype=float)
    np.testing.assert_allclose(inside_fraction(points, 40, 40), [0.25])  # one of four in
    np.testing.assert_allclose(inside_fraction(points, 0, 0), [1.0])
