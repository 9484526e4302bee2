"""The LiteRT tracker: its crop's geometry, and its landmarks beside MediaPipe's own."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from conftest import shared_file
from facemime.tracking.lite import (
    CROP_SCALE,
    EYE_LINE,
    crop_box,
    crop_image,
    crop_matrix,
    crop_to_image,
    lite_available,
)


def _face_points(angle_deg: float, centre=(300.0, 200.0), seed=0) -> np.ndarray:
    """478 points in a 120 x 160 px box turned by ``angle_deg``, the eye corners level
    before the turn."""
    rng = np.random.default_rng(seed)
    local = np.column_stack([rng.uniform(-60, 60, 478), rng.uniform(-80, 80, 478),
                             rng.normal(0, 5, 478)])
    local[EYE_LINE[0], :2] = [-45, -20]
    local[EYE_LINE[1], :2] = [45, -20]
    a = np.radians(angle_deg)
    turn = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    out = local.copy()
    out[:, :2] = local[:, :2] @ turn.T + centre
    return out


@pytest.mark.parametrize("angle", [0.0, 17.0, -40.0])
def test_the_crop_levels_the_eyes_and_holds_the_face(angle):
    points = _face_points(angle)
    centre, axes, side = crop_box(points)
    lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    np.testing.assert_allclose(centre, (lo + hi) / 2)
    assert side == pytest.approx(CROP_SCALE * (hi - lo).max())
    np.testing.assert_allclose(axes @ axes.T, np.eye(2), atol=1e-12)
    assert np.linalg.det(axes) > 0  # x towards the left eye, y down the face
    m = crop_matrix(centre, axes, side, 256)
    inverse = np.linalg.inv(np.vstack([m, [0, 0, 1]]))[:2]
    crop = points[:, :2] @ inverse[:, :2].T + inverse[:, 2]
    # the eye line is level in the crop, the left eye to the right of the right eye
    a, b = crop[EYE_LINE[0]], crop[EYE_LINE[1]]
    assert abs(a[1] - b[1]) < 1e-9 and b[0] > a[0]
    # the crop's centre is the box's, and every point lies well inside the crop
    np.testing.assert_allclose(crop_to_image(np.array([[128.0, 128.0, 0.0]]), m)[0, :2],
                               centre)
    assert crop.min() > 0 and crop.max() < 256
    # back to the image: the points themselves; z on the scale of x
    back = crop_to_image(np.column_stack([crop, points[:, 2] * 256 / side]), m)
    np.testing.assert_allclose(back, points, atol=1e-9)


def test_the_crop_samples_the_image_where_it_says(monkeypatch):
    """An unturned crop at unit scale is the image's own pixels, with OpenCV and with
    Pillow alike; outside the image, black."""
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    m = crop_matrix(np.array([70.0, 50.0]), np.eye(2), 64.0, 64)
    want = image[18:82, 38:102].astype(np.float32) / 255
    got = crop_image(image, m, 64)
    np.testing.assert_allclose(got, want, atol=1.01 / 255)
    monkeypatch.setitem(sys.modules, "cv2", None)  # import cv2 fails: Pillow's path
    np.testing.assert_allclose(crop_image(image, m, 64), want, atol=1.01 / 255)
    outside = crop_matrix(np.array([400.0, 400.0]), np.eye(2), 32.0, 32)
    assert crop_image(image, outside, 32).max() == 0


def test_tracked_landmarks_are_mediapipes(landmarker_path):
    """The OpenFace clip's first 150 frames: MediaPipe's landmarker acquires the face
    once and LiteRT tracks the rest, within 1% of the eye-corner distance of
    MediaPipe's own VIDEO-mode landmarks on average (observed 0.44%, 95th percentile
    0.70%; MediaPipe smooths its landmarks between frames). A frame without a face is
    lost; the face is acquired again on the next."""
    if not lite_available():
        pytest.skip("ai-edge-litert is not installed (pip install 'facemime[live]')")
    import av

    from facemime.tracking.lite import LiteTracker
    from facemime.tracking.tracker import Landmarker

    with av.open(str(shared_file("data", "videos", "2015-10-15-15-14.avi"))) as container:
        frames = [f.to_ndarray(format="rgb24")
                  for _, f in zip(range(150), container.decode(video=0), strict=False)]
    with Landmarker(landmarker_path, video=True, num_faces=1) as reference:
        want = [reference.detect(f, i / 30)[0].landmarks for i, f in enumerate(frames)]
    with Landmarker(landmarker_path, video=True, num_faces=1) as acquire:
        tracker = LiteTracker(landmarker_path, acquire)
        assert 1 <= tracker.threads <= 4
        if hasattr(os, "sched_getaffinity"):  # the cores it may use, not the machine's
            assert tracker.threads == min(4, len(os.sched_getaffinity(0)))
        errors = []
        for i, image in enumerate(frames):
            (face,) = tracker.detect(image, i / 30)
            eye = np.linalg.norm(want[i][EYE_LINE[0], :2] - want[i][EYE_LINE[1], :2])
            errors.append(np.linalg.norm(face.landmarks[:, :2] - want[i][:, :2],
                                         axis=1).mean() / eye)
            if i > 0:
                assert np.isnan(face.blendshapes).all() and np.isnan(face.transform).all()
        assert (tracker.acquired, tracker.tracked) == (1, 149)
        assert np.mean(errors) < 0.01 and np.percentile(errors, 95) < 0.02, errors
        assert tracker.blendshape_names and len(tracker.blendshape_names) == 52
        # gone, then back
        assert tracker.detect(np.zeros_like(frames[0]), 5.0) == []
        (face,) = tracker.detect(frames[0], 5.1)
        assert tracker.acquired == 2 and np.isfinite(face.blendshapes).all()


@pytest.mark.parametrize(("version", "usable"), [("2.4.1", True), ("3.0", True),
                                                 ("1.4.0", False), (None, False)])
def test_litert_is_used_from_its_version_on(monkeypatch, version, usable):
    """LiteRT 1.4's two threads made the model slower than one: auto takes 2.4 on."""
    import importlib.metadata

    def installed(name):
        if version is None:
            raise importlib.metadata.PackageNotFoundError(name)
        return version

    monkeypatch.setattr(importlib.metadata, "version", installed)
    assert lite_available() is usable
