"""The independent judge: measures recovered from synthetic faces, the comparison's
figures from known relations, and one real animation tracked again."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from conftest import shared_file
from facemime import judge
from facemime.judge import (
    FaceMeasures,
    Thresholds,
    agreement,
    compare,
    face_measures,
    format_judgement,
    format_summary,
    hit_rate,
    judge_animation,
)
from facemime.tracking.track import Track


@pytest.fixture(scope="module")
def face(landmarker_path) -> np.ndarray:
    """(478, 3) MediaPipe landmarks of a real neutral face, pixels (audrey.jpg)."""
    from facemime.tracking.tracker import track

    tracked = track(shared_file("data", "images", "audrey.jpg"), landmarker=landmarker_path)
    assert tracked.success[0]
    return np.asarray(tracked.landmarks[0], dtype=np.float64)


def _axes(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The face's unit down vector and eye distance, computed here independently."""
    e = points[263, :2] - points[33, :2]
    return np.array([-e[1], e[0]]) / np.hypot(*e), float(np.hypot(*e))


def _gap(points: np.ndarray, upper: int, lower: int, down: np.ndarray) -> float:
    return float((points[lower, :2] - points[upper, :2]) @ down)


def synthetic_sequence(face: np.ndarray, closure: np.ndarray, gap: np.ndarray,
                       lift: np.ndarray, seed: int = 20240611) -> np.ndarray:
    """(n, 478, 3) frames of ``face`` with known eye closure (both eyes), inner-lip gap
    change and corner lift change (eye distances), each frame rolled, scaled and moved.

    Each upper lid point moves down by ``closure`` times its own pair's gap, so every
    pair's gap, and their mean, shrinks by the factor ``1 - closure``; the inner lips
    move apart by ``gap`` symmetrically (the lip line stays), the corners up by ``lift``.
    """
    rng = np.random.default_rng(seed)
    down, distance = _axes(face)
    frames = []
    for c, g, h in zip(closure, gap, lift, strict=True):
        p = face.copy()
        for upper, lower in (*judge.RIGHT_LIDS, *judge.LEFT_LIDS):
            p[upper, :2] += c * _gap(face, upper, lower, down) * down
        p[13, :2] -= 0.5 * g * distance * down
        p[14, :2] += 0.5 * g * distance * down
        p[list(judge.LIP_CORNERS), :2] -= h * distance * down
        roll, scale = rng.uniform(-0.5, 0.5), rng.uniform(0.5, 2.0)
        rot = np.array([[np.cos(roll), -np.sin(roll)], [np.sin(roll), np.cos(roll)]])
        p[:, :2] = scale * p[:, :2] @ rot.T + rng.uniform(-100, 100, 2)
        p[:, 2] *= scale
        frames.append(p)
    return np.stack(frames)


def _rest_first(values: np.ndarray, n_rest: int) -> np.ndarray:
    """Values with ``n_rest`` (more than half) leading zeros: the median is the rest."""
    return np.concatenate([np.zeros(n_rest), values])


def _blendshapes(n: int, **scores: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    names = ("_neutral", "jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft",
             "eyeBlinkRight", "browInnerUp")
    values = np.zeros((n, len(names)))
    for name, value in scores.items():
        values[:, names.index(name)] = value
    return values, names


def _track(points: np.ndarray, blendshapes: np.ndarray, names: tuple[str, ...],
           success: np.ndarray | None = None) -> Track:
    n = points.shape[0]
    ok = np.ones(n, bool) if success is None else success
    points = np.where(ok[:, None, None], points, np.nan)
    bs = np.full((n, 52), 0.0, np.float32)
    full_names = list(names) + [f"unused{k}" for k in range(52 - len(names))]
    bs[:, :len(names)] = blendshapes
    return Track(landmarks=points, success=ok, blendshapes=bs, blendshape_names=full_names,
                 transform=np.zeros((n, 4, 4)), time=np.arange(n) / 25.0, fps=25.0,
                 width=640, height=480, source="synthetic")


def test_measures_of_a_synthetic_face_are_recovered_exactly(face):
    """Known closure, lip gap and corner lift, under roll, scale and shift of the whole
    face, come back to rounding error, each relative to the clip's rest."""
    rng = np.random.default_rng(7)
    closure = _rest_first(rng.uniform(0.05, 1.0, 20), 21)
    gap = _rest_first(rng.uniform(0.01, 0.3, 20), 21)
    lift = _rest_first(rng.uniform(-0.05, 0.08, 20), 21)
    points = synthetic_sequence(face, closure, gap, lift)
    bs, names = _blendshapes(len(closure))
    m = face_measures(points, np.ones(len(closure), bool), bs, names)
    for got in (m.eye_closure_right, m.eye_closure_left, m.eye_closure):
        np.testing.assert_allclose(got, closure, atol=1e-9)
    np.testing.assert_allclose(m.lip_gap, gap, atol=1e-9)
    np.testing.assert_allclose(m.corner_lift, lift, atol=1e-9)
    down, distance = _axes(face)
    np.testing.assert_allclose(m.lip_gap_raw, _gap(face, 13, 14, down) / distance + gap,
                               atol=1e-9)


def test_one_eye_and_failed_frames(face):
    """Closing only the right eye moves only its closure; frames without a face are NaN
    in every measure and do not count in the rest."""
    n = 9
    closure = _rest_first(np.linspace(0.2, 1.0, 4), 5)
    points = synthetic_sequence(face, np.zeros(n), np.zeros(n), np.zeros(n))
    down, _ = _axes(face)
    for i, c in enumerate(closure):  # only the subject's right eye (image left)
        rolled_down, _ = _axes(points[i])
        for upper, lower in judge.RIGHT_LIDS:
            points[i, upper, :2] += c * _gap(points[i], upper, lower, rolled_down) * rolled_down
    ok = np.ones(n, bool)
    ok[[2, 6]] = False
    points[~ok] = 1e6  # garbage that must not leak
    bs, names = _blendshapes(n)
    m = face_measures(points, ok, bs, names)
    np.testing.assert_allclose(m.eye_closure_right[ok], closure[ok], atol=1e-9)
    np.testing.assert_allclose(m.eye_closure_left[ok], 0.0, atol=1e-9)
    np.testing.assert_allclose(m.eye_closure[ok], closure[ok] / 2, atol=1e-9)
    for name in judge.MEASURES:
        assert np.isnan(m.measure(name)[~ok]).all(), name


def test_blendshape_scores_are_summed_as_documented(face):
    n = 6
    rng = np.random.default_rng(3)
    raw = {k: rng.uniform(0, 1, n) for k in ("jawOpen", "mouthSmileLeft", "mouthSmileRight",
                                              "eyeBlinkLeft", "eyeBlinkRight", "browInnerUp")}
    bs, names = _blendshapes(n, **raw)
    points = synthetic_sequence(face, np.zeros(n), np.zeros(n), np.zeros(n))
    m = face_measures(points, np.ones(n, bool), bs, names)
    np.testing.assert_allclose(m.jaw_open, raw["jawOpen"])
    np.testing.assert_allclose(m.mouth_smile, raw["mouthSmileLeft"] + raw["mouthSmileRight"])
    np.testing.assert_allclose(m.eye_blink, raw["eyeBlinkLeft"] + raw["eyeBlinkRight"])
    np.testing.assert_allclose(m.brow_inner_up, raw["browInnerUp"])
    with pytest.raises(ValueError, match="browInnerUp"):
        face_measures(points, np.ones(n, bool), bs[:, :-1], names[:-1])


@pytest.mark.parametrize("slope, offset", [(1.0, 0.0), (0.35, 2.0), (-2.5, -1.0)])
def test_agreement_of_a_linear_relation(slope, offset):
    """y = a x + b: r = sign(a), gain = a; NaN frames in either are left out."""
    rng = np.random.default_rng(1832148575)
    x = rng.normal(0.0, 1.0, 200)
    y = slope * x + offset
    x[[3, 50]] = np.nan
    y[[7, 50, 120]] = np.nan
    a = agreement(x, y, name="m")
    assert a.n_frames == 196
    assert a.r == pytest.approx(math.copysign(1.0, slope), abs=1e-12)
    assert a.gain == pytest.approx(slope, rel=1e-12)
    assert a.target_sd == pytest.approx(abs(slope) * a.driver_sd, rel=1e-12)


def test_agreement_with_noise_matches_numpy():
    rng = np.random.default_rng(11)
    x = rng.normal(0.0, 2.0, 500)
    y = 0.6 * x + rng.normal(0.0, 1.0, 500)
    a = agreement(x, y)
    assert a.r == pytest.approx(np.corrcoef(x, y)[0, 1], rel=1e-12)
    assert a.gain == pytest.approx(np.polyfit(x, y, 1)[0], rel=1e-10)
    # r = 0.6 sd_x / sqrt(0.36 sd_x^2 + 1) = 0.77 in expectation.
    assert abs(a.r - 1.2 / math.sqrt(0.36 * 4 + 1)) < 0.05


def test_agreement_without_frames_or_variation_is_nan():
    empty = agreement(np.full(5, np.nan), np.ones(5))
    assert empty.n_frames == 0 and math.isnan(empty.r) and math.isnan(empty.gain)
    flat = agreement(np.full(10, 0.3), np.arange(10.0))
    assert flat.n_frames == 10 and math.isnan(flat.r) and math.isnan(flat.gain)
    still_target = agreement(np.arange(10.0), np.full(10, 0.2))
    assert still_target.gain == pytest.approx(0.0, abs=1e-12) and math.isnan(still_target.r)
    two = agreement(np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    assert math.isnan(two.r)


def test_hit_rate_of_a_constructed_case():
    driver = np.array([1, 1, 1, 1, 1, 0, 0, 1], bool)
    target = np.array([1, 0, 1, 1, 0, 1, 0, 1], bool)
    valid = np.array([1, 1, 1, 1, 1, 1, 1, 0], bool)  # the last frame does not count
    h = hit_rate(driver, target, valid, name="closed_eyes")
    assert (h.hits, h.n_frames) == (3, 5) and h.rate == pytest.approx(0.6)
    none = hit_rate(np.zeros(4, bool), np.ones(4, bool), np.ones(4, bool))
    assert none.n_frames == 0 and math.isnan(none.rate)


def _measures(n: int, **values: np.ndarray) -> FaceMeasures:
    fields = {f.name: np.zeros(n) for f in dataclasses.fields(FaceMeasures)}
    fields["success"] = np.ones(n, bool)
    fields["lip_gap_raw"] = np.full(n, 0.1)
    fields.update(values)
    return FaceMeasures(**fields)


def test_compare_counts_states_and_crossed_lips():
    """Closed eyes, touching lips and smiles by the documented thresholds; frames where
    either has no face count in no hit; crossed lips on the target alone."""
    n = 10
    driver = _measures(
        n,
        eye_closure=np.array([0.9, 0.9, 0.9, 0.9, 0.1, 0.1, 0.1, 0.1, 0.1, 0.9]),
        lip_gap_raw=np.array([0.01, 0.01, 0.015, 0.2, 0.2, 0.2, 0.2, 0.0, -0.02, 0.2]),
        mouth_smile=np.array([1.2, 1.2, 0.4, 0.4, 0.4, 0.4, 0.4, 0.4, 1.2, 1.2]),
        success=np.array([1, 1, 1, 1, 1, 1, 1, 1, 1, 0], bool))
    target = _measures(
        n,
        eye_closure=np.array([0.7, 0.5, 0.61, 0.9, 0.9, 0.1, 0.1, 0.1, 0.1, 0.9]),
        lip_gap_raw=np.array([0.0, 0.05, -0.02, -0.03, 0.2, 0.2, 0.2, 0.3, 0.1, -0.5]),
        mouth_smile=np.array([1.1, 0.9, 0.4, 0.4, 0.4, 0.4, 0.4, 0.4, 0.2, 0.2]))
    j = compare(driver, target)
    assert (j.hit("closed_eyes").hits, j.hit("closed_eyes").n_frames) == (3, 4)
    assert (j.hit("lips_touch").hits, j.hit("lips_touch").n_frames) == (2, 5)
    assert (j.hit("smile").hits, j.hit("smile").n_frames) == (1, 3)
    assert j.lip_cross_frames == 3  # frames 2, 3 and 9 (-0.02, -0.03, -0.5)
    assert j.driver_lip_cross_frames == 1
    assert (j.n_frames, j.n_driver_face, j.n_target_face, j.n_both) == (10, 9, 10, 9)
    stricter = compare(driver, target, thresholds=Thresholds(closed_eyes=0.8))
    assert stricter.hit("closed_eyes").hits == 1
    with pytest.raises(ValueError, match="same frames"):
        compare(driver, _measures(n - 1))


def test_judge_animation_recovers_gain_and_correlation(face):
    """A target that closes its eyes half as far, opens its lips 0.4 times as wide and
    lifts its corners 1.5 times as high as the driver, every frame: r = 1 and those
    gains; blendshapes follow at their own gains; the tables show them."""
    rng = np.random.default_rng(5)
    n = 61
    closure = _rest_first(rng.uniform(0.0, 1.0, 30), 31)
    gap = _rest_first(rng.uniform(0.0, 0.3, 30), 31)
    lift = _rest_first(rng.uniform(-0.03, 0.06, 30), 31)
    jaw = rng.uniform(0, 0.8, n)
    bs_d, names = _blendshapes(n, jawOpen=jaw, eyeBlinkLeft=closure, eyeBlinkRight=closure)
    bs_t, _ = _blendshapes(n, jawOpen=0.25 * jaw + 0.1, eyeBlinkLeft=0.5 * closure,
                           eyeBlinkRight=0.5 * closure)
    driver = _track(synthetic_sequence(face, closure, gap, lift, seed=1), bs_d, names)
    target = _track(synthetic_sequence(face, 0.5 * closure, 0.4 * gap, 1.5 * lift, seed=2),
                    bs_t, names)
    j = judge_animation(driver, target)
    expected = {"eye_closure": 0.5, "eye_closure_right": 0.5, "eye_closure_left": 0.5,
                "lip_gap": 0.4, "corner_lift": 1.5, "jaw_open": 0.25, "eye_blink": 0.5}
    for name, gain in expected.items():
        a = j.agreement(name)
        assert a.n_frames == n
        assert a.r == pytest.approx(1.0, abs=1e-6), name
        assert a.gain == pytest.approx(gain, rel=1e-6), name
    assert math.isnan(j.agreement("mouth_smile").r)  # constant: no frames to judge by
    closed = int((closure > 0.6).sum())
    assert j.hit("closed_eyes").n_frames == closed and j.hit("closed_eyes").hits == 0
    table = format_judgement(j, "synthetic -> half")
    assert table.startswith("### synthetic -> half")
    assert "| eye closure (mean) | 1.00 | 0.50 |" in table
    assert f"0.00 (0/{closed})" in table
    summary = format_summary({"synthetic -> half": j}).splitlines()
    assert len(summary) == 3 and summary[2].startswith("| synthetic -> half | 61 | 1.00 |")
    assert len(summary[0].split("|")) == len(summary[2].split("|"))
    with pytest.raises(ValueError, match="driver 61, animation 60"):
        judge_animation(driver, _track(target.landmarks[:60], bs_t[:60], names))


# Measured when this test was written (CPU renderer, first 40 frames of bbaf2n.mpg, the driver's own
# face as target): jawOpen r 0.91, inner-lip gap r 0.94. The bounds leave room for
# the retargeting to change; a judge that broke (wrong frames, a mirrored face, no face
# found again) would fall far below them.
JAW_OPEN_R_MIN = 0.75
LIP_GAP_R_MIN = 0.8


def test_real_animation_tracked_again(tmp_path, candide_path, landmarker_path):
    """grid/bbaf2n.mpg's first 40 frames drive the speaker's own face (--target self);
    the rendered front view, tracked again by MediaPipe, opens its mouth with the
    driver's: jawOpen and the inner-lip gap correlate with the driver's."""
    from facemime.cli import main
    from facemime.tracking.tracker import track

    clip = shared_file("data", "videos", "grid", "bbaf2n.mpg")
    full = track(clip, landmarker=landmarker_path)
    cut = {k: getattr(full, k)[:40]
           for k in ("landmarks", "success", "blendshapes", "transform", "time")}
    driver = dataclasses.replace(full, **cut, source=str(clip))
    driver.save(tmp_path / "driver.npz")
    out = tmp_path / "self.mp4"
    assert main(["animate", str(tmp_path / "driver.npz"), "--target", "self",
                 "--views", "front", "--no-driver", "--renderer", "cpu", "--quiet",
                 "--candide", str(candide_path), "--landmarker", str(landmarker_path),
                 "-o", str(out)]) == 0
    rendered = track(out, landmarker=landmarker_path)
    j = judge_animation(driver, rendered)
    assert j.n_both == 40, format_judgement(j)
    assert j.agreement("jaw_open").r > JAW_OPEN_R_MIN, format_judgement(j)
    assert j.agreement("lip_gap").r > LIP_GAP_R_MIN, format_judgement(j)
    assert j.agreement("lip_gap").gain > 0.3, format_judgement(j)


def test_teeth_share_counts_bright_pale_pixels_in_the_opening():
    """A synthetic face: grey skin, a white band (teeth) and red lips inside the inner-lip
    contour; the share is the band's, and a red or dark opening shows none."""
    from facemime.judge import MOUTH_OPENING, TEETH_SHOWN, teeth_hit, teeth_share

    image = np.full((200, 200, 3), 150, np.uint8)
    landmarks = np.zeros((478, 3))
    landmarks[:, 0] = np.linspace(40, 160, 478)  # the face's points, on the skin
    landmarks[:, 1] = 60
    t = np.linspace(0, 2 * np.pi, len(MOUTH_OPENING), endpoint=False)
    landmarks[list(MOUTH_OPENING), 0] = 100 + 40 * np.cos(t)
    landmarks[list(MOUTH_OPENING), 1] = 130 + 15 * np.sin(t)
    image[115:146, 55:146] = (90, 20, 25)  # the opening: dark red
    assert teeth_share(image, landmarks) == 0.0
    image[115:130, 55:146] = (235, 230, 220)  # upper teeth
    share = teeth_share(image, landmarks)
    assert 0.35 < share < 0.65
    assert teeth_hit(np.array([share, 0.0]), np.array([np.nan, share]),
                     np.array([True, True])).rate == 0.0  # no opening: no teeth shown
    assert share > TEETH_SHOWN
