"""Temporal smoothing: the One-Euro filter, causal and zero-lag, on synthetic and real data.

Real figures (``../shared``): the jitter of the action units on the still stretches of
``default.wmv`` with and without smoothing (goal: halved), and the lag the smoothing adds
at the word onsets of the GRID clip ``id2_vcd_swwp2s`` (goal: at most one frame).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from conftest import shared_file
from facemime.errors import DataError
from facemime.fitting import fit
from facemime.fitting.smoothing import (
    SmoothingParameters,
    channel_parameters,
    groups_from_data,
    jitter,
    one_euro,
    smooth,
    zero_lag,
)
from facemime.tracking.tracker import track

FPS = 25.0


def params(fc=1.0, beta=0.0, channels=1):
    return SmoothingParameters(np.full(channels, fc), np.full(channels, beta),
                               np.ones(channels))


def crossing(x, level):
    """Sub-frame time where x first rises through level."""
    k = int(np.flatnonzero(x >= level)[0])
    return k - 1 + (level - x[k - 1]) / (x[k] - x[k - 1])


def test_constant_passes_and_noise_is_reduced():
    t = np.arange(500) / FPS
    flat = np.full((500, 1), 3.0)
    np.testing.assert_allclose(one_euro(flat, t, params()), flat)
    np.testing.assert_allclose(zero_lag(flat, t, params()), flat)
    noise = np.random.default_rng(0).normal(0, 1, (500, 1))
    assert jitter(zero_lag(noise, t, params()))[0] < 0.25 * jitter(noise)[0]
    assert jitter(one_euro(noise, t, params()))[0] < 0.5 * jitter(noise)[0]


def test_zero_lag_does_not_shift_a_step_causal_does():
    """A smooth rise: the causal filter crosses half height late, the offline one on time."""
    t = np.arange(200) / FPS
    x = (0.5 + 0.5 * np.tanh((np.arange(200) - 100) / 3.0))[:, None]
    p = params(fc=1.0, beta=0.0)
    late = crossing(one_euro(x, t, p)[:, 0], 0.5) - crossing(x[:, 0], 0.5)
    on_time = crossing(zero_lag(x, t, p)[:, 0], 0.5) - crossing(x[:, 0], 0.5)
    assert late > 2.0 and abs(on_time) < 0.1, (late, on_time)


def test_speed_raises_the_cutoff():
    """With beta > 0 a fast rise is followed more closely than with beta = 0."""
    t = np.arange(200) / FPS
    x = (np.arange(200) >= 100).astype(float)[:, None] * 0.2
    slow = one_euro(x, t, params(fc=0.5, beta=0.0))
    fast = one_euro(x, t, params(fc=0.5, beta=50.0))
    assert fast[103, 0] > slow[103, 0] + 0.03


def test_gaps_restart_the_filter():
    t = np.arange(20) / FPS
    x = np.r_[np.zeros(8), [np.nan] * 4, np.ones(8)][:, None]
    y = one_euro(x, t, params())
    assert np.isnan(y[8:12]).all() and y[12, 0] == 1.0 and (y[13:] == 1.0).all()
    assert np.isnan(zero_lag(x, t, params())[8:12]).all()


def test_modes_and_parameters():
    t = np.arange(10) / FPS
    x = np.random.default_rng(1).normal(size=(10, 2))
    np.testing.assert_array_equal(smooth(x, t, params(channels=2), "none"), x)
    with pytest.raises(ValueError, match="unknown smoothing"):
        smooth(x, t, params(channels=2), "median")
    p = channel_parameters(("yaw", "AUV11", "AUV6", "NOPE", "AUV3"))
    assert p.beta[1] > p.beta[4] and p.beta[2] > p.beta[4]  # lips and lids open fast
    assert p.beta[3] == channel_parameters(("OTHER",)).beta[0]  # the default group
    assert channel_parameters(("AUV11",), beta=0.0).beta[0] == 0.0
    with pytest.raises(ValueError, match="cutoffs"):
        SmoothingParameters(np.zeros(1), np.zeros(1), np.ones(1))


def test_smoothing_groups_read_and_errors_name_the_key():
    one = {"min_cutoff": 0.5, "beta": 1, "d_cutoff": 3.0}
    groups = groups_from_data({"groups": {"a": {**one, "channels": ["yaw"]}, "default": one}})
    assert groups == {"a": (0.5, 1.0, 3.0, ("yaw",)), "default": (0.5, 1.0, 3.0, ())}
    bad = {
        "groups.a: lacks beta": {"a": {"min_cutoff": 1.0, "d_cutoff": 1.0}, "default": one},
        "groups.a.beta: must be a number": {"a": {**one, "beta": "fast"}, "default": one},
        "groups.b.channels: yaw is in group a too": {"a": {**one, "channels": ["yaw"]},
                                                     "b": {**one, "channels": ["yaw"]},
                                                     "default": one},
        "groups: lacks the default group": {"a": one},
    }
    for message, table in bad.items():
        with pytest.raises(DataError, match="^" + re.escape(f"smoothing.toml: {message}")):
            groups_from_data({"groups": table})


# -- real data ------------------------------------------------------------------------------
def still_runs(landmarks: np.ndarray, quantile: float = 0.3, least: int = 5) -> np.ndarray:
    """Frames in runs of at least ``least`` where the face is still: the 95th percentile
    of the landmarks' frame-to-frame speed (over the eye-corner distance) in its lowest
    ``quantile``."""
    lm = landmarks[:, :468, :2].astype(float)
    eye = np.linalg.norm(lm[:, 263] - lm[:, 33], axis=1)
    speed = np.linalg.norm(np.diff(lm, axis=0), axis=2) / eye[1:, None]
    fast = np.r_[np.inf, np.percentile(speed, 95, axis=1)]
    still = fast < np.quantile(fast[1:], quantile)
    out = np.zeros_like(still)
    start = None
    for i, s in enumerate(np.r_[still, False]):
        if s and start is None:
            start = i
        elif not s and start is not None:
            if i - start >= least:
                out[start:i] = True
            start = None
    return out


@pytest.fixture(scope="module")
def default_track(shared_track):
    return shared_track("default.wmv")


def test_jitter_halved_on_still_stretches(default_track, candide):
    """default.wmv: the action units' frame-to-frame change on its still stretches, raw and
    offline-smoothed (observed: 0.44 of the raw on average over the units; causal 0.61)."""
    still = still_runs(default_track.landmarks)
    assert still.sum() >= 40
    raw = fit(default_track, candide, smoothing="none")
    ratios = {}
    for mode in ("offline", "causal"):
        smoothed = fit(default_track, candide, smoothing=mode)
        before, after = jitter(raw.actions, still), jitter(smoothed.actions, still)
        moving = before > 1e-9
        ratios[mode] = float(np.mean(after[moving] / before[moving]))
    assert ratios["offline"] <= 0.5 and ratios["offline"] < ratios["causal"] < 0.8, ratios


def test_lag_at_speech_onsets_at_most_a_frame(candide, landmarker_path):
    """GRID: at each word onset after which the jaw opens, the smoothed jaw drop crosses
    half its rise within a frame of the raw one (observed: under 0.5 frame), and keeps
    most of its height."""
    clip = shared_file("data", "videos", "grid", "id2_vcd_swwp2s.mpg")
    align = shared_file("data", "videos", "grid", "swwp2s.align")
    tracked = track(clip, landmarker=landmarker_path)
    raw = fit(tracked, candide, smoothing="none")
    smoothed = fit(tracked, candide, smoothing="offline")
    jaw = raw.action_unit_ids.index("AUV11")
    a, b = raw.actions[:, jaw], smoothed.actions[:, jaw]
    words = [line.split() for line in align.read_text().splitlines() if line.strip()]
    onsets = [round(int(w[0]) / 1000) for w in words if w[2] != "sil"]
    shifts = []
    for onset in onsets:
        lo, hi = max(onset - 5, 0), min(onset + 8, len(a))
        base, peak = a[lo:lo + 5].min(), a[lo:hi].max()
        if peak - base < 0.05:  # the jaw barely moves at this onset
            continue
        level = 0.5 * (base + peak)
        shifts.append(crossing(b[lo:hi], level) - crossing(a[lo:hi], level))
    assert len(shifts) >= 3, shifts
    assert np.max(np.abs(shifts)) <= 1.0, shifts
    assert np.ptp(b) > 0.85 * np.ptp(a)


def test_rotations_smooth_on_the_rotation_group():
    """A head rolling steadily through 180 degrees at 50 degrees a second (its roll angle
    jumps from +179 to -179): smoothed as rotations, every frame stays within a degree of
    the true pose (measured 0.54; smoothed angle by angle, as before, 1.66 near the
    jump). A still, tilted head stays where it is."""
    from facemime.fitting.pose_method import _smooth_pose
    from facemime.model.candide import rotation_matrix_degrees

    n = 60
    t = np.arange(n) / 25.0
    truth = np.column_stack([np.full(n, 10.0), np.full(n, -5.0), 150.0 + t * 50.0])
    wrapped = truth.copy()
    wrapped[:, 2] = (wrapped[:, 2] + 180.0) % 360.0 - 180.0
    assert (np.abs(np.diff(wrapped[:, 2])) > 300).any()
    ok = np.ones(n, bool)
    args = (np.zeros((n, 3)), np.full(n, 100.0), np.zeros((n, 0)), t, ok, np.zeros(0),
            "offline", ("yaw", "pitch", "roll", "tx", "ty", "tz", "scale"))
    rotation = _smooth_pose(wrapped, *args)[0]
    r_out, r_true = rotation_matrix_degrees(rotation), rotation_matrix_degrees(truth)
    cos = (np.trace(np.swapaxes(r_out, -1, -2) @ r_true, axis1=-2, axis2=-1) - 1) / 2
    error = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert error.max() < 1.0, error.max()
    still = np.tile([25.0, 12.0, -30.0], (n, 1))
    np.testing.assert_allclose(_smooth_pose(still, *args)[0], still, atol=1e-9)
