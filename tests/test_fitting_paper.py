"""Tests of the report's fitting method: :mod:`facemime.fitting`, its maths, the
neutral-frame chooser, the performance files and the correspondence tables.

Synthetic faces are made with the official CANDIDE-3 model (``candide`` fixture, skipped
without it) and projected by the library's image convention, written out here
independently of :func:`facemime.fitting.paper.rotate_points`::

    image = R(roll_img) (s [g_x, -g_y]) + t,   R(a) = [[cos a, -sin a], [sin a, cos a]]

(``roll_img`` turns towards +y, i.e. clockwise on screen; the performance's roll is
``-degrees(roll_img)``; ``t`` is where the model's origin lands in the image).

Noise study (:func:`test_noise_matches_least_squares_covariance`)
-----------------------------------------------------------------
0.5 px Gaussian noise, independent in x and y, on all 24 points of a face 200 px tall
(``s = 200 / 1.913 = 104.55`` px per model unit), 300 seeded trials of one neutral frame
and four expression frames. For ``b = M x + e``, ``e ~ N(0, sn^2 I)`` the least-squares
estimate has ``Cov(x) = sn^2 (M'M)^-1``; a coefficient is ``x_k / x_0`` (``x_0 = s``),
so by the delta method ``d coef = (d x_k - coef d x_0) / s``. The step-2 estimate of a
frame also inherits the step-1 error of ``sigma``: the fitted base shape is off by
``S d sigma``, which step 2 projects onto its own columns, so
``d alpha = G2 P2 (e_j - s S d sigma)`` with ``P2 = pinv(M2)`` (``G2`` the delta-method
row map), ``d sigma = G1 P1 e_0``. Roll: the eye line joins the means of two corners per
eye, so the perpendicular error of its direction has variance
``sn^2 (1/2 + 1/2) = sn^2`` and ``std(roll) = sn / D`` radians (``D`` the distance between the
two eye centres in pixels; 73.1 px for this face, whose SU5 widens the eyes' spacing:
``std = 0.392 deg``). A roll error ``d theta`` displaces the points by
``d theta J (p - c)``, a mirror-antisymmetric field, orthogonal to every symmetric
column (scale, t_y, the paper's shape and action units), so to first order it moves t_x
only and adds nothing to the coefficients; the observed ratios confirm it.

Predicted std (full propagation; in brackets the per-frame ``sn (M2'M2)^-1`` formula
that ignores the shape error) and the observed RMS error, seed 2024:

=============================  ================  ========
unit                           predicted         observed
=============================  ================  ========
SU1  eyebrows vertical         0.0474            0.0461
SU2  eyes vertical             0.0387            0.0380
SU3  eyes width                0.0250            0.0260
SU4  eyes height               0.0481            0.0485
SU5  eye separation            0.0241            0.0245
SU8  nose vertical             0.0349            0.0328
SU9  nose pointing up          0.1104            0.1124
SU11 mouth width               0.0354            0.0372
AUV0  upper lip raiser         0.0612 (0.0502)   0.0584
AUV11 jaw drop                 0.0191 (0.0154)   0.0190
AUV2  lip stretcher            0.0525 (0.0374)   0.0531
AUV3  brow lowerer             0.0193 (0.0183)   0.0197
AUV14 lip corner depressor     0.0341 (0.0278)   0.0329
AUV5  outer brow raiser        0.0227 (0.0191)   0.0224
roll (deg)                     0.392             0.391
=============================  ================  ========

(action units: the mean over the four expression frames; every observed/predicted
ratio lies in 0.91..1.06.) The naive per-frame formula underestimates the lip
stretcher by 29% (observed/naive 1.42): the step-1 error of SU11 (mouth width) leaks
into it.
"""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest

from facemime.data import parse_data
from facemime.errors import DataError, InputError, NoFaceError, UsageError
from facemime.export.csvfile import write_csv
from facemime.fitting import PAPER_ACTION_UNITS, fit, fit_points, paper_shape_units
from facemime.fitting.correspondence import (
    TABLES,
    correspondences_from_data,
    load_correspondences,
)
from facemime.fitting.neutral import choose_neutral_frame, expression_scores, head_angles
from facemime.fitting.paper import (
    LEFT_EYE_CORNERS,
    RIGHT_EYE_CORNERS,
    design_matrix,
    observable_units,
)
from facemime.model.candide import rotation_matrix
from facemime.performance import PERFORMANCE_FORMAT, Performance
from facemime.tracking.track import N_BLENDSHAPES, N_LANDMARKS, Track

PAPER_SHAPE_UNITS = ("SU1", "SU2", "SU3", "SU4", "SU5", "SU8", "SU9", "SU11")
# AUV6 (eyes closed) and two FAP units; every one moves table points in x/y, and
# together they are independent (checked in the test). FAP3 (open_jaw) is not usable:
# it moves none of the 24 points.
CUSTOM_UNITS = ("AUV11", "AUV6", "FAP4", "FAP53")
EXACT = 1e-8
CSV_HEADER = ["frame", "timestamp", "success", "confidence", "residual", "scale", "yaw",
              "pitch", "roll", "tx", "ty"]


@pytest.fixture(scope="module")
def table():
    """The report's 24 MediaPipe points."""
    return load_correspondences("mediapipe_candide_paper")


@pytest.fixture(scope="module")
def su_keep(candide, table):
    """(L,) bool: the shape units the paper method fits."""
    return paper_shape_units(candide, table)


# -- synthetic faces ----------------------------------------------------------------------
def project(model, sigma, alpha, scale, roll_img, translation, vertices=None):
    """(n, P, 2) image points of ``model.deform(sigma, alpha)`` posed per frame."""
    g = model.deform(sigma, alpha)
    if vertices is not None:
        g = g[..., vertices, :]
    u = scale[:, None] * g[..., 0]
    v = scale[:, None] * -g[..., 1]
    c, s = np.cos(roll_img)[:, None], np.sin(roll_img)[:, None]
    return np.stack([c * u - s * v, s * u + c * v], axis=-1) + translation[:, None, :]


def synthetic(model, su_keep, units, rng, n, *, scale=None, roll_deg=30.0):
    """Random ground truth: sigma on the fitted shape units, alpha on ``units`` (frame 0
    neutral), scale 80..130 px per unit, roll within +-``roll_deg``, translation."""
    au = [model.action_unit_index(u) for u in units]
    sigma = np.zeros(model.n_shape_units)
    sigma[su_keep] = rng.uniform(-0.5, 0.5, su_keep.sum())
    alpha = np.zeros((n, model.n_action_units))
    alpha[1:, au] = rng.uniform(-0.3, 1.0, (n - 1, len(au)))
    return {
        "sigma": sigma,
        "alpha": alpha,
        "au": au,
        "scale": rng.uniform(80.0, 130.0, n) if scale is None else np.full(n, float(scale)),
        "roll": np.radians(rng.uniform(-roll_deg, roll_deg, n)),
        "translation": rng.uniform([150.0, 100.0], [500.0, 380.0], (n, 2)),
    }


def truth_points(model, truth, vertices=None):
    """Project a :func:`synthetic` ground truth."""
    return project(model, truth["sigma"], truth["alpha"], truth["scale"], truth["roll"],
                   truth["translation"], vertices)


# -- 1. noise-free recovery ---------------------------------------------------------------
@pytest.mark.parametrize("units", [PAPER_ACTION_UNITS, CUSTOM_UNITS], ids=["paper", "custom"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_recovery_is_exact(candide, table, su_keep, units, seed):
    """Noise-free synthetic frames give back sigma, alpha, scale, roll, translation, mesh."""
    au = [candide.action_unit_index(u) for u in units]
    # observability of the chosen units: each moves table points in x/y, all independent
    moves = np.abs(candide.action_units[au][:, table.vertices, :2]).max(axis=(1, 2))
    assert (moves > 0.01).all()
    m2 = design_matrix(candide.vertices[table.vertices],
                       candide.action_units[au][:, table.vertices])
    assert np.linalg.matrix_rank(m2) == m2.shape[1]

    rng = np.random.default_rng(100 + seed)
    truth = synthetic(candide, su_keep, units, rng, n=6)
    perf = fit_points(truth_points(candide, truth, table.vertices), candide, correspondences=table,
                      action_units=units, vertices=True)

    assert perf.success.all() and perf.neutral_frame == 0
    assert perf.shape_units_fitted == PAPER_SHAPE_UNITS
    assert perf.action_unit_ids == tuple(units)
    np.testing.assert_allclose(perf.shape_units, truth["sigma"], rtol=0, atol=EXACT)
    np.testing.assert_allclose(perf.actions, truth["alpha"][:, au], rtol=0, atol=EXACT)
    np.testing.assert_allclose(perf.scale, truth["scale"], rtol=0, atol=EXACT)
    np.testing.assert_allclose(perf.rotation[:, 2], -np.degrees(truth["roll"]), rtol=0, atol=EXACT)
    np.testing.assert_array_equal(perf.rotation[:, :2], 0.0)
    np.testing.assert_allclose(perf.translation, truth["translation"], rtol=0, atol=EXACT)
    assert (perf.residual < EXACT).all()
    assert perf.vertices_2d.shape == (6, candide.n_vertices, 2)
    np.testing.assert_allclose(perf.vertices_2d, truth_points(candide, truth), rtol=0, atol=EXACT)
    outer = truth_points(candide, truth, [LEFT_EYE_CORNERS[0], RIGHT_EYE_CORNERS[0]])
    np.testing.assert_allclose(perf.eye_distance,
                               np.linalg.norm(outer[:, 0] - outer[:, 1], axis=-1), rtol=1e-12)


def test_noise_free_with_neutral_frame_elsewhere(candide, table, su_keep):
    """The shape comes from the given neutral frame; failed frames are NaN, others exact."""
    rng = np.random.default_rng(11)
    truth = synthetic(candide, su_keep, PAPER_ACTION_UNITS, rng, n=5)
    # make frame 3 the neutral one (alpha 0), frame 0 an expression
    alpha = truth["alpha"]
    alpha[[0, 3]] = alpha[[3, 0]]
    points = truth_points(candide, truth, table.vertices)
    points[1] = np.nan
    success = np.array([True, True, True, True, False])  # frame 4 has points but no face
    perf = fit_points(points, candide, correspondences=table, neutral_frame=3, success=success,
                      vertices=True)
    ok = np.array([True, False, True, True, False])
    np.testing.assert_array_equal(perf.success, ok)
    np.testing.assert_allclose(perf.shape_units, truth["sigma"], atol=EXACT, rtol=0)
    np.testing.assert_allclose(perf.actions[ok], alpha[ok][:, truth["au"]], atol=EXACT, rtol=0)
    for name in ("scale", "rotation", "translation", "actions", "residual", "eye_distance",
                 "vertices_2d"):
        assert np.isnan(getattr(perf, name)[~ok]).all(), name
    assert perf.neutral_frame == 3


def test_fit_track_matches_truth_and_picks_neutral(candide, table, su_keep):
    """``fit`` on a synthetic Track reads the table's landmarks and picks the neutral frame."""
    rng = np.random.default_rng(12)
    n = 5
    truth = synthetic(candide, su_keep, PAPER_ACTION_UNITS, rng, n=n)
    alpha = truth["alpha"]
    alpha[[0, 2]] = alpha[[2, 0]]  # frame 2 neutral
    landmarks = np.full((n, N_LANDMARKS, 3), np.nan)
    landmarks[:, table.landmarks, :2] = truth_points(candide, truth, table.vertices)
    landmarks[:, table.landmarks, 2] = 0.0
    landmarks[4] = np.nan
    names = ("_neutral",) + tuple(f"shape{i}" for i in range(1, N_BLENDSHAPES))
    blend = np.full((n, N_BLENDSHAPES), 0.2)
    blend[2] = 0.01
    blend[2, 0] = 1.0  # _neutral is high on the neutral frame and must not count
    blend[4] = np.nan
    transform = np.tile(np.eye(4), (n, 1, 1))
    transform[4] = np.nan
    success = np.array([True, True, True, True, False])
    track = Track(landmarks=landmarks, success=success, blendshapes=blend,
                  blendshape_names=names, transform=transform, time=np.arange(n) / 25.0,
                  fps=25.0, width=640, height=480, source="synthetic.mp4")
    perf = fit(track, candide, method="paper")
    assert perf.neutral_frame == 2 and perf.neutral_frame_chosen == "auto"
    np.testing.assert_array_equal(perf.success, success)
    # float32 landmarks: about 1e-5 px of rounding
    np.testing.assert_allclose(perf.shape_units, truth["sigma"], atol=1e-4, rtol=0)
    np.testing.assert_allclose(perf.actions[:4], alpha[:4][:, truth["au"]], atol=1e-4, rtol=0)
    np.testing.assert_allclose(perf.time, track.time)
    assert perf.source == {"path": "synthetic.mp4", "frames": n, "fps": 25.0, "width": 640,
                           "height": 480}
    given = fit(track, candide, method="paper", neutral_frame=2)
    assert given.neutral_frame_chosen == "given"
    np.testing.assert_allclose(given.shape_units, perf.shape_units, atol=1e-12)


# -- 2. noise ---------------------------------------------------------------------------
def predicted_std(model, table, su_keep, sigma, au, alpha, scale, sn):
    """Predicted std of the fitted shape units and, per expression frame (rows of the
    (F, K) ``alpha`` on units ``au``), of the action units: with the step-1 error carried
    into step 2 and, for comparison, per frame only. ``Cov = sn^2 (M'M)^-1`` and the delta
    method ``d coef = (d x_k - coef d s) / s``."""
    p = table.vertices
    m1 = design_matrix(model.vertices[p], model.shape_units[su_keep][:, p])
    m2 = design_matrix(model.deform(sigma)[p], model.action_units[au][:, p])
    p1, p2 = np.linalg.pinv(m1), np.linalg.pinv(m2)
    n_su = int(su_keep.sum())

    def rows(values, columns):
        g = np.zeros((len(values), columns))
        g[:, 1:1 + len(values)] = np.eye(len(values))
        g[:, 0] = -values
        return g / scale

    j_sigma = rows(sigma[su_keep], m1.shape[1]) @ p1  # d sigma per unit of e_0
    su = sn * np.sqrt((j_sigma ** 2).sum(axis=1))
    full, naive = [], []
    for values in alpha:
        j_frame = rows(values, m2.shape[1]) @ p2  # d alpha per unit of e_j
        j_neutral = -j_frame @ (scale * m1[:, 1:1 + n_su]) @ j_sigma  # ... and of e_0
        full.append(sn * np.sqrt((j_frame ** 2).sum(axis=1) + (j_neutral ** 2).sum(axis=1)))
        naive.append(sn * np.sqrt(np.diag(p2 @ p2.T))[1:-2] / scale)
    return su, np.array(full), np.array(naive)


def test_noise_matches_least_squares_covariance(candide, table, su_keep):
    """0.5 px noise, 200 px face: RMS errors within 0.5x..1.5x of the derived std (table above)."""
    sn, trials, n = 0.5, 300, 5
    height = np.ptp(candide.vertices[:, 1])
    scale = 200.0 / height
    rng = np.random.default_rng(2024)
    truth = synthetic(candide, su_keep, PAPER_ACTION_UNITS, rng, n=n, scale=scale, roll_deg=20)
    au = truth["au"]
    clean = truth_points(candide, truth, table.vertices)
    sk = truth["sigma"][su_keep]
    a = truth["alpha"][1:][:, au]
    su_pred, au_full, au_naive = predicted_std(candide, table, su_keep, truth["sigma"], au, a,
                                               scale, sn)
    left, right = table.rows_of(LEFT_EYE_CORNERS), table.rows_of(RIGHT_EYE_CORNERS)
    d = np.linalg.norm(clean[:, left].mean(axis=1) - clean[:, right].mean(axis=1), axis=-1)
    roll_pred = np.degrees(sn / d)
    np.testing.assert_allclose(d, 0.6 * scale, rtol=0.2)  # eye centres ~0.6 units apart

    err_su = np.empty((trials, sk.size))
    err_au = np.empty((trials, n - 1, len(au)))
    err_roll = np.empty((trials, n))
    for k in range(trials):
        noisy = clean + rng.normal(0.0, sn, clean.shape)
        perf = fit_points(noisy, candide, correspondences=table)
        err_su[k] = perf.shape_units[su_keep] - sk
        err_au[k] = perf.actions[1:] - a
        err_roll[k] = perf.rotation[:, 2] + np.degrees(truth["roll"])
    su_rms = np.sqrt((err_su ** 2).mean(axis=0))
    au_rms = np.sqrt((err_au ** 2).mean(axis=0))
    roll_rms = np.sqrt((err_roll ** 2).mean(axis=0))

    assert ((su_rms > 0.5 * su_pred) & (su_rms < 1.5 * su_pred)).all(), (su_rms, su_pred)
    assert ((au_rms > 0.5 * au_full) & (au_rms < 1.5 * au_full)).all(), (au_rms, au_full)
    assert ((roll_rms > 0.5 * roll_pred) & (roll_rms < 1.5 * roll_pred)).all()
    # pooled over the 1500 frames the roll is much tighter (about 2% sampling error)
    pooled = np.sqrt(np.mean((err_roll / roll_pred) ** 2))
    assert 0.9 < pooled < 1.1, pooled
    # the table in the module docstring
    np.testing.assert_allclose(su_pred, [0.0474, 0.0387, 0.0250, 0.0481, 0.0241, 0.0349,
                                         0.1104, 0.0354], atol=6e-5)
    np.testing.assert_allclose(au_full.mean(axis=0), [0.0612, 0.0191, 0.0525, 0.0193, 0.0341,
                                                      0.0227], atol=6e-5)
    np.testing.assert_allclose(roll_pred, 0.392, atol=6e-4)
    # shape error carried into step 2 matters: per-frame alone underestimates lip stretcher
    stretcher = PAPER_ACTION_UNITS.index("AUV2")
    assert (au_rms[:, stretcher] / au_naive[:, stretcher]).mean() > 1.15


# -- 3. observability -------------------------------------------------------------------
def test_paper_shape_units_and_why(candide, table, su_keep):
    """Exactly SU1-5, SU8, SU9, SU11 are fitted; each left-out unit fails for its reason."""
    fitted = tuple(u for u, k in zip(candide.shape_unit_ids, su_keep, strict=True) if k)
    assert fitted == PAPER_SHAPE_UNITS
    su = candide.shape_units
    p = table.vertices

    def unit(name):
        return su[candide.shape_unit_index(name)]

    # SU0 (head height), SU13 (chin width): move the mask, but none of the 24 points
    for name in ("SU0", "SU13"):
        assert np.abs(unit(name)[:, :2]).max() > 0.05
        np.testing.assert_array_equal(unit(name)[p], 0.0)
    # SU6 (cheeks z), SU7 (nose z-extension): z only, everywhere
    for name in ("SU6", "SU7"):
        np.testing.assert_array_equal(unit(name)[:, :2], 0.0)
    assert np.abs(unit("SU7")[:, 2]).max() > 0.05
    # SU10 (mouth vertical): every point is on brows, eyes, nose or mouth, so
    # SU1 + SU2 + SU8 + SU10 shifts all 24 points 0.1 up: a translation
    total = sum(unit(name)[p] for name in ("SU1", "SU2", "SU8", "SU10"))
    np.testing.assert_allclose(total, np.tile([0.0, 0.1, 0.0], (len(p), 1)), atol=1e-12)
    m1 = design_matrix(candide.vertices[p], su[su_keep][:, p])
    column = design_matrix(candide.vertices[p], unit("SU10")[None, p])[:, 1]
    coef, *_ = np.linalg.lstsq(m1, column, rcond=None)
    np.testing.assert_allclose(m1 @ coef, column, atol=1e-12)
    fitted_cols = {u: 1 + i for i, u in enumerate(PAPER_SHAPE_UNITS)}
    expected = np.zeros(m1.shape[1])
    expected[[fitted_cols["SU1"], fitted_cols["SU2"], fitted_cols["SU8"]]] = -1.0
    expected[-1] = -0.1  # t_y: model up is image down
    np.testing.assert_allclose(coef, expected, atol=1e-10)
    # SU12 (eyes vertical difference) is independent in M ...
    assert observable_units(su[:, p], candide.vertices[p])[candide.shape_unit_index("SU12")]
    # ... but it tilts the eye line: the left eye goes down, the right eye up
    eyes = list(LEFT_EYE_CORNERS + RIGHT_EYE_CORNERS)
    np.testing.assert_allclose(unit("SU12")[eyes, 1], [-0.1, -0.1, 0.1, 0.1])


def test_su12_is_read_as_roll(candide, table):
    """A face with SU12 and no roll is fitted with the roll its eye-line tilt implies."""
    eps = 0.4
    sigma = np.zeros(candide.n_shape_units)
    sigma[candide.shape_unit_index("SU12")] = eps
    one = np.ones(1)
    points = project(candide, sigma, None, 100.0 * one, 0.0 * one, np.array([[300.0, 200.0]]),
                     table.vertices)
    perf = fit_points(points, candide, correspondences=table)
    # eye centres (+-0.3, 0.148 -+ 0.1 eps): image angle atan2(0.2 eps, 0.6), roll is minus it
    np.testing.assert_allclose(perf.rotation[0, 2], -np.degrees(np.arctan2(0.2 * eps, 0.6)),
                               atol=1e-9)
    assert perf.shape_units[candide.shape_unit_index("SU12")] == 0.0


# -- 4. the neutral frame -------------------------------------------------------------------
def _transforms(yaw_deg, pitch_deg, roll_deg=0.0):
    yaw, pitch, roll = (np.radians(np.asarray(a, dtype=float)) for a in (yaw_deg, pitch_deg,
                                                                         roll_deg))
    yaw, pitch, roll = np.broadcast_arrays(yaw, pitch, roll)
    t = np.tile(np.eye(4), yaw.shape + (1, 1))
    t[..., :3, :3] = rotation_matrix(yaw, pitch, roll)
    t[..., :3, 3] = [1.0, -2.0, -40.0]
    return t


NAMES = ("_neutral",) + tuple(f"b{i}" for i in range(1, N_BLENDSHAPES))


def _blend(sums):
    b = np.zeros((len(sums), N_BLENDSHAPES))
    b[:, 1] = sums
    b[:, 0] = 0.9  # _neutral never counts
    return b


def test_head_angles_recover_rotation_matrix():
    """head_angles inverts rotation_matrix (R = Rz(roll) Ry(yaw) Rx(pitch)); NaN stays NaN."""
    rng = np.random.default_rng(5)
    angles = np.stack([rng.uniform(-80, 80, 50), rng.uniform(-80, 80, 50),
                       rng.uniform(-170, 170, 50)], axis=1)
    t = _transforms(angles[:, 0], angles[:, 1], angles[:, 2])
    np.testing.assert_allclose(head_angles(t), angles, atol=1e-9)
    np.testing.assert_allclose(head_angles(t.reshape(5, 10, 4, 4)), angles.reshape(5, 10, 3),
                               atol=1e-9)
    assert np.isnan(head_angles(np.full((4, 4), np.nan))).all()


def test_expression_scores_leave_out_neutral():
    """The expression score sums every blendshape but ``_neutral``."""
    b = np.arange(2 * N_BLENDSHAPES, dtype=float).reshape(2, N_BLENDSHAPES)
    np.testing.assert_allclose(expression_scores(b, NAMES), b[:, 1:].sum(axis=1))


def test_choose_neutral_frame_frontal_least_expression():
    """The frontal frame with the least expression wins; non-frontal and failed ones don't."""
    success = np.array([True, True, True, True, True])
    yaw = [0.0, 30.0, 5.0, -3.0, 2.0]
    pitch = [0.0, 0.0, -8.0, 20.0, 0.0]
    sums = [3.0, 0.0, 1.0, 0.1, 2.0]  # 1 turned, 3 pitched: 2 is the answer
    assert choose_neutral_frame(success, _blend(sums), NAMES, _transforms(yaw, pitch)) == 2
    # a failed frame is never chosen, even with a perfect score and pose
    success = np.array([True, True, False, True, True])
    assert choose_neutral_frame(success, _blend(sums), NAMES, _transforms(yaw, pitch)) == 4
    # wider cones admit the pitched frame, then the turned one
    assert choose_neutral_frame(success, _blend(sums), NAMES, _transforms(yaw, pitch),
                                max_angle_deg=25.0) == 3
    assert choose_neutral_frame(success, _blend(sums), NAMES, _transforms(yaw, pitch),
                                max_angle_deg=31.0) == 1
    # roll does not count against frontality
    assert choose_neutral_frame(np.ones(2, bool), _blend([1.0, 0.5]), NAMES,
                                _transforms([0.0, 0.0], [0.0, 0.0], [0.0, 40.0])) == 1


def test_choose_neutral_frame_falls_back():
    """No frontal frame: the least expression among the most frontal third; no scores: the
    most frontal frame; no face: ValueError."""
    yaw = [20.0, 60.0, 25.0, 50.0, 70.0, 40.0]
    sums = [2.0, 0.3, 1.0, 0.2, 0.0, 0.5]
    success = np.ones(6, bool)
    # the most frontal third is frames 0 and 2 (yaw 20 and 25)
    assert choose_neutral_frame(success, _blend(sums), NAMES, _transforms(yaw, 0.0)) == 2
    no_scores = np.full((6, N_BLENDSHAPES), np.nan)
    assert choose_neutral_frame(success, no_scores, NAMES, _transforms(yaw, 0.0)) == 0
    success[0] = False
    assert choose_neutral_frame(success, no_scores, NAMES, _transforms(yaw, 0.0)) == 2
    with pytest.raises(ValueError, match="no frame has a face"):
        choose_neutral_frame(np.zeros(6, bool), _blend(sums), NAMES, _transforms(yaw, 0.0))


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_choose_neutral_frame_without_transforms_picks_a_face():
    """Frames with a face but no transformation matrix (NaN): a frame with a face is chosen."""
    success = np.array([False, True, True])
    transform = np.full((3, 4, 4), np.nan)
    chosen = choose_neutral_frame(success, _blend([0.0, 1.0, 0.5]), NAMES, transform)
    assert success[chosen] and chosen == 2


# -- 5. performance files ------------------------------------------------------------------
@pytest.fixture(scope="module")
def performance(candide, table, su_keep):
    """A fitted synthetic performance of 7 frames, frames 2 and 5 failed."""
    rng = np.random.default_rng(21)
    truth = synthetic(candide, su_keep, PAPER_ACTION_UNITS, rng, n=7)
    points = truth_points(candide, truth, table.vertices)
    points[2] = np.nan
    success = np.ones(7, bool)
    success[[2, 5]] = False
    return fit_points(points, candide, correspondences=table, success=success, vertices=True,
                      time=np.arange(7) / 30.0,
                      source={"path": "clip.mp4", "frames": 7, "fps": 30.0, "width": 640,
                              "height": 480})


def test_files_store_the_source_name_and_find_it_beside_them(performance, candide, tmp_path):
    """PERF.json and the glTF's extras keep the driver's file name, not the folders it
    was in; the driver is then found as written or beside the PERF.json, or not at all."""
    import dataclasses

    from facemime.export.gltf import build_gltf
    from facemime.performance import find_source

    moved = dataclasses.replace(performance, source={**performance.source,
                                                     "path": str(tmp_path / "a" / "clip.mp4")})
    (tmp_path / "b").mkdir()
    saved = moved.save(tmp_path / "b" / "perf.json")
    doc = json.loads(saved.read_text("utf-8"))
    assert doc["source"]["path"] == "clip.mp4"
    assert moved.source["path"] == str(tmp_path / "a" / "clip.mp4")  # the record keeps it
    extras = build_gltf(moved, candide).document["asset"]["extras"]
    assert extras["source"]["path"] == "clip.mp4"
    loaded = Performance.load(saved)
    assert find_source(loaded.source, beside=saved) is None
    (tmp_path / "b" / "clip.mp4").write_bytes(b"x")
    assert find_source(loaded.source, beside=saved) == tmp_path / "b" / "clip.mp4"
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "clip.mp4").write_bytes(b"y")
    assert find_source(moved.source, beside=saved) == tmp_path / "a" / "clip.mp4"


def test_performance_json_round_trip(performance, tmp_path):
    """save/load keep every array (NaN where failed), ids and names; JSON has null, no NaN."""
    path = performance.save(tmp_path / "perf.json")
    text = path.read_text("utf-8")
    assert "NaN" not in text and "Infinity" not in text
    loaded = Performance.load(path)
    for name in ("time", "success", "scale", "rotation", "translation", "actions", "residual",
                 "eye_distance", "shape_units", "vertices_2d"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(performance, name),
                                      err_msg=name)
    failed = ~performance.success
    assert failed.tolist() == [False, False, True, False, False, True, False]
    assert np.isnan(loaded.actions[failed]).all() and np.isnan(loaded.vertices_2d[failed]).all()
    for name in ("shape_unit_ids", "shape_unit_names", "shape_units_fitted", "action_unit_ids",
                 "action_unit_names", "source", "model", "method", "neutral_frame",
                 "neutral_frame_chosen"):
        assert getattr(loaded, name) == getattr(performance, name), name
    assert loaded.extra == {}
    np.testing.assert_array_equal(loaded.action("auv11"), performance.actions[:, 1])

    doc = json.loads(text)
    frames = doc["frames"]
    for i in (2, 5):
        assert frames["success"][i] is False
        for name in ("scale", "residual", "eye_distance"):
            assert frames[name][i] is None, name
        assert frames["rotation"][i] == [None] * 3
        assert frames["translation"][i] == [None] * 2
        assert frames["actions"][i] == [None] * 6
    assert frames["time"][2] == pytest.approx(2 / 30.0)


def test_performance_json_schema(performance, candide, tmp_path):
    """The document has the keys and types of the ``facemime.performance/1`` schema."""
    doc = json.loads(performance.save(tmp_path / "p.json").read_text("utf-8"))
    n, ids = 7, list(PAPER_ACTION_UNITS)
    for key in ("format", "source", "model", "method", "neutral_frame", "shape_units",
                "shape_unit_names", "action_units", "action_unit_names", "frames"):
        assert key in doc, key
    assert doc["format"] == PERFORMANCE_FORMAT == "facemime.performance/1"
    assert set(doc["source"]) == {"path", "frames", "fps", "width", "height"}
    assert doc["model"] == {"name": "CANDIDE-3", "version": candide.version,
                            "sha256": candide.sha256}
    assert doc["method"] == "paper" and doc["neutral_frame"] == 0
    assert list(doc["shape_units"]) == list(candide.shape_unit_ids)
    assert all(isinstance(v, float) for v in doc["shape_units"].values())
    assert doc["shape_unit_names"] == dict(zip(candide.shape_unit_ids,
                                               candide.shape_unit_names, strict=True))
    assert doc["shape_units_fitted"] == list(PAPER_SHAPE_UNITS)
    assert doc["action_units"] == ids
    assert list(doc["action_unit_names"]) == ids
    assert doc["action_unit_names"]["AUV11"] == "Jaw drop (AU26/27)"
    frames = doc["frames"]
    widths = {"time": None, "success": None, "scale": None, "residual": None, "rotation": 3,
              "translation": 2, "actions": len(ids)}
    for name, width in widths.items():
        assert len(frames[name]) == n, name
        if width is not None:
            assert all(len(row) == width for row in frames[name]), name
    assert all(isinstance(v, bool) for v in frames["success"])
    assert len(frames["vertices_2d"]) == n and len(frames["vertices_2d"][0]) == 113


def test_performance_csv(performance, tmp_path):
    """The CSV has the documented header, one row a frame and empty cells on failed frames."""
    path = write_csv(tmp_path / "perf.csv", performance, layout="facemime")
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    assert rows[0] == CSV_HEADER + list(PAPER_ACTION_UNITS)
    body = rows[1:]
    assert len(body) == performance.n_frames
    p = performance
    expected = np.column_stack([p.confidence, p.residual, p.scale, p.rotation, p.translation,
                                p.actions])
    for i, row in enumerate(body):
        assert len(row) == len(rows[0])
        assert int(row[0]) == i
        assert float(row[1]) == pytest.approx(p.time[i], abs=1e-6)
        assert row[2] == str(int(p.success[i]))
        if p.success[i]:
            values = np.array([float(v) for v in row[3:]])
            np.testing.assert_allclose(values, expected[i], rtol=1e-5, atol=1e-12)
            assert row[3:] == [f"{v + 0.0:.6g}" for v in expected[i]]  # six digits
        else:  # no fit: confidence 0, every fitted value empty
            assert row[3] == "0" and row[4:] == [""] * (len(row) - 4)
    assert [r[2] for r in body] == ["1", "1", "0", "1", "1", "0", "1"]


def test_performance_load_rejects_other_files(tmp_path):
    """Performance.load raises InputError on other JSON, broken JSON, binary and missing files."""
    cases = {
        "other.json": json.dumps({"format": "facemime.track/1", "frames": {}}),
        "list.json": "[1, 2, 3]",
        "broken.json": '{"format": "facemime.performance/1", ',
        "incomplete.json": json.dumps({"format": PERFORMANCE_FORMAT, "frames": {}}),
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text, "utf-8")
    (tmp_path / "garbage.bin").write_bytes(bytes(range(256)) * 4)
    for name in [*cases, "garbage.bin", "missing.json"]:
        with pytest.raises(InputError):
            Performance.load(tmp_path / name)
    with pytest.raises(InputError, match="not a facemime performance"):
        Performance.load(tmp_path / "other.json")


# -- 6. API errors ------------------------------------------------------------------------
def test_fit_points_usage_errors(candide, table, su_keep):
    """Bad neutral frames and unknown or repeated action units raise UsageError."""
    truth = synthetic(candide, su_keep, PAPER_ACTION_UNITS, np.random.default_rng(31), n=4)
    points = truth_points(candide, truth, table.vertices)
    points[2] = np.nan
    for frame in (4, 17, -1):
        with pytest.raises(UsageError, match=rf"neutral frame {frame}\b.*out of range"):
            fit_points(points, candide, correspondences=table, neutral_frame=frame)
    with pytest.raises(UsageError, match=r"neutral frame 2 has no face"):
        fit_points(points, candide, correspondences=table, neutral_frame=2)
    with pytest.raises(UsageError, match=r"neutral frame 1 has no face"):
        fit_points(points, candide, correspondences=table, neutral_frame=1,
                   success=[True, False, False, True])
    with pytest.raises(UsageError) as info:
        fit_points(points, candide, correspondences=table, action_units=["AUV11", "AUV99"])
    message = str(info.value)
    assert "AUV99" in message and all(u in message for u in ("AUV0", "AUV11", "FAP3", "FAP64"))
    with pytest.raises(UsageError, match="twice"):
        fit_points(points, candide, correspondences=table, action_units=["AUV11", "auv11"])
    with pytest.raises(ValueError, match="points must be"):
        fit_points(points[:, :20], candide, correspondences=table)


def _empty_track(n=3):
    return Track(landmarks=np.full((n, N_LANDMARKS, 3), np.nan), success=np.zeros(n, bool),
                 blendshapes=np.full((n, N_BLENDSHAPES), np.nan), blendshape_names=NAMES,
                 transform=np.full((n, 4, 4), np.nan), time=np.arange(n) / 10.0, fps=10.0,
                 width=64, height=48, source="empty.mp4")


def test_fit_errors(candide):
    """fit: no face anywhere is NoFaceError; an unknown method or neutral frame UsageError."""
    track = _empty_track()
    with pytest.raises(NoFaceError, match="no face in any of the 3 frames"):
        fit(track, candide)
    with pytest.raises(UsageError, match="unknown fitting method 'nope'"):
        fit(track, candide, method="nope")
    face = Track(landmarks=np.zeros((1, N_LANDMARKS, 3)), success=np.ones(1, bool),
                 blendshapes=np.zeros((1, N_BLENDSHAPES)), blendshape_names=NAMES,
                 transform=np.eye(4)[None], time=np.zeros(1), fps=0.0, width=64, height=48,
                 source="one.png")
    with pytest.raises(UsageError, match="neutral_frame must be"):
        fit(face, candide, neutral_frame="first")


# -- 7. correspondence tables -------------------------------------------------------------
def test_shipped_tables(candide):
    """Both tables load with the documented sizes, ranges and left/right labels."""
    assert TABLES == ("mediapipe_candide_paper", "mediapipe_candide_dense", "dlib68_candide")
    mp, dlib = (load_correspondences(name) for name in ("mediapipe_candide_paper",
                                                        "dlib68_candide"))
    for tab, rows, landmarks in ((mp, 24, 478), (dlib, 20, 68)):
        assert len(tab) == rows and tab.name in TABLES
        assert len(set(tab.vertices.tolist())) == rows
        assert len(set(tab.landmarks.tolist())) == rows
        assert ((tab.vertices >= 0) & (tab.vertices < candide.n_vertices)).all()
        assert not np.isin(tab.vertices, candide.unused_vertices).any()
        assert ((tab.landmarks >= 0) & (tab.landmarks < landmarks)).all()
        for vertex, label in zip(tab.vertices, tab.labels, strict=True):
            assert label.strip()
            x = candide.vertices[vertex, 0]
            if label.startswith("left"):
                assert x > 0, label
            elif label.startswith("right"):
                assert x < 0, label
            else:
                assert x == 0, label
        # the eye corners the roll needs are in both
        tab.rows_of(LEFT_EYE_CORNERS + RIGHT_EYE_CORNERS)
    assert set(dlib.vertices.tolist()) <= set(mp.vertices.tolist())
    # the same point has the same label in both tables, up to the detail in brackets
    mp_label = dict(zip(mp.vertices.tolist(), mp.labels, strict=True))
    for vertex, label in zip(dlib.vertices.tolist(), dlib.labels, strict=True):
        assert mp_label[vertex].split(",")[0].split(" (")[0] == \
            label.split(",")[0].split(" (")[0], label
    with pytest.raises(KeyError, match="21"):
        dlib.rows_of((21,))
    with pytest.raises(KeyError, match="no correspondence table"):
        load_correspondences("nope")


def test_correspondences_from_data_rejects_bad_points():
    """Missing labels, bad types and repeated vertices or landmarks are DataErrors naming
    the file and the point."""
    good = parse_data('# header\npoints = [\n'
                      '  { vertex = 20, landmark = 263, label = "left eye, outer corner" },\n'
                      '  { vertex = 53, landmark = 33, label = "right eye, outer corner" },\n]\n',
                      "t.toml")
    tab = correspondences_from_data(good, "t")
    assert tab.vertices.tolist() == [20, 53] and tab.landmarks.tolist() == [263, 33]
    assert tab.labels == ("left eye, outer corner", "right eye, outer corner")
    row = {"vertex": 7, "landmark": 0, "label": "lip"}
    bad = {
        "points[2]: lacks label": {"vertex": 7, "landmark": 0},
        "points[2].label: must be a non-empty string": {**row, "label": "  "},
        "points[2]: vertex 20 is listed twice": {**row, "vertex": 20},
        "points[2]: landmark 33 is listed twice": {**row, "landmark": 33},
        "points[2].vertex: must be an integer >= 0": {**row, "vertex": "7"},
        "points[2]: has unknown where": {**row, "where": "x"},
    }
    for message, point in bad.items():
        with pytest.raises(DataError, match="^" + re.escape(f"t.toml: {message}")):
            correspondences_from_data({"points": [*good["points"], point]}, "t")
    with pytest.raises(DataError, match=r"^t\.toml: lacks points"):
        correspondences_from_data({}, "t")
