"""The Live Link Face CSV (facemime.export.livelink)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from facemime.channels import ARKIT_NAMES, arkit_channels
from facemime.export.livelink import (
    LIVELINK_NAMES,
    livelink_table,
    livelink_timecode,
    write_livelink,
)
from facemime.performance.series import conjugate_gaze, rest_gaze
from factories import performance

# The app's header as its takes have it, written out again here: Apple's order but for
# JawRight before JawLeft and MouthRight before MouthLeft.
APP_HEADER = (
    "Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,"
    "EyeLookUpLeft,EyeSquintLeft,EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,"
    "EyeLookOutRight,EyeLookUpRight,EyeSquintRight,EyeWideRight,JawForward,JawRight,JawLeft,"
    "JawOpen,MouthClose,MouthFunnel,MouthPucker,MouthRight,MouthLeft,MouthSmileLeft,"
    "MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,MouthDimpleRight,"
    "MouthStretchLeft,MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,"
    "MouthShrugUpper,MouthPressLeft,MouthPressRight,MouthLowerDownLeft,MouthLowerDownRight,"
    "MouthUpperUpLeft,MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,"
    "BrowOuterUpLeft,BrowOuterUpRight,CheekPuff,CheekSquintLeft,CheekSquintRight,"
    "NoseSneerLeft,NoseSneerRight,TongueOut,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,"
    "LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll").split(",")


def _driver(candide, n=8):
    rng = np.random.default_rng(61)
    units = ("AUV11", "FAP53", "FAP54", "AUV6", "FAP19")
    actions = rng.uniform(-0.05, 0.05, (n, len(units))) * [10, 1, 1, 10, 1]
    actions[0] = 0
    rotation = rng.uniform(-20, 20, (n, 3))
    gaze = rng.uniform(-10, 10, (n, 2, 2))
    success = np.ones(n, bool)
    success[5] = False
    actions[5] = np.nan
    rotation[5] = np.nan
    gaze[5] = np.nan
    return performance(candide, n, units=units, actions=actions, rotation=rotation,
                       gaze=gaze, success=success, method="pose", fps=30.0)


def test_header_is_the_apps(candide):
    header, _, values = livelink_table(_driver(candide))
    assert header == APP_HEADER
    assert values.shape == (8, 61)
    assert len(LIVELINK_NAMES) == 52


def test_timecodes():
    assert livelink_timecode(np.array([0.0, 1 / 30, 1.0, 61.5, 3600 + 2.0]), 30.0) == [
        "00:00:00:00.000", "00:00:00:01.000", "00:00:01:00.000", "00:01:01:15.000",
        "01:00:02:00.000"]
    assert livelink_timecode(np.array([0.02]), 25.0) == ["00:00:00:00.500"]


def test_values_are_the_channels_under_their_names(candide, tmp_path):
    """Each column holds its own channel even where the app's order swaps left and right;
    the angles are radians; the frame without a face holds the one before."""
    p = _driver(candide)
    path = write_livelink(tmp_path / "take.csv", p)
    table = pd.read_csv(path)
    assert list(table.columns) == APP_HEADER
    assert (table["BlendShapeCount"] == 61).all()
    filled = arkit_channels(p).filled()
    for name in ("mouthLeft", "mouthRight", "jawOpen", "eyeBlinkLeft", "mouthStretchLeft"):
        np.testing.assert_allclose(table[name[0].upper() + name[1:]],
                                   filled[:, ARKIT_NAMES.index(name)], atol=1e-6)
    assert table["MouthLeft"].max() > 0 and table["MouthRight"].max() > 0
    assert not np.allclose(table["MouthLeft"], table["MouthRight"])
    ok = p.success
    np.testing.assert_allclose(table["HeadYaw"][ok], np.radians(p.rotation[ok, 0]), atol=1e-6)
    np.testing.assert_allclose(table["HeadRoll"][ok], np.radians(p.rotation[ok, 2]), atol=1e-6)
    # the eyes turn together from their rests (conjugate_gaze)
    rest = rest_gaze(p)
    eyes = conjugate_gaze(p.gaze, p.rotation, rest=rest)
    np.testing.assert_allclose(table["LeftEyePitch"][ok], np.radians(eyes[ok, 0, 1]),
                               atol=1e-6)
    np.testing.assert_allclose(table["RightEyeYaw"][ok], np.radians(eyes[ok, 1, 0]),
                               atol=1e-6)
    np.testing.assert_allclose(table["LeftEyeYaw"] - np.radians(rest[0, 0]),
                               table["RightEyeYaw"] - np.radians(rest[1, 0]), atol=1e-6)
    assert (table["LeftEyeRoll"] == 0).all()
    row = table.iloc[5]  # no face: held
    assert row["HeadYaw"] == pytest.approx(table["HeadYaw"][4], abs=1e-6)
    assert np.isfinite(table.drop(columns="Timecode").to_numpy(float)).all()
    weights = table[list(LIVELINK_NAMES)].to_numpy(float)
    assert (weights >= 0).all() and (weights <= 1).all()


def test_sources(candide, tmp_path):
    from facemime.errors import UsageError

    with pytest.raises(UsageError, match="no MediaPipe scores"):
        livelink_table(_driver(candide), "mediapipe")
