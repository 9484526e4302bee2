"""Landmarks out: MediaPipe over real videos and photos, following one subject."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from conftest import shared_file
from facemime.errors import NoFaceError
from facemime.tracking.subject import SubjectFollower, face_boxes
from facemime.tracking.track import Track
from facemime.tracking.tracker import Landmarker, track
from media import write_video


# -- the subject follower, on synthetic boxes -------------------------------------------
def _box(cx: float, cy: float, size: float) -> np.ndarray:
    return np.array([cx - size / 2, cy - size / 2, cx + size / 2, cy + size / 2])


def test_follower_starts_with_the_largest_face():
    """With no subject yet, the largest face is chosen."""
    f = SubjectFollower()
    boxes = np.stack([_box(100, 100, 50), _box(300, 100, 120), _box(500, 100, 80)])
    assert f.choose(boxes, 0.0) == 1


def test_follower_keeps_the_subject_and_rejects_others():
    """A face far from the subject is never taken while the subject is recently seen."""
    rng = np.random.default_rng(20261213)
    f = SubjectFollower()
    f.choose(np.stack([_box(100, 100, 100), _box(400, 100, 60)]), 0.0)
    x = 100.0
    for i in range(1, 50):
        x += rng.normal(0, 5)
        boxes = np.stack([_box(400, 100, 60), _box(x, 100, 100)])
        assert f.choose(boxes, i / 25) == 1
    # The subject vanishes: the other face stays someone else for 2 s.
    for i in range(50, 90):
        assert f.choose(_box(400, 100, 60)[None], i / 25) is None
    # A face of the wrong size where the subject was is not the subject either.
    assert f.match(_box(x, 100, 300)[None], 90 / 25) is None


def test_follower_reacquires_a_lone_face_after_a_long_absence():
    """After reacquire_after_s without the subject, a lone similar face is taken back."""
    f = SubjectFollower(reacquire_after_s=2.0)
    for i in range(3):
        f.choose(_box(100, 100, 100)[None], i / 25)
    assert f.match(_box(600, 100, 90)[None], 1.0) is None
    assert f.match(_box(600, 100, 90)[None], 2.5) == 0
    # ...but not when two faces are in view.
    assert f.match(np.stack([_box(600, 100, 90), _box(800, 100, 90)]), 2.5) is None


def test_follower_forgets_a_false_sighting():
    """A face seen in one frame only (a false detection) does not lock the follower."""
    f = SubjectFollower()
    assert f.choose(_box(600, 100, 40)[None], 0.0) == 0
    real = _box(300, 200, 120)[None]
    assert f.choose(real, 0.04) == 0  # a tentative subject gives way at once
    both = np.concatenate([_box(600, 100, 40)[None], real])
    for i in range(2, 8):
        assert f.choose(both, i / 25) == 1  # and the real face is now the subject
    assert f.sightings == 7


def test_face_boxes_shape():
    """Boxes of a batch of landmark sets are min/max of x and y."""
    pts = np.random.default_rng(3).uniform(0, 100, (5, 478, 3))
    boxes = face_boxes(pts)
    assert boxes.shape == (5, 4)
    np.testing.assert_allclose(boxes[:, 0], pts[..., 0].min(axis=1))
    np.testing.assert_allclose(boxes[:, 3], pts[..., 1].max(axis=1))


# -- real media ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def default_track(shared_track) -> Track:
    return shared_track("default.wmv")


def test_default_wmv_face_in_nearly_every_frame(default_track):
    """default.wmv: 288 frames, a face in at least 285, arrays of the stated shapes."""
    t = default_track
    assert t.n_frames == 288 and t.n_found >= 285
    assert t.landmarks.shape == (288, 478, 3)
    assert t.blendshapes.shape == (288, 52) and len(t.blendshape_names) == 52
    assert t.blendshape_names[0] == "_neutral" and "jawOpen" in t.blendshape_names
    assert t.transform.shape == (288, 4, 4) and t.time.shape == (288,)
    assert (t.width, t.height, t.mode) == (640, 480, "video")
    ok = t.success
    xy = t.landmarks[ok, :, :2]
    assert np.all((xy >= -20) & (xy <= [660, 500]))
    # z is in pixels on the scale of x: a face ~150-250 px wide is ~50-150 px deep.
    depth = np.ptp(t.landmarks[ok, :, 2], axis=1)
    assert 30 < np.median(depth) < 200
    width = np.ptp(t.landmarks[ok, :, 0], axis=1)
    assert 100 < np.median(width) < 400
    assert np.all((t.blendshapes[ok] >= 0) & (t.blendshapes[ok] <= 1))
    np.testing.assert_allclose(t.transform[ok, 3], np.tile([0, 0, 0, 1], (ok.sum(), 1)),
                               atol=1e-5)


def test_track_round_trips_through_npz(default_track, tmp_path):
    """Track.save then Track.load gives back the same arrays and metadata."""
    path = default_track.save(tmp_path / "t.npz")
    back = Track.load(path)
    for name in ("landmarks", "success", "blendshapes", "transform", "time"):
        np.testing.assert_array_equal(getattr(back, name), getattr(default_track, name))
    assert back.blendshape_names == default_track.blendshape_names
    assert (back.fps, back.width, back.height, back.source) == (
        default_track.fps, 640, 480, default_track.source)
    with np.load(path) as data:
        assert data["landmarks"].shape == (288, 478, 3)


def test_dogs_have_no_face(landmarker_path):
    """dogs.jpg holds no human face: NoFaceError (exit code 3)."""
    with pytest.raises(NoFaceError) as info:
        track(shared_file("data", "images", "dogs.jpg"), landmarker=landmarker_path)
    assert info.value.exit_code == 3


@pytest.mark.parametrize(("name", "face_first"), [("face_noface.mov", True),
                                                  ("noface_face.mov", False)])
def test_face_then_title_card(landmarker_path, name, face_first):
    """A clip cut between a person (72 frames) and a cartoon title card.

    The person is found in every frame of their shot; the title card (and the black
    last frame of noface_face.mov) has no face, but for at most two frames where its
    blurred letters look like one.
    """
    t = track(shared_file("data", "videos", name), landmarker=landmarker_path)
    assert t.n_frames == 169
    if face_first:
        person, card = slice(0, 72), slice(72, 169)
    else:
        person, card = slice(96, 168), np.r_[0:96, 168]
    assert t.success[person].all()
    assert t.success[card].sum() <= 2
    assert np.isnan(t.landmarks[~t.success]).all()


def _areas(boxes: np.ndarray) -> np.ndarray:
    return (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])


def test_multi_face_photo_takes_the_largest(landmarker_path):
    """multi_face.jpg: of the faces MediaPipe finds, the track holds the largest."""
    path = shared_file("data", "images", "multi_face.jpg")
    t = track(path, landmarker=landmarker_path)
    assert t.mode == "image" and t.n_frames == 1 and t.success[0]
    image = np.asarray(Image.open(path).convert("RGB"))
    with Landmarker(landmarker_path, video=False, num_faces=8) as lm:
        faces = lm.detect(image)
    assert len(faces) >= 2
    areas = _areas(face_boxes(np.stack([f.landmarks for f in faces])))
    chosen = _areas(face_boxes(t.landmarks[:1]))[0]
    assert chosen == pytest.approx(areas.max(), rel=0.05)


def _paste(canvas: np.ndarray, image: Image.Image, x: int, y: int) -> None:
    a = np.asarray(image.convert("RGB"))
    canvas[y:y + a.shape[0], x:x + a.shape[1]] = a


def test_never_jumps_to_another_person(tmp_path, landmarker_path):
    """Two people; the subject (larger, left) leaves and returns: never the other one.

    Frames 0-9 show only A, 10-19 A and B, 20-34 only B, 35-44 A and B again. The
    track must hold A (left half) whenever it has a face, and no face in 20-34.
    """
    a = Image.open(shared_file("data", "images", "audrey.jpg")).resize((300, 400))
    b = Image.open(shared_file("data", "images", "obama4_crop.jpg")).resize((240, 244))
    frames = []
    for i in range(45):
        canvas = np.full((450, 800, 3), 128, np.uint8)
        if i < 20 or i >= 35:
            _paste(canvas, a, 40 + (i % 5), 25)
        if i >= 10:
            _paste(canvas, b, 520, 100)
        frames.append(canvas)
    video = write_video(tmp_path / "two.mp4", frames)
    t = track(video, landmarker=landmarker_path)
    assert t.success[:20].sum() >= 18 and t.success[37:].sum() >= 7
    assert not t.success[20:35].any(), "jumped to the other person"
    centre_x = t.landmarks[t.success, :, 0].mean(axis=1)
    assert np.all(centre_x < 400)


@pytest.mark.parametrize("name", [
    "ytc_0188_03_021_al_pacino.avi",
    "ytc_0417_02_003_bill_clinton.avi",
    "ytc_1192_01_006_julia_roberts.avi",
    "ytc_1461_01_021_noam_chomsky.avi",
])
def test_youtube_clips_follow_one_face(shared_track, name):
    """Broadcast clips: faces in most frames, and no jump between consecutive frames.

    Between frames with a face, the face centre moves less than half a face width
    (a jump to another person would move it by more).
    """
    t = shared_track(name)
    assert t.n_found >= 0.5 * t.n_frames
    boxes = face_boxes(t.landmarks[t.success])
    centres = 0.5 * (boxes[:, :2] + boxes[:, 2:])
    sizes = np.sqrt(_areas(boxes))
    idx = np.flatnonzero(t.success)
    consecutive = np.diff(idx) == 1
    steps = np.linalg.norm(np.diff(centres, axis=0), axis=1) / sizes[1:]
    assert np.max(steps[consecutive]) < 0.5
