"""A neutral to trust: rest frames region by region, the neutral reference, --neutral-from.

Synthetic clips whose neutral frames are known (MediaPipe-like blendshapes with a
person's own resting offsets, and landmarks whose lips, lids and brows move with them;
CANDIDE-3 posed and projected for the fits) are given to the estimator and must come
back; the real clips of ../shared are checked against bounds measured on them
(``python tests/test_neutral.py`` prints the figures of docs/performance.md).
"""

from __future__ import annotations

import json
import logging
import re

import numpy as np
import pytest
from PIL import Image

from conftest import one_error_line, shared_file
from facemime.cli import main
from facemime.errors import DataError, InputError, UsageError
from facemime.fitting import fit, neutral_recording
from facemime.fitting.correspondence import load_correspondences
from facemime.fitting.dense import load_regions
from facemime.fitting.neutral import (
    LANDMARK_CUES,
    estimate_neutral,
    given_neutral,
    landmark_cues,
    load_region_table,
    neutral_cues,
    neutrality_problems,
    occluded_frames,
    reference_actions,
    region_scores,
    region_table_from_data,
    spaced_best,
)
from facemime.fitting.pose import load_unit_set
from facemime.model.candide import rotation_matrix
from facemime.performance import Performance, RegionNeutrality
from facemime.performance.series import relative_actions
from facemime.tracking.track import Track

#: MediaPipe FaceLandmarker's 52 blendshapes, in its order.
NAMES = (
    "_neutral", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft",
    "browOuterUpRight", "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft",
    "eyeBlinkRight", "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight",
    "eyeLookOutLeft", "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft",
    "eyeSquintRight", "eyeWideLeft", "eyeWideRight", "jawForward", "jawLeft", "jawOpen",
    "jawRight", "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft",
    "mouthFrownRight", "mouthFunnel", "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthPressLeft", "mouthPressRight", "mouthPucker", "mouthRight", "mouthRollLower",
    "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight",
    "mouthStretchLeft", "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    "noseSneerLeft", "noseSneerRight")
FLIP = np.array([1.0, -1.0, 1.0])


def _b(name: str) -> int:
    return NAMES.index(name)


def expression_scores_of(n, rng, *, jaw, smile, blink, brow):
    """(n, 52) blendshapes of a person who rests with a squint of 0.45, lowered brows 0.3
    and looks about (gaze 0.3 to 0.6: no expression), with 0.02 of noise."""
    b = rng.uniform(0.0, 0.02, (n, len(NAMES)))
    b[:, _b("_neutral")] = 0.0
    for k, name in enumerate(NAMES):
        if name.startswith("eyeLook"):
            b[:, k] = rng.uniform(0.3, 0.6, n)
    b[:, _b("eyeSquintLeft")] += 0.45 + 0.2 * blink
    b[:, _b("eyeSquintRight")] += 0.45 + 0.2 * blink
    b[:, _b("browDownLeft")] += 0.3
    b[:, _b("browDownRight")] += 0.3
    b[:, _b("jawOpen")] += 0.6 * jaw
    b[:, _b("mouthLowerDownLeft")] += 0.3 * jaw
    b[:, _b("mouthSmileLeft")] += 0.8 * smile
    b[:, _b("mouthSmileRight")] += 0.8 * smile
    b[:, _b("eyeBlinkLeft")] += 0.05 + 0.85 * blink
    b[:, _b("eyeBlinkRight")] += 0.05 + 0.85 * blink
    b[:, _b("browInnerUp")] += 0.6 * brow
    b[:, _b("browOuterUpLeft")] += 0.5 * brow
    b[:, _b("browOuterUpRight")] += 0.5 * brow
    return np.clip(b, 0.0, 1.0)


def face_landmarks(n, rng, *, jaw, smile, blink, brow, noise=0.1):
    """(n, 478, 3) landmarks of a face 100 px between the outer eye corners whose lips,
    chin, lids and brows move with the expression (only the cues' landmarks are set)."""
    p = np.zeros((n, 478, 3))
    one = np.ones(n)
    place = {33: (-50, 0), 133: (-20, 0), 362: (20, 0), 263: (50, 0),
             1: (0, 40), 105: (-35, -25), 334: (35, -25), 13: (0, 75)}
    for k, (x, y) in place.items():
        p[:, k, 0], p[:, k, 1] = x * one, y * one
    for k in (105, 334):
        p[:, k, 1] -= 10 * brow
    for up, low, x in ((159, 145, -35), (386, 374, 35)):
        p[:, up, 0] = p[:, low, 0] = x
        p[:, up, 1], p[:, low, 1] = -5 * (1 - blink), 5 * (1 - blink)
    p[:, 14, 1] = 75.3 + 12 * jaw
    p[:, 152, 1] = 110 + 25 * jaw
    p[:, 61, 0], p[:, 291, 0] = -25 - 8 * smile, 25 + 8 * smile
    p[..., :2] += np.array([320.0, 240.0]) + rng.normal(0.0, noise, (n, 478, 2))
    return p


def clip(segments, *, seed=0, turned=None):
    """Blendshapes, landmarks and matrices of a clip of ``(frames, expression)`` segments.

    ``expression``: dict of ``jaw``, ``smile``, ``blink``, ``brow`` in [0, 1], a number or
    ``"talk"`` (random 0.3 to 1 per frame). ``turned``: {frame: yaw degrees}.
    """
    rng = np.random.default_rng(seed)
    amounts = {k: [] for k in ("jaw", "smile", "blink", "brow")}
    for length, expression in segments:
        for k in amounts:
            v = expression.get(k, 0.0)
            amounts[k].append(rng.uniform(0.3, 1.0, length) if v == "talk" else np.full(length, v))
    a = {k: np.concatenate(v) for k, v in amounts.items()}
    n = len(a["jaw"])
    transform = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    for frame, yaw in (turned or {}).items():
        transform[frame, :3, :3] = rotation_matrix(np.radians(yaw), 0.0, 0.0)
    return (expression_scores_of(n, rng, **a), face_landmarks(n, rng, **a), transform,
            np.ones(n, bool))


def estimate(blend, landmarks, transform, success, **options):
    return estimate_neutral(success, blend, NAMES, landmarks, transform, **options)


# -- the region table --------------------------------------------------------------------
def test_region_table():
    """Three regions; every pose unit has one; exact names beat patterns; gaze is none."""
    table = load_region_table()
    assert table.regions == ("mouth", "eyes", "brows")
    assert all(table.unit_region(u) for u in load_unit_set().ids), load_unit_set().ids
    assert table.unit_region("AUV11") == "mouth" and table.unit_region("AUV6") == "eyes"
    assert table.unit_region("AUV8") == "brows" and table.unit_region("FAP99") is None
    assert table.rule("brow_height")[1] == "brow_height"  # not the brow* row before it
    assert table.rule("mouthSmileLeft")[1:] == ("mouthSmile*", 1.0, 0.25)
    assert table.rule("eyeSquintLeft")[3] == np.inf
    assert table.rule("eyeLookInLeft") is None and table.rule("_neutral") is None
    assert {table.rule(c)[0] for c in LANDMARK_CUES} == {"mouth", "eyes", "brows"}
    row = {"region": "mouth", "cue": "jawOpen", "weight": 1, "limit": 0.2}
    bad = {
        "cues[1]: lacks weight, limit": ([row, {"region": "mouth", "cue": "jawOpen"}], {}),
        "cues[0].limit: must be a number": ([{**row, "limit": "-"}], {}),
        "units.eyes: AUV6 is in region mouth too": ([row], {"mouth": ["AUV6"],
                                                           "eyes": ["AUV6"]}),
        "units.eyes: must be an array": ([row], {"eyes": "AUV6"}),
    }
    for message, (cues, units) in bad.items():
        with pytest.raises(DataError, match="^" + re.escape(f"t.toml: {message}")):
            region_table_from_data({"cues": cues, "units": units}, "t.toml")
    small = region_table_from_data({"cues": [row], "units": {"eyes": ["AUV6"]}}, "t.toml")
    assert small.regions == ("mouth", "eyes") and small.cues == (("mouth", "jawOpen", 1.0, 0.2),)


def test_landmark_cues_measure_the_face():
    """Lip gap over the eye corners; jaw, lids and brows as fractions of the clip's median."""
    rng = np.random.default_rng(3)
    jaw = np.array([0.0, 0.0, 0.0, 1.0])
    blink = np.array([0.0, 0.0, 1.0, 0.0])
    brow = np.array([0.0, 0.0, 0.0, 1.0])
    p = face_landmarks(4, rng, jaw=jaw, smile=np.zeros(4), blink=blink, brow=brow, noise=0.0)
    cues = landmark_cues(p)
    np.testing.assert_allclose(cues[:, 0], [0.003, 0.003, 0.003, 0.123], atol=0.002)
    np.testing.assert_allclose(cues[:3, 1], 0.0, atol=0.01)  # jaw: at the median
    assert cues[3, 1] == pytest.approx(25 / 70, abs=0.01)  # chin 25 px lower
    np.testing.assert_allclose(cues[[0, 1, 3], 2], 0.0, atol=0.01)
    assert cues[2, 2] == pytest.approx(1.0, abs=0.01)  # lids shut
    assert cues[3, 3] == pytest.approx(10 / 25, abs=0.02)  # brows 10 px higher
    assert np.isnan(landmark_cues(np.full((2, 478, 3), np.nan))).all()


# -- the estimator on synthetic clips ----------------------------------------------------------
def test_neutral_stretch_is_found():
    """One stretch of rest (frames 40-45) in talk, smiles, blinks and raised brows: every
    region rests there, and so do the identity frames; the report says they are neutral."""
    blend, marks, transform, ok = clip([
        (10, {"jaw": "talk", "blink": 0.0}), (5, {"blink": 1.0, "jaw": "talk"}),
        (10, {"smile": 0.8}), (10, {"jaw": "talk", "brow": 0.7}), (5, {"blink": 1.0}),
        (6, {}), (14, {"jaw": "talk", "smile": 0.5})], seed=1)
    e = estimate(blend, marks, transform, ok, count=5, min_gap=1)
    rest = set(range(40, 46))
    assert set(e.identity.tolist()) <= rest and len(e.identity) == 5
    for region in ("mouth", "eyes", "brows"):
        assert e.report[region].ok, region
    assert set(e.rest["mouth"].tolist()) <= set(range(35, 46))  # the mouth rests in blinks
    assert not set(e.rest["eyes"].tolist()) & (set(range(10, 15)) | set(range(35, 40)))
    assert not set(e.rest["brows"].tolist()) & set(range(25, 35))
    assert e.report["face"].ok and e.report["face"].frames == tuple(e.identity.tolist())
    assert neutrality_problems(e.report) == []
    # the person's resting squint (0.45) and lowered brows (0.3) are no expression
    assert e.report["face"].scores[0] < 0.3


def test_no_fully_neutral_frame_rests_region_by_region():
    """Mouth at rest only while the eyes are shut (0-19), eyes at rest only while smiling
    (20-39): the mouth's rest comes from the first, the eyes' from the second, and the
    report says that no frame is neutral in every region."""
    blend, marks, transform, ok = clip([
        (20, {"blink": 1.0}), (20, {"smile": 0.9}), (20, {"jaw": "talk", "blink": 1.0,
                                                          "brow": 0.8})], seed=2)
    e = estimate(blend, marks, transform, ok, count=5, min_gap=3)
    assert set(e.rest["mouth"].tolist()) <= set(range(20)) and len(e.rest["mouth"]) == 5
    assert set(e.rest["eyes"].tolist()) <= set(range(20, 40)) and len(e.rest["eyes"]) == 5
    assert set(e.rest["brows"].tolist()) <= set(range(40))
    assert np.diff(np.sort(e.rest["mouth"])).min() >= 3
    assert e.report["mouth"].ok and e.report["eyes"].ok and not e.report["face"].ok
    assert set(e.identity.tolist()) <= set(range(40))  # out of rest in one region only
    [line] = neutrality_problems(e.report)
    assert line.startswith("no frame is neutral in every region")

    # Each unit's reference: its region's rest. Jaw drop 0.05, corner raise 0.01 and eyes
    # closed 0.02 at rest; a unit of no region takes the identity frames' median.
    frame = np.arange(60)
    jaw = np.where(frame >= 40, 0.5, 0.05)
    corner = np.where((frame >= 20) & (frame < 40), 0.2, 0.01)
    shut = np.where((frame < 20) | (frame >= 40), 0.9, 0.02)
    actions = np.column_stack([jaw, corner, shut, frame.astype(float)])
    ref = reference_actions(actions, ("AUV11", "FAP12", "AUV6", "FAP99"), e.rest, e.identity)
    np.testing.assert_allclose(ref[:3], [0.05, 0.01, 0.02])
    assert ref[3] == np.median(e.identity)
    # the old way, one frame for every unit, has the smile or the shut eyes in it
    single = actions[e.identity[0], :3]
    assert np.abs(single - [0.05, 0.01, 0.02]).max() > 0.15


def test_region_without_rest_is_reported():
    """A clip smiling throughout: no neutral mouth, named with its best score and cue; the
    eyes still rest; the clip's own distribution alone would have called it rest."""
    blend, marks, transform, ok = clip([(30, {"smile": 0.8}), (10, {"smile": 0.9,
                                                                     "blink": 1.0})], seed=4)
    e = estimate(blend, marks, transform, ok, count=3, min_gap=2)
    mouth = e.report["mouth"]
    assert not mouth.ok and mouth.cue.startswith("mouthSmile") and mouth.value > 0.25
    assert e.report["eyes"].ok and set(e.rest["eyes"].tolist()) <= set(range(30))
    assert mouth.scores[0] < 0.2  # relative to the clip, the smile is its rest
    lines = neutrality_problems(e.report)
    assert any(line.startswith("no neutral mouth in any frame") and "mouthSmile" in line
               and f"frame {mouth.frames[0]}" in line for line in lines), lines


def test_frontal_first_then_turned_frames_for_a_region():
    """The identity frames are frontal; a region whose only rest is turned 20 degrees takes
    it; one turned 40 degrees never."""
    blend, marks, transform, ok = clip([(20, {"jaw": "talk"}), (5, {}), (5, {}),
                                        (10, {"jaw": "talk"})], seed=5,
                                       turned={**{f: 20.0 for f in range(20, 25)},
                                               **{f: 40.0 for f in range(25, 30)}})
    e = estimate(blend, marks, transform, ok, count=5, min_gap=1)
    assert set(e.rest["mouth"].tolist()) <= set(range(20, 25)) and e.report["mouth"].ok
    assert not set(e.identity.tolist()) & set(range(20, 30))
    assert np.isinf(e.scores[25:30]).all()


def test_excluded_frames_are_never_chosen():
    blend, marks, transform, ok = clip([(10, {"jaw": "talk"}), (6, {}), (14, {"jaw": "talk"}),
                                        (6, {})], seed=6)
    first = estimate(blend, marks, transform, ok, count=3, min_gap=1)
    exclude = np.zeros(len(ok), bool)
    exclude[10:16] = True
    again = estimate(blend, marks, transform, ok, count=3, min_gap=1, exclude=exclude)
    assert set(first.identity.tolist()) & set(range(10, 16))
    assert not set(again.identity.tolist()) & set(range(10, 16))
    assert set(again.rest["mouth"].tolist()) <= set(range(30, 36))


def test_scores_are_relative_and_limits_absolute():
    """A cue's own rest in the clip (its 10th percentile) scores 0; a limit fails a frame
    however usual the cue is in the clip; unknown cues count as rest."""
    blend, marks, transform, ok = clip([(20, {})], seed=7)
    cues = neutral_cues(blend, NAMES, marks)
    scores, rest = region_scores(cues, ok)
    assert rest.all() and (scores < 0.3).all()  # noise: 0.02 on each of some 20 cues
    high = blend.copy()
    high[:, _b("eyeSquintLeft")] = 0.9  # a resting squint: no limit
    high[:, _b("eyeBlinkLeft")] = 0.7  # eyes shut all along: above the limit 0.5
    scores2, rest2 = region_scores(neutral_cues(high, NAMES, marks), ok)
    eyes = 1
    assert not rest2[:, eyes].any() and rest2[:, 0].all()
    np.testing.assert_allclose(scores2[:, eyes], scores[:, eyes], atol=0.05)
    unknown = neutral_cues(np.full_like(blend, np.nan), NAMES, None)
    s, r = region_scores(unknown, ok)
    assert (s == 0).all() and r.all()


def test_spaced_best_and_given_frames():
    score = np.array([0.3, 0.1, 0.12, 0.5, 0.11, 0.9])
    allowed = np.ones(6, bool)
    assert spaced_best(score, allowed, 3, 1).tolist() == [1, 4, 2]
    assert spaced_best(score, allowed, 3, 2).tolist() == [1, 4]
    assert spaced_best(score, allowed, 5, 1, tolerance=0.1).tolist() == [1, 4, 2]
    assert spaced_best(score, np.zeros(6, bool), 3).tolist() == []
    blend, marks, _, _ = clip([(5, {}), (5, {"smile": 0.9})], seed=8)
    given = given_neutral([7], 10, blend, NAMES, marks)
    assert all(given.rest[r].tolist() == [7] for r in ("mouth", "eyes", "brows"))
    assert not given.report["mouth"].ok and given.report["eyes"].ok


def test_occluded_frames():
    """A residual far above the clip's own, or a low confidence, marks a frame."""
    rng = np.random.default_rng(9)
    q = 0.03 + rng.normal(0.0, 0.002, 100)
    q[[10, 50]] = 0.07
    q[70] = np.nan
    conf = np.full(100, 0.8)
    conf[30] = 0.3
    marked = occluded_frames(q, conf)
    assert np.flatnonzero(marked).tolist() == [10, 30, 50]
    steady = np.full(100, 0.03)
    steady[5] = 0.045  # 1.5 times the median: above a spread of 10% of it, times 4
    steady[6] = 0.040
    assert np.flatnonzero(occluded_frames(steady, np.ones(100))).tolist() == [5]
    assert not occluded_frames(np.array([0.1, 0.2]), np.ones(2)).any()


# -- fit() with CANDIDE-3: the reference per region, occlusion -----------------------------
@pytest.fixture(scope="module")
def dense():
    return load_correspondences("mediapipe_candide_dense")


def posed_track(model, dense, alpha, unit_ids, blend, *, seed=0, noise=0.3, scramble=()):
    """A track of CANDIDE-3 doing ``alpha`` (n, K), posed near frontal and projected; the
    chin (152, not in the table) from CANDIDE's vertex 10. ``scramble``: frames whose
    mouth points (but the inner lips' midpoints) move at random, as under a hand."""
    rng = np.random.default_rng(seed)
    n = len(alpha)
    angles = rng.uniform(-4, 4, (n, 3))
    rotation = rotation_matrix(*np.radians(angles.T))
    points = model.deform(alpha=model.full_alpha(unit_ids, alpha))
    scale = 200.0 + rng.uniform(-5, 5, n)
    t = np.column_stack([500 + rng.uniform(-20, 20, (n, 2)), np.zeros(n)])
    image = scale[:, None, None] * (points @ rotation.transpose(0, 2, 1)) * FLIP + t[:, None]
    image += rng.normal(0.0, noise, image.shape)
    landmarks = np.zeros((n, 478, 3))
    landmarks[:, dense.landmarks] = image[:, dense.vertices] * np.array([1, 1, -1])
    landmarks[:, 152] = image[:, 10] * np.array([1, 1, -1])
    regions = load_regions()
    mouth = set(regions["upper_lip"] + regions["lower_lip"]) - {13, 14}
    rows = [i for i, k in enumerate(dense.landmarks) if k in mouth]
    for f in scramble:
        landmarks[f, dense.landmarks[rows], :2] += rng.normal(0.0, 12.0, (len(rows), 2))
    transform = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    transform[:, :3, :3] = rotation
    return Track(landmarks=landmarks.astype(np.float32), success=np.ones(n, bool),
                 blendshapes=blend.astype(np.float32), blendshape_names=NAMES,
                 transform=transform.astype(np.float32), time=np.arange(n) / 25.0, fps=25.0,
                 width=1000, height=1000, source="synthetic.mp4")


def test_fit_takes_each_units_reference_from_its_regions_rest(candide, dense, caplog):
    """Mouth at rest while the eyes are shut, eyes at rest while the jaw is open: relative
    to the reference, the jaw rests at 0 where the mouth is closed and the lids where the
    eyes are open, and the expression elsewhere is the truth's; the old reference (one
    frame's units) would leave one of them off by the whole expression."""
    n = 40
    units = ("AUV11", "AUV6")
    jaw = np.r_[np.zeros(20), np.random.default_rng(1).uniform(0.3, 0.6, 20)]
    shut = np.r_[np.full(20, 0.9), np.zeros(20)]
    alpha = np.column_stack([jaw, shut])
    blend = expression_scores_of(n, np.random.default_rng(2), jaw=jaw, smile=np.zeros(n),
                                 blink=shut, brow=np.zeros(n))
    track = posed_track(candide, dense, alpha, units, blend)
    with caplog.at_level(logging.WARNING, logger="facemime"):
        perf = fit(track, candide, action_units=units, smoothing="none")
    rel = relative_actions(perf)
    assert set(perf.neutrality["mouth"].frames) <= set(range(20))
    assert set(perf.neutrality["eyes"].frames) <= set(range(20, 40))
    assert np.abs(rel[:20, 0]).max() < 0.05 and np.abs(rel[20:, 1]).max() < 0.05
    np.testing.assert_allclose(rel[20:, 0], jaw[20:], atol=0.05)
    np.testing.assert_allclose(rel[:20, 1], shut[:20], atol=0.1)
    assert not perf.neutrality["face"].ok
    assert any("no frame is neutral in every region" in r.getMessage() for r in caplog.records)
    single = perf.actions - perf.actions[perf.neutral_frame]
    assert max(np.abs(single[:20, 0]).max(), np.abs(single[20:, 1]).max()) > 0.3
    # saved and read back: the reference and the report, typed
    again = Performance.from_dict(json.loads(json.dumps(perf.to_dict())))
    np.testing.assert_array_equal(again.neutral_actions, perf.neutral_actions)
    assert again.neutrality == perf.neutrality
    assert isinstance(again.neutrality["mouth"], RegionNeutrality)


def test_fit_leaves_out_occluded_frames(candide, dense):
    """Frames whose blendshapes look the most neutral but whose mouth is covered (its
    points scattered): the fit's residual gives them away and they are not chosen."""
    n = 40
    rng = np.random.default_rng(3)
    jaw = rng.uniform(0.0, 0.2, n)
    blend = expression_scores_of(n, rng, jaw=jaw, smile=np.full(n, 0.1), blink=np.zeros(n),
                                 brow=np.zeros(n))
    covered = [8, 9, 10, 30, 31]
    blend[covered] = expression_scores_of(len(covered), rng, jaw=np.zeros(5),
                                          smile=np.zeros(5), blink=np.zeros(5),
                                          brow=np.zeros(5))
    alpha = np.column_stack([jaw])
    track = posed_track(candide, dense, alpha, ("AUV11",), blend, scramble=covered)
    plain = posed_track(candide, dense, alpha, ("AUV11",), blend)
    perf = fit(track, candide, action_units=("AUV11",), smoothing="none", neutral_count=3)
    first = fit(plain, candide, action_units=("AUV11",), smoothing="none", neutral_count=3)
    assert set(first.neutral_frames) & set(covered)  # without the hand, they would be chosen
    used = set(perf.neutral_frames).union(*(r.frames for r in perf.neutrality.values()))
    assert not used & set(covered), used


def test_given_frame_and_old_files(candide, dense):
    """A given neutral frame is the reference of every unit, as before; a PERF.json written
    before the reference existed falls back to the neutral frame's units."""
    n = 12
    alpha = np.column_stack([np.linspace(0.0, 0.5, n)])
    blend = expression_scores_of(n, np.random.default_rng(4), jaw=alpha[:, 0],
                                 smile=np.zeros(n), blink=np.zeros(n), brow=np.zeros(n))
    track = posed_track(candide, dense, alpha, ("AUV11",), blend)
    perf = fit(track, candide, action_units=("AUV11",), smoothing="none", neutral_frame=4)
    np.testing.assert_allclose(perf.neutral_actions, perf.actions[4])
    assert perf.neutrality["mouth"].frames == (4,)
    doc = perf.to_dict()
    assert set(doc["neutral_actions"]) == {"AUV11"} and doc["neutrality"]["face"]["frames"] == [4]
    for key in ("neutral_actions", "neutrality"):
        del doc[key]
    old = Performance.from_dict(doc)
    assert old.neutral_actions is None and old.neutrality == {} and "neutrality" not in old.extra
    np.testing.assert_allclose(relative_actions(old), perf.actions - perf.actions[4])
    # the paper method has no reference of its own: the neutral frame's, and no new keys
    paper = fit(track, candide, method="paper", neutral_frame=4)
    assert paper.neutral_actions is None and "neutral_actions" not in paper.to_dict()


def test_neutral_from_a_performance_or_track(candide, dense, tmp_path):
    """neutral=: the recording's shape units are the identity and its reference the clip's;
    where it lacks a unit, the clip's own rest gives it; errors say what is wrong."""
    n = 30
    rng = np.random.default_rng(5)
    jaw = rng.uniform(0.0, 0.4, n)
    blend = expression_scores_of(n, rng, jaw=jaw, smile=np.zeros(n), blink=np.zeros(n),
                                 brow=np.zeros(n))
    clip_track = posed_track(candide, dense, np.column_stack([jaw]), ("AUV11",), blend)
    calm = posed_track(candide, dense, np.zeros((1, 1)), ("AUV11",), blend[:1], seed=6)
    calm = Track(**{**{k: getattr(calm, k) for k in ("landmarks", "success", "blendshapes",
                                                      "blendshape_names", "transform")},
                    "time": np.zeros(1), "fps": 0.0, "width": 1000, "height": 1000,
                    "source": "calm.png", "mode": "image"})
    units = ("AUV11", "AUV0")
    photo = fit(calm, candide, action_units=units)
    perf = fit(clip_track, candide, action_units=units, neutral=calm)
    np.testing.assert_array_equal(perf.shape_units, photo.shape_units)
    np.testing.assert_allclose(perf.neutral_actions, photo.actions[0])
    assert perf.neutral_frame_chosen == "from:calm.png" and perf.neutral_frames == ()
    saved = photo.save(tmp_path / "calm.json")
    again = fit(clip_track, candide, action_units=units, neutral=saved)
    assert again.neutral_frame_chosen == f"from:{saved}"
    np.testing.assert_allclose(again.neutral_actions, perf.neutral_actions)
    partial = fit(clip_track, candide, action_units=("AUV11", "AUV2"),
                  neutral=Performance.load(saved))
    own = fit(clip_track, candide, action_units=("AUV11", "AUV2"))
    assert partial.neutral_actions[0] == pytest.approx(photo.neutral_actions[0])
    assert partial.neutral_actions[1] == pytest.approx(
        np.median(partial.actions[list(own.neutrality["mouth"].frames), 1]), abs=1e-9)
    with pytest.raises(UsageError, match="paper method"):
        fit(clip_track, candide, method="paper", neutral=calm)
    with pytest.raises(UsageError, match="not both"):
        fit(clip_track, candide, neutral_frame=3, neutral=calm)
    with pytest.raises(InputError, match="does not exist"):
        fit(clip_track, candide, neutral=tmp_path / "missing.png")
    with pytest.raises(InputError, match="not a facemime performance"):
        (tmp_path / "bad.json").write_text("{}")
        neutral_recording(tmp_path / "bad.json", candide)


# -- real clips ----------------------------------------------------------------------------
#: The clips of the tests: file under data/videos.
CLIPS = {
    "default": "default.wmv",
    "single_face": "single_face.mp4",
    "bbaf2n": "grid/bbaf2n.mpg",
    "al_pacino": "ytc_0188_03_021_al_pacino.avi",
    "grid_swwp2s": "grid/id2_vcd_swwp2s.mpg",
}
#: Bounds on the chosen frames (identity frames; mouth rest for jaw and smile; eyes rest
#: for the blink), each frame and on average. Measured (docs/performance.md): the largest
#: single frame 0.118 jawOpen (GRID swwp2s, a closure mid-speech in its mouth rest), 0.125
#: smile (default), 0.173 blink (al_pacino); means at most 0.061, 0.051, 0.160.
FRAME_BOUND = {"jaw": 0.15, "smile": 0.2, "blink": 0.3}
MEAN_BOUND = {"jaw": 0.1, "smile": 0.1, "blink": 0.2}
#: |reference jaw drop - median jaw drop of the closed-mouth frames (lip gap < 1% of the
#: eye-corner distance)|: measured at most 0.020 on these five (before: up to 0.175,
#: GRID swwp2s).
JAW_BOUND = 0.04


@pytest.fixture(scope="module")
def real(shared_track, candide):
    """Each clip tracked once a session and fitted once (skipped if the clip is missing)."""
    cache = {}

    def get(name):
        if name not in cache:
            tracked = shared_track(CLIPS[name])
            cache[name] = (tracked, fit(tracked, candide))
        return cache[name]

    return get


def neutral_figures(tracked, perf):
    """The chosen frames' blendshapes and the reference's jaw drop against closed mouths."""
    b = tracked.blendshapes.astype(float)
    names = tracked.blendshape_names

    def score(*channels):
        return np.mean([b[:, names.index(c)] for c in channels], axis=0)

    jaw, smile = score("jawOpen"), score("mouthSmileLeft", "mouthSmileRight")
    blink = score("eyeBlinkLeft", "eyeBlinkRight")
    face = list(perf.neutral_frames) or [perf.neutral_frame]
    mouth, eyes = list(perf.neutrality["mouth"].frames), list(perf.neutrality["eyes"].frames)
    closed = tracked.success & (landmark_cues(tracked.landmarks)[:, 0] < 0.01)
    au11 = perf.action("AUV11")
    k = perf.action_unit_ids
    return {
        "jaw": np.r_[jaw[face], jaw[mouth]], "smile": np.r_[smile[face], smile[mouth]],
        "blink": np.r_[blink[face], blink[eyes]],
        "jaw_face": float(jaw[face].mean()), "smile_face": float(smile[face].mean()),
        "blink_face": float(blink[face].mean()),
        "AUV11": float(perf.reference_actions[k.index("AUV11")]),
        "AUV0": float(perf.reference_actions[k.index("AUV0")]),
        "AUV8": float(perf.reference_actions[k.index("AUV8")]),
        "closed_AUV11": float(np.median(au11[closed])), "closed": int(closed.sum()),
    }


@pytest.mark.parametrize("name", list(CLIPS))
def test_real_clip_neutral(name, real):
    """The chosen frames rest (jaw, smile, blink within the measured bounds), and the
    reference's jaw drop is that of the clip's closed mouths."""
    tracked, perf = real(name)
    f = neutral_figures(tracked, perf)
    for cue in ("jaw", "smile", "blink"):
        assert f[cue].max() < FRAME_BOUND[cue], (name, cue, f[cue])
        assert f[cue].mean() < MEAN_BOUND[cue], (name, cue, f[cue])
    assert f["closed"] >= 5
    assert abs(f["AUV11"] - f["closed_AUV11"]) < JAW_BOUND, (name, f)
    assert perf.neutrality["mouth"].ok and perf.neutrality["eyes"].ok
    assert perf.neutral_frame == perf.neutrality["face"].frames[0]


# -- the command line ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def grid_files(real, tmp_path_factory):
    """GRID swwp2s as a track file, and its frame 62 (in the closing silence) as a photo."""
    from facemime.tracking.frames import open_frames

    tracked, _ = real("grid_swwp2s")
    folder = tmp_path_factory.mktemp("neutral_cli")
    photo = folder / "rest.png"
    image = next(f.image for f in open_frames(tracked.source) if f.index == 62)
    Image.fromarray(image).save(photo)
    return tracked.save(folder / "grid.npz"), photo


@pytest.fixture
def models(candide_path, landmarker_path):
    return ["--candide", str(candide_path), "--landmarker", str(landmarker_path), "-q"]


def test_cli_neutral_from_photo_and_perf(grid_files, models, tmp_path, capsys):
    """--neutral-from PHOTO: the photo's shape units and action units; --neutral-from
    PERF.json: its shape units and its reference; recorded as from:<file>."""
    npz, photo = grid_files
    auto, calibrated, chained = (tmp_path / f"{k}.json" for k in ("auto", "photo", "perf"))
    assert main(["fit", str(npz), "-o", str(auto), *models]) == 0
    assert main(["fit", str(npz), "-o", str(calibrated), "--neutral-from", str(photo),
                 *models]) == 0
    summary = capsys.readouterr().out
    assert f"(from:{photo})" in summary
    assert main(["fit", str(npz), "-o", str(chained), "--neutral-from", str(auto), *models]) == 0
    a, p, c = (Performance.load(x) for x in (auto, calibrated, chained))
    from facemime.model.files import load_candide

    model = load_candide()
    rest = neutral_recording(photo, model, landmarker=models[3])
    np.testing.assert_allclose(p.shape_units, rest.shape_units, atol=1e-9)
    np.testing.assert_allclose(p.neutral_actions, rest.actions[0], atol=1e-9)
    assert p.neutral_frame_chosen == f"from:{photo}" and p.neutral_frames == ()
    assert np.abs(p.shape_units - a.shape_units).max() > 1e-3  # not the clip's identity
    np.testing.assert_allclose(c.shape_units, a.shape_units, atol=1e-12)
    np.testing.assert_allclose(c.neutral_actions, a.neutral_actions, atol=1e-12)
    assert c.neutral_frame_chosen == f"from:{auto}"
    # the photo rests as the clip's own rest does: the jaw's reference within the bound
    assert abs(p.neutral_actions[p.action_unit_ids.index("AUV11")]
               - a.neutral_actions[a.action_unit_ids.index("AUV11")]) < JAW_BOUND


def test_cli_animate_neutral_from(grid_files, models, tmp_path, capsys):
    npz, _ = grid_files
    perf = tmp_path / "p.json"
    assert main(["fit", str(npz), "-o", str(perf), *models]) == 0
    out = tmp_path / "still.png"
    code = main(["animate", str(npz), "--target", "self", "-o", str(out), "--still", "5",
                 "--views", "front", "--size", "64", "--renderer", "cpu", "--neutral-from",
                 str(perf), *models])
    assert code == 0, capsys.readouterr().err
    assert Image.open(out).size == (128, 64)


@pytest.mark.parametrize("case, expect", [
    ("missing", "does not exist"),
    ("paper", "paper method"),
    ("both", "not both"),
    ("animate_json", "not a PERF.json"),
])
def test_cli_neutral_from_errors(case, expect, grid_files, models, tmp_path, capsys):
    npz, photo = grid_files
    out = tmp_path / "p.json"
    args = {
        "missing": ["fit", str(npz), "-o", str(out), "--neutral-from", str(tmp_path / "no.png")],
        "paper": ["fit", str(npz), "-o", str(out), "--method", "paper", "--neutral-from",
                  str(photo)],
        "both": ["fit", str(npz), "-o", str(out), "--neutral-frame", "3", "--neutral-from",
                 str(photo)],
        "animate_json": ["animate", str(photo.with_name("x.json")), "--target", "self", "-o",
                         str(tmp_path / "a.mp4"), "--neutral-from", str(photo)],
    }[case]
    assert main([*args, *models]) == 2
    assert expect in one_error_line(capsys.readouterr().err)
    assert not out.exists()


if __name__ == "__main__":  # pragma: no cover - the figures of docs/performance.md
    from facemime.model.files import load_candide
    from facemime.tracking.tracker import track

    model = load_candide()
    for name, path in CLIPS.items():
        tracked = track(shared_file("data", "videos", *path.split("/")))
        f = neutral_figures(tracked, fit(tracked, model))
        line = (f"{name}: jawOpen {f['jaw_face']:.3f}, smile {f['smile_face']:.3f}, blink "
                f"{f['blink_face']:.3f}; chosen max {f['jaw'].max():.3f} "
                f"{f['smile'].max():.3f} {f['blink'].max():.3f}; reference AUV11 "
                f"{f['AUV11']:+.3f} (closed mouths {f['closed_AUV11']:+.3f}, {f['closed']} "
                f"frames), AUV0 {f['AUV0']:+.3f}, AUV8 {f['AUV8']:+.3f}")
        print(line)  # noqa: T201 - the figures


def test_neutral_from_refuses_a_paper_method_file(candide, shared_track, tmp_path):
    """A PERF.json fitted by the paper method has 2D shape units and paper-fitted action
    units: calibrating a pose-method fit from it is refused, naming the method."""
    from facemime.errors import InputError
    from facemime.fitting import fit

    tracked = shared_track("grid/bbaf2n.mpg")
    paper = fit(tracked, candide, method="paper").save(tmp_path / "paper.json")
    with pytest.raises(InputError, match="paper method"):
        fit(tracked, candide, neutral=paper)
