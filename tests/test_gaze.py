"""Gaze: fitted from the iris landmarks, stored, and drawn as the target's own iris moving."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from PIL import Image

from conftest import shared_file
from facemime.fitting.gaze import (
    CENTRE_BEHIND,
    EYE_CORNERS,
    IRIS_ARM,
    IRIS_CENTRES,
    MEAN_CORNER_AXES,
    directions_from_angles,
    gaze_angles,
)
from facemime.model.candide import rotation_matrix_degrees
from facemime.performance.series import relative_gaze, rest_gaze
from facemime.render.compose import ViewSettings, front_view, profile_frame, profile_view
from facemime.render.gaze import gaze_texture, iris_shift
from test_export import make_performance

_P = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _synthetic_landmarks(rotation_deg, gaze_deg, *, scale=300.0, width=0.36):
    """(n, 478, 2) landmarks with only the eye corners and irises set, from the model."""
    n = len(rotation_deg)
    lm = np.full((n, 478, 2), np.nan)
    r = rotation_matrix_degrees(rotation_deg)
    axes = np.asarray(MEAN_CORNER_AXES)
    for e in range(2):
        mid = np.array([0.3 if e == 0 else -0.3, 0.15, 0.0])
        outer, inner = mid + 0.5 * width * axes[e], mid - 0.5 * width * axes[e]
        d = directions_from_angles(gaze_deg[:, e])
        iris = mid + width * (IRIS_ARM * d - CENTRE_BEHIND * np.array([0.0, 0.0, 1.0]))
        for index, point in ((EYE_CORNERS[e][0], outer), (EYE_CORNERS[e][1], inner)):
            lm[:, index] = scale * np.einsum("ij,njk,k->ni", _P, r, point) + [320, 240]
        lm[:, IRIS_CENTRES[e]] = scale * np.einsum("ij,njk,nk->ni", _P, r, iris) + [320, 240]
    return lm


def test_gaze_of_synthetic_eyes_is_fitted_back():
    """Seeded head turns (yaw and pitch to 30 degrees, roll to 20) and eye turns: the fit
    returns each eye's gaze relative to the head within 0.01 degrees."""
    rng = np.random.default_rng(1832148575)
    n = 200
    rotation = np.column_stack([rng.uniform(-30, 30, n), rng.uniform(-25, 25, n),
                                rng.uniform(-20, 20, n)])
    gaze = np.stack([np.column_stack([rng.uniform(-30, 30, n), rng.uniform(-20, 20, n)])
                     for _ in range(2)], axis=1)
    fitted = gaze_angles(_synthetic_landmarks(rotation, gaze), rotation)
    np.testing.assert_allclose(fitted, gaze, atol=0.01)
    # Ignoring the head: with the head turned 25 degrees the eyes' yaw is off by degrees.
    still = gaze_angles(_synthetic_landmarks(rotation, gaze), np.zeros_like(rotation))
    assert np.abs(still - gaze).max() > 5


def test_gaze_takes_rotation_matrices_as_angles():
    """The head's rotation as matrices (what the live loop holds) gives the gaze the
    angles give, to 1e-9 degrees."""
    rng = np.random.default_rng(20261216)
    rotation = rng.uniform(-25, 25, (40, 3))
    gaze = rng.uniform(-20, 20, (40, 2, 2))
    landmarks = _synthetic_landmarks(rotation, gaze)
    np.testing.assert_allclose(gaze_angles(landmarks, rotation_matrix_degrees(rotation)),
                               gaze_angles(landmarks, rotation), atol=1e-9)


def test_gaze_is_nan_without_landmarks():
    lm = _synthetic_landmarks(np.zeros((3, 3)), np.zeros((3, 2, 2)))
    lm[1] = np.nan
    fitted = gaze_angles(lm, np.zeros((3, 3)))
    assert np.isnan(fitted[1]).all() and np.isfinite(fitted[[0, 2]]).all()


def test_performance_keeps_its_gaze(candide, tmp_path):
    p = make_performance(candide, n=8, failed=(3,))
    gaze = np.random.default_rng(3).uniform(-20, 20, (8, 2, 2))
    gaze[3] = np.nan
    p = dataclasses.replace(p, gaze=gaze)
    back = type(p).load(p.save(tmp_path / "p.json"))
    np.testing.assert_allclose(back.gaze, gaze)
    with pytest.raises(ValueError, match="gaze must have shape"):
        dataclasses.replace(p, gaze=np.zeros((7, 2, 2)))


def test_relative_gaze_subtracts_the_rest_and_fills_gaps(candide):
    p = make_performance(candide, n=40)  # frames 3, 10-12 have no face
    gaze = np.zeros((40, 2, 2))
    gaze[:, :, 0] = 5.0  # MediaPipe's corners: an offset at rest
    gaze[20:25, :, 0] = 20.0
    p = dataclasses.replace(p, gaze=np.where(p.success[:, None, None], gaze, np.nan))
    np.testing.assert_allclose(rest_gaze(p), [[5, 0], [5, 0]])
    rel = relative_gaze(p)
    assert np.isfinite(rel).all()
    np.testing.assert_allclose(rel[22], [[15, 0], [15, 0]])
    np.testing.assert_allclose(rel[0], 0)
    assert relative_gaze(dataclasses.replace(p, gaze=None)) is None


def test_conjugate_gaze_turns_both_eyes_together():
    """The eyes' turns from their rests become one, weighted to the eye the camera sees
    more squarely (the near eye of a turned head); the rests stay; an eye without a value
    takes the other's; a frame without either stays NaN."""
    from facemime.performance.series import conjugate_gaze

    rest = np.array([[4.0, -1.0], [-3.0, 1.0]])
    turn = np.array([[[10.0, 2.0], [20.0, 4.0]]] * 4)
    turn[2, 0] = np.nan
    turn[3] = np.nan
    rotation = np.array([[0.0, 0, 0], [30.0, 0, 0], [30.0, 0, 0], [0.0, 0, 0]])
    got = conjugate_gaze(turn + rest, rotation, rest=rest)
    np.testing.assert_allclose(got[0] - rest, [[15.0, 3.0], [15.0, 3.0]])  # frontal: mean
    # turned to the subject's left, the left eye (0) is the far one: the right eye leads
    seen = np.linalg.norm((rotation_matrix_degrees(rotation[1]) @ np.asarray(
        MEAN_CORNER_AXES).T)[:2], axis=0)
    assert seen[0] < 0.85 * seen[1]
    w = seen ** 2 / (seen ** 2).sum()
    np.testing.assert_allclose(got[1] - rest, [w @ turn[1]] * 2)
    assert 15.0 < got[1, 0, 0] - rest[0, 0] < 20.0
    np.testing.assert_allclose(got[2] - rest, [turn[2, 1]] * 2)
    assert np.isnan(got[3]).all()
    np.testing.assert_allclose(conjugate_gaze(turn[:1], rotation[:1]), [[[15.0, 3.0]] * 2])


def test_iris_shift_directions():
    """Yaw to the subject's left moves the iris to the image's right, pitch up moves it up;
    on a turned head the shift turns with it; it never exceeds its bound."""
    rest = np.zeros((113, 3))
    rest[20], rest[23], rest[53], rest[56] = [0.47, 0, -0.11], [0.13, 0, 0], [-0.47, 0, -0.11], \
        [-0.13, 0, 0]
    left = iris_shift([[20, 0], [20, 0]], rest, 100.0, np.zeros(3))
    assert (left[:, 0] > 3).all() and np.abs(left[:, 1]).max() < 1e-9
    up = iris_shift([[0, 15], [0, 15]], rest, 100.0, np.zeros(3))
    assert (up[:, 1] < -2).all()
    far = iris_shift([[80, 0], [80, 0]], rest, 100.0, np.zeros(3))
    assert np.linalg.norm(far, axis=1).max() <= 0.2 * 35.8 + 1e-6  # MAX_SHIFT of the width


def test_gaze_texture_moves_the_disc_inside_the_opening_only():
    """A dark disc in an eye-shaped opening on a grey texture: shifted by (4, -1.5) px, its
    centroid moves by that within a quarter pixel; outside the opening nothing changes."""
    tex = np.full((80, 120, 3), 200.0, np.float32)
    yy, xx = np.mgrid[0:80, 0:120] + 0.5
    tex[np.hypot(xx - 60, yy - 40) < 8] = 30.0
    t = np.linspace(0, np.pi, 7)
    upper = np.column_stack([60 - 30 * np.cos(t), 40 - 14 * np.sin(t)])
    lower = np.column_stack([60 + 30 * np.cos(t[1:-1]), 40 + 14 * np.sin(t[1:-1])])
    opening = np.concatenate([upper, lower])
    out = gaze_texture(tex, [opening, opening + 1000], np.array([[60, 40, 8], [0, 0, 8]]),
                       np.array([[4.0, -1.5], [0.0, 0.0]]))
    dark = out[..., 0] < 100
    np.testing.assert_allclose([xx[dark].mean(), yy[dark].mean()], [64, 38.5], atol=0.25)
    far = np.hypot((xx - 60) / 32, (yy - 40) / 16) > 1
    np.testing.assert_array_equal(out[far], tex[far])


def test_the_target_looks_where_asked(candide, audrey, landmarker_path, tmp_path):
    """audrey.jpg drawn looking 15 degrees to either side: MediaPipe on the render, fitted,
    finds the turn within 3 degrees (both eyes' mean; measured 16.0 and -12.4). Vertical
    turns are read at a third (10 degrees up read 3.3): left as it is, not tuned to."""
    from facemime.fitting import fit
    from facemime.tracking.tracker import track

    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    tri = candide.oriented_triangles()

    def seen(yaw: float) -> float:
        image = front_view(audrey, rest, tri, ViewSettings(size=512), rest=rest,
                           gaze=np.array([[yaw, 0.0], [yaw, 0.0]]))
        path = tmp_path / f"look{yaw}.png"
        Image.fromarray(image).save(path)
        return float(fit(track(path, landmarker=landmarker_path), candide).gaze[0, :, 0].mean())

    straight = seen(0.0)
    for yaw in (15.0, -15.0):
        assert seen(yaw) - straight == pytest.approx(yaw, abs=3.0)


def test_gaze_moves_the_iris_in_both_views(candide, audrey, renderer):
    """Front and profile: the eyes change with the gaze, the rest of the face does not."""
    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    tri = candide.oriented_triangles()
    settings = ViewSettings(size=320, renderer=renderer)
    framing = profile_frame(rest, settings.yaw, 320)
    for view in ("front", "profile"):
        def draw(gaze, view=view):
            if view == "front":
                return front_view(audrey, rest, tri, settings, rest=rest, gaze=gaze)
            return profile_view(audrey, rest, tri, settings, framing, rest=rest, gaze=gaze)

        still, looking = draw(None).astype(int), draw(np.array([[20.0, 0.0], [20.0, 0.0]]))
        changed = np.abs(looking.astype(int) - still).max(axis=2) > 30
        assert changed.sum() > 20, view
        ys, xs = np.nonzero(changed)
        assert np.ptp(ys) < 0.2 * 320, view  # only around the eyes


@pytest.mark.slow
def test_a_clip_drives_the_targets_gaze(candide_path, tmp_path, shared_track):
    """bill_clinton's clip onto audrey.jpg: the target's gaze, as MediaPipe sees the
    render, follows the driver's (yaw r 0.91, gain 0.76 measured; without gaze r -0.34)."""
    from facemime.cli import main
    from facemime.judge import judge_animation
    from facemime.tracking.tracker import track

    clip = shared_track("ytc_0417_02_003_bill_clinton.avi").save(tmp_path / "driver.npz")
    out = tmp_path / "front.mp4"
    assert main(["animate", str(clip), "--target", str(shared_file("data", "images",
                                                                   "audrey.jpg")),
                 "--views", "front", "--no-driver", "--renderer", "cpu", "--size", "384",
                 "-o", str(out), "-q", "--candide", str(candide_path)]) == 0
    j = judge_animation(shared_track("ytc_0417_02_003_bill_clinton.avi"), track(out))
    yaw = j.agreement("gaze_yaw")
    assert yaw.r >= 0.8 and 0.5 < yaw.gain < 1.5, yaw


def test_reused_texture_copies_forget_the_last_frame(candide, audrey):
    """The CPU renderer's texture copy is reused from frame to frame: a frame drawn after
    another gaze is the frame drawn afresh, pixel for pixel."""
    from facemime.render import compose

    rest = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    tri = candide.oriented_triangles()
    settings = ViewSettings(size=256, renderer="cpu")
    left, right = np.array([[20.0, 5.0]] * 2), np.array([[-15.0, 0.0]] * 2)
    front_view(audrey, rest, tri, settings, rest=rest, gaze=left)
    after = front_view(audrey, rest, tri, settings, rest=rest, gaze=right)
    compose._SCRATCH.copies = {}
    fresh = front_view(audrey, rest, tri, settings, rest=rest, gaze=right)
    np.testing.assert_array_equal(after, fresh)
    still = front_view(audrey, rest, tri, settings, rest=rest)
    assert np.abs(still.astype(int) - after).max() > 30  # the gaze did move the eyes
