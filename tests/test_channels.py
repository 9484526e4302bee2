"""ARKit's 52 channels and VRM's presets from a performance (facemime.channels)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from PIL import Image

from conftest import shared_file
from facemime.channels import (
    ARKIT_NAMES,
    VRM_PRESETS,
    Channels,
    arkit_channels,
    channel_map_from_data,
    fit_channels,
    load_channel_map,
    mediapipe_channels,
    vrm_expressions,
    vrm_map_from_data,
)
from facemime.data import load_data
from facemime.errors import DataError, UsageError
from facemime.performance import Performance, RegionNeutrality
from factories import performance
from media import target_meshes

# Apple's ARFaceAnchor.BlendShapeLocation, in its documentation's order, written out
# here again so that the data file is checked against a second copy.
APPLE = """eyeBlinkLeft eyeLookDownLeft eyeLookInLeft eyeLookOutLeft eyeLookUpLeft eyeSquintLeft
eyeWideLeft eyeBlinkRight eyeLookDownRight eyeLookInRight eyeLookOutRight eyeLookUpRight
eyeSquintRight eyeWideRight jawForward jawLeft jawRight jawOpen mouthClose mouthFunnel
mouthPucker mouthLeft mouthRight mouthSmileLeft mouthSmileRight mouthFrownLeft
mouthFrownRight mouthDimpleLeft mouthDimpleRight mouthStretchLeft mouthStretchRight
mouthRollLower mouthRollUpper mouthShrugLower mouthShrugUpper mouthPressLeft mouthPressRight
mouthLowerDownLeft mouthLowerDownRight mouthUpperUpLeft mouthUpperUpRight browDownLeft
browDownRight browInnerUp browOuterUpLeft browOuterUpRight cheekPuff cheekSquintLeft
cheekSquintRight noseSneerLeft noseSneerRight tongueOut""".split()


def test_the_names_are_apples_52_in_order():
    assert len(APPLE) == 52
    assert ARKIT_NAMES == tuple(APPLE)


def test_every_channel_has_one_row_that_says_why():
    table = load_channel_map()
    for name in ARKIT_NAMES:
        assert len(table.why[name]) > 10, name
    units = set(load_data("pose_units")["units"])
    for name, terms in table.terms.items():
        assert set(terms) <= units, (name, set(terms) - units)
    assert {"jawOpen", "eyeBlinkLeft", "mouthSmileLeft"} <= set(table.terms)
    assert set(table.unsupported) >= {"tongueOut", "cheekPuff"}


@pytest.mark.parametrize("change, message", [
    (lambda d: d["fit"].pop("jawOpen"), "in 0 of fit"),
    (lambda d: d["gaze"].update(jawOpen=d["gaze"]["eyeLookUpLeft"]), "in 2 of fit"),
    (lambda d: d["fit"]["jawOpen"].pop("why"), "lacks why"),
    (lambda d: d["fit"].update(jawShut=d["fit"]["jawOpen"]), "not one of the names"),
    (lambda d: d["gaze"]["eyeLookUpLeft"].update(eye="middle"), "must be one of left, right"),
    (lambda d: d["gaze"]["eyeLookUpLeft"].update(full_deg=0), "must be > 0"),
    (lambda d: d["fit"]["jawOpen"]["terms"].update(AUV11="big"), "must be a number"),
])
def test_a_broken_map_names_its_fault(change, message):
    data = load_data("arkit")
    change(data)
    with pytest.raises(DataError, match=message):
        channel_map_from_data(data)


def _driver(candide, actions: dict[str, np.ndarray], **fields) -> Performance:
    units = tuple(actions)
    n = len(next(iter(actions.values())))
    return performance(candide, n, units=units, actions=np.column_stack(list(actions.values())),
                       method="pose", **fields)


def test_fit_channels_are_the_maps_sums_of_the_units(candide):
    """Seeded units through the map: each channel is clip(sum c_k (alpha_k - ref_k)),
    less its most on the neutral frame (frame 0, where every unit is 0 here)."""
    rng = np.random.default_rng(20261216)
    table = load_channel_map()
    units = ("AUV11", "AUV6", "FAP19", "AUV14", "FAP59", "AUV2")
    values = {u: np.concatenate([[0.0], rng.uniform(-0.3, 0.8, 59)]) for u in units}
    values["FAP19"] *= 0.05
    values["FAP59"] *= 0.02
    p = _driver(candide, values)
    got = fit_channels(p)
    assert got.shape == (60, 52)
    for name in ("jawOpen", "eyeBlinkLeft", "eyeBlinkRight", "mouthSmileLeft", "eyeWideLeft"):
        expected = np.clip(sum(c * values[u] for u, c in table.terms[name].items()
                               if u in values), 0, 1)
        np.testing.assert_allclose(got[:, ARKIT_NAMES.index(name)], expected, atol=1e-12)
    np.testing.assert_allclose(got[:, ARKIT_NAMES.index("jawOpen")],
                               np.clip(0.5 * values["AUV11"], 0, 1), atol=1e-12)
    assert (got[:, ARKIT_NAMES.index("tongueOut")] == 0).all()
    assert (got >= 0).all() and (got <= 1).all()


def test_channels_are_relative_to_the_neutral_reference(candide):
    """A driver whose jaw rests at 0.2 (its reference): 0.2 gives 0, 0.6 gives 0.2."""
    jaw = np.array([0.2, 0.2, 0.6, 0.4])
    p = _driver(candide, {"AUV11": jaw}, neutral_actions=np.array([0.2]))
    np.testing.assert_allclose(fit_channels(p)[:, ARKIT_NAMES.index("jawOpen")],
                               [0, 0, 0.2, 0.1], atol=1e-12)


def test_calibration_zeroes_the_neutral_frames_and_keeps_one(candide):
    """The neutral frames' most is taken away and 1 stays 1: a driver whose neutral
    frames show jaw 0.04 and 0.06 (channel 0.02, 0.03) reads 0 there."""
    jaw = np.array([0.04, 0.06, 0.5, 2.0, 0.0])
    p = _driver(candide, {"AUV11": jaw}, neutral_frames=(0, 1), neutral_actions=np.zeros(1))
    got = fit_channels(p)[:, ARKIT_NAMES.index("jawOpen")]
    rest = 0.03
    np.testing.assert_allclose(got, np.clip((np.clip(0.5 * jaw, 0, 1) - rest) / (1 - rest),
                                            0, 1), atol=1e-12)
    assert got[:2].max() == 0 and got[3] == 1


def test_frames_without_a_face_are_nan_and_filled(candide):
    success = np.array([True, True, False, False, True])
    p = _driver(candide, {"AUV11": np.array([0.0, 1.0, np.nan, np.nan, 1.0])},
                success=success)
    channels = arkit_channels(p)
    assert np.isnan(channels.values[~success]).all()
    assert np.isfinite(channels.values[success]).all()
    filled = channels.filled()
    assert np.isfinite(filled).all() and (filled >= 0).all() and (filled <= 1).all()
    assert filled[2, ARKIT_NAMES.index("jawOpen")] == pytest.approx(0.5)  # held


def test_gaze_channels_follow_each_eye(candide):
    """Eye 0 is the subject's left; yaw > 0 looks to the subject's left: out for the left
    eye, in for the right; pitch > 0 up."""
    n = 4
    gaze = np.zeros((n, 2, 2))
    gaze[1, :, 0] = 15.0  # both eyes to the subject's left
    gaze[2, :, 1] = -12.5  # both down
    p = _driver(candide, {"AUV11": np.zeros(n)}, gaze=gaze)
    got = arkit_channels(p)
    table = load_channel_map()
    assert got.channel("eyeLookOutLeft")[1] == pytest.approx(
        15 / table.gaze["eyeLookOutLeft"].full_deg)
    assert got.channel("eyeLookInRight")[1] == pytest.approx(
        15 / table.gaze["eyeLookInRight"].full_deg)
    assert got.channel("eyeLookInLeft")[1] == 0 and got.channel("eyeLookOutRight")[1] == 0
    assert got.channel("eyeLookDownLeft")[2] == pytest.approx(0.5)
    assert got.channel("eyeLookUpRight")[2] == 0


def _scored(candide, scores: dict[str, np.ndarray], **fields) -> Performance:
    n = len(next(iter(scores.values())))
    names = ("_neutral", *scores)
    table = np.column_stack([np.zeros(n), *scores.values()])
    return _driver(candide, {"AUV11": np.zeros(n)}, blendshapes=table,
                   blendshape_names=names, **fields)


def test_mediapipe_scores_are_calibrated_to_their_regions_rest(candide):
    """A smile score resting at 0.2 on the mouth's rest frames (2, 3) and the neutral
    frame (0) is 0 there, 1 stays 1, 0.6 is half; raw (unsmoothed) here."""
    smile = np.array([0.2, 0.9, 0.15, 0.2, 0.6, 1.0])
    blink = np.array([0.1, 0.1, 0.1, 0.1, 0.55, 0.1])
    p = _scored(candide, {"mouthSmileLeft": smile, "eyeBlinkLeft": blink},
                neutrality={"mouth": RegionNeutrality(frames=(2, 3), scores=(0.0, 0.0),
                                                      ok=True)})
    got = mediapipe_channels(p, smoothing="none")
    np.testing.assert_allclose(got[:, ARKIT_NAMES.index("mouthSmileLeft")],
                               np.clip((smile - 0.2) / 0.8, 0, 1), atol=1e-12)
    np.testing.assert_allclose(got[:, ARKIT_NAMES.index("eyeBlinkLeft")],
                               [0, 0, 0, 0, 0.5, 0], atol=1e-12)
    assert (got[:, ARKIT_NAMES.index("tongueOut")] == 0).all()  # MediaPipe has none


def test_mediapipe_needs_scores(candide):
    p = _driver(candide, {"AUV11": np.zeros(3)})
    with pytest.raises(UsageError, match="no MediaPipe scores"):
        arkit_channels(p, "mediapipe")
    with pytest.raises(UsageError, match="unknown channel source"):
        arkit_channels(p, "webcam")
    assert arkit_channels(p, "blend").sources == arkit_channels(p, "fit").sources


def test_blend_takes_what_the_fit_lacks_from_mediapipe(candide):
    n = 5
    puff = np.array([0.0, 0.8, 0.0, 0.4, 0.0])
    jaw_score = np.array([0.0, 0.0, 0.9, 0.0, 0.0])
    p = _scored(candide, {"cheekPuff": puff, "jawOpen": jaw_score})
    p = dataclasses.replace(p, actions=np.array([[0.0], [0.0], [0.0], [1.0], [0.0]]))
    blend = arkit_channels(p, "blend")
    assert blend.sources[ARKIT_NAMES.index("cheekPuff")] == "mediapipe"
    assert blend.sources[ARKIT_NAMES.index("jawOpen")] == "fit"
    assert blend.channel("cheekPuff")[1] > 0.5  # MediaPipe's, smoothed
    np.testing.assert_allclose(blend.channel("jawOpen"), [0, 0, 0, 0.5, 0])  # the fit's
    assert len(blend.values) == n


def test_vrm_presets_from_arkit():
    names = ARKIT_NAMES
    values = np.zeros((3, 52))
    values[0, names.index("eyeBlinkLeft")] = 1.0  # a left wink
    values[1, [names.index("eyeBlinkLeft"), names.index("eyeBlinkRight")]] = [0.8, 0.6]
    values[2, names.index("jawOpen")] = 0.7
    values[2, [names.index("mouthSmileLeft"), names.index("mouthSmileRight")]] = 0.6
    arkit = Channels(names=names, values=values, time=np.arange(3.0),
                     success=np.ones(3, bool), sources=("fit",) * 52)
    vrm = vrm_expressions(arkit)
    assert vrm.names == VRM_PRESETS and len(VRM_PRESETS) == 17
    assert {"aa", "ih", "ou", "ee", "oh", "blink", "blinkLeft", "blinkRight", "happy",
            "angry", "sad", "relaxed", "surprised", "lookUp", "lookDown", "lookLeft",
            "lookRight"} == set(VRM_PRESETS)
    assert vrm.channel("blinkLeft")[0] == 1 and vrm.channel("blink")[0] == 0
    assert vrm.channel("blink")[1] == pytest.approx(0.6)
    assert vrm.channel("blinkLeft")[1] == pytest.approx(0.2)
    assert vrm.channel("blinkRight")[1] == 0
    assert vrm.channel("aa")[2] == pytest.approx(0.7)
    assert vrm.channel("happy")[2] == pytest.approx(0.6)
    assert (vrm.values >= 0).all() and (vrm.values <= 1).all()


def test_a_broken_vrm_map_names_its_fault():
    data = load_data("vrm")
    data["blinkLeft"]["rest"] = "wink"
    with pytest.raises(DataError, match="not a preset defined above"):
        vrm_map_from_data(data)
    data = load_data("vrm")
    data["aa"]["sum"] = {"jawDrop": 1.0}
    with pytest.raises(DataError, match="not an ARKit channel"):
        vrm_map_from_data(data)


def test_channels_round_trip_through_the_file(candide, tmp_path):
    scores = np.random.default_rng(3).uniform(0, 1, (6, 2))
    p = _scored(candide, {"jawOpen": scores[:, 0], "mouthSmileLeft": scores[:, 1]})
    p.save(tmp_path / "p.json")
    back = Performance.load(tmp_path / "p.json")
    assert back.blendshape_names == p.blendshape_names
    np.testing.assert_array_equal(back.blendshapes, p.blendshapes)


# -- real data ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def shared_fit(shared_track, candide):
    from facemime.fitting import fit

    return fit(shared_track("default.wmv"), candide)


def test_real_clip_channels(shared_fit):
    """default.wmv (a man talking, smiling at times): every channel in [0, 1], 0 on the
    neutral frames; the fit's jaw, smile and blink follow MediaPipe's calibrated scores
    (observed r 0.80, 0.95, 0.86 and 0.85 on this clip)."""
    p = shared_fit
    assert p.blendshapes is not None and p.blendshapes.shape == (p.n_frames, 52)
    fit = arkit_channels(p, "fit")
    mp = arkit_channels(p, "mediapipe")
    ok = p.success
    for channels in (fit, mp):
        assert (channels.values[ok] >= 0).all() and (channels.values[ok] <= 1).all()
        assert channels.values[list(p.neutral_frames)].max() <= 0.05
    for name, least in (("jawOpen", 0.7), ("mouthSmileLeft", 0.85), ("eyeBlinkLeft", 0.75),
                        ("eyeBlinkRight", 0.75)):
        r = np.corrcoef(fit.channel(name)[ok], mp.channel(name)[ok])[0, 1]
        assert r >= least, (name, r)
    # they move: a smile, blinks
    assert fit.channel("mouthSmileLeft")[ok].max() > 0.3
    assert fit.channel("eyeBlinkLeft")[ok].max() > 0.3


def test_a_left_wink_is_the_left_channels(candide, tmp_path, landmarker_path):
    """audrey.jpg at rest for six frames, then winking her own left eye (the eye on the
    image's right: CANDIDE's FAP19 close_t_l_eyelid) for three, as an image sequence:
    tracked and fitted, eyeBlinkLeft rises and eyeBlinkRight does not, from the fit and
    from MediaPipe."""
    from facemime.fitting import fit
    from facemime.render.compose import ViewSettings, front_view
    from facemime.retarget.target import Target
    from facemime.tracking.tracker import track

    target = Target.from_photo(shared_file("data", "images", "audrey.jpg"), candide,
                               landmarker=landmarker_path)
    tri = candide.oriented_triangles()
    rest, wink = target_meshes(target, candide, "FAP19", 0.12)
    settings = ViewSettings(size=384, renderer="cpu")
    images = [front_view(target, g, tri, settings, rest=rest) for g in (rest, wink)]
    closed = images[1][:, 192:] != images[0][:, 192:]
    assert closed.any() and (images[1][:, :192] == images[0][:, :192]).mean() > 0.99
    for i in range(9):
        Image.fromarray(images[int(i >= 6)]).save(tmp_path / f"{i:03d}.png")
    tracked = track(tmp_path, landmarker=landmarker_path, fps=10.0)
    p = fit(tracked, candide)
    for source in ("fit", "mediapipe"):
        channels = arkit_channels(p, source)
        left, right = channels.channel("eyeBlinkLeft"), channels.channel("eyeBlinkRight")
        assert left[6:].min() > 0.2, (source, left)
        assert right[6:].max() < 0.5 * left[6:].min(), (source, left, right)
        assert left[:5].max() <= 0.05, (source, left)  # frame 5: smoothed into the step
    vrm = vrm_expressions(arkit_channels(p, "fit"))
    assert vrm.channel("blinkLeft")[6:].min() > vrm.channel("blinkRight")[6:].max()
