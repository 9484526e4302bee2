"""Expressions carry over, judged by an observer that is not our fit.

Each test animates a target from a shared clip (``facemime animate --views front
--no-driver``, CPU renderer), tracks the rendered video with MediaPipe again and
compares it with the driver's own track (:mod:`facemime.judge`): what a viewer would
see, not what the fit says. The bounds are below what was measured when they were
written (in each docstring, GL renderer, ``benchmarks/bench_judge.py``) and far above
what the code before the expression work gave (in brackets).
"""

from __future__ import annotations

import pytest

from conftest import shared_file
from facemime.judge import judge_animation

pytestmark = pytest.mark.slow


def judged(driver: str, target: str, shared_track, candide_path, tmp_path):
    """The judgement of ``driver`` (a shared video) animating ``target`` (or ``self``)."""
    from facemime.cli import main
    from facemime.tracking.tracker import track

    # The driver's track, saved: animate fits it as it would the video, untracked again.
    clip = shared_track(driver).save(tmp_path / "driver.npz")
    if target == "astronaut":  # scikit-image's photo (the demo extra), smiling with teeth
        skimage_data = pytest.importorskip("skimage.data")
        from PIL import Image

        face = str(tmp_path / "astronaut.png")
        Image.fromarray(skimage_data.astronaut()).save(face)
    else:
        face = target if target == "self" else str(shared_file("data", "images", target))
    out = tmp_path / "front.mp4"
    assert main(["animate", str(clip), "--target", face, "--views", "front", "--no-driver",
                 "--renderer", "cpu", "--size", "384", "-o", str(out), "-q",
                 "--candide", str(candide_path)]) == 0
    return judge_animation(shared_track(driver), track(out))


def test_blinks_close_the_targets_eyes(shared_track, candide_path, tmp_path):
    """GRID bbaf2n blinks twice: audrey.jpg's eyes close with the driver's (measured:
    closure r 0.95, gain 0.94, 8 of 8 closed frames closed [0.75, 0.09, 0 of 8]), and
    MediaPipe's own eyeBlink follows (r 0.94 [0.72])."""
    j = judged("grid/bbaf2n.mpg", "audrey.jpg", shared_track, candide_path, tmp_path)
    closure = j.agreement("eye_closure")
    assert closure.r > 0.9 and closure.gain > 0.75, closure
    assert j.hit("closed_eyes").n_frames >= 5 and j.hit("closed_eyes").rate >= 0.75, \
        j.hit("closed_eyes")
    assert j.agreement("eye_blink").r > 0.85, j.agreement("eye_blink")


def test_smiles_lips_and_eyes_on_another_face(shared_track, candide_path, tmp_path):
    """default.wmv (talking, smiling, blinking) onto audrey.jpg: the corners lift with the
    driver's (measured r 0.86, gain 0.78 [0.81, 0.60]), the lips touch where the
    driver's do and never cross (all touching frames, no crossed frame), the mouth
    opens with it (inner-lip gap r 0.97), and the eyes close with it (closure r 0.92,
    gain 1.03 [0.38, 0.03])."""
    j = judged("default.wmv", "audrey.jpg", shared_track, candide_path, tmp_path)
    lift = j.agreement("corner_lift")
    assert lift.r > 0.8 and lift.gain > 0.6, lift
    assert j.hit("lips_touch").n_frames > 100 and j.hit("lips_touch").rate >= 0.95
    assert j.lip_cross_frames == 0
    assert j.agreement("lip_gap").r > 0.93, j.agreement("lip_gap")
    closure = j.agreement("eye_closure")
    assert closure.r > 0.8 and closure.gain > 0.75, closure
    assert j.hit("smile").rate >= 0.5, j.hit("smile")


def test_the_drivers_own_face_closes_its_lips_and_eyes(shared_track, candide_path,
                                                      tmp_path):
    """default.wmv driving its own face (--target self): the lips touch where they
    touched in the video (measured: 148 of 148 touching frames [1 of 148]) and the eyes
    close with it (closure r 0.91, gain 0.95 [0.06, 0.01])."""
    j = judged("default.wmv", "self", shared_track, candide_path, tmp_path)
    assert j.hit("lips_touch").rate >= 0.95, j.hit("lips_touch")
    assert j.lip_cross_frames == 0
    closure = j.agreement("eye_closure")
    assert closure.r > 0.8 and closure.gain > 0.7, closure
    assert j.agreement("lip_gap").r > 0.95, j.agreement("lip_gap")


def test_a_photo_smiling_with_teeth_closes_its_lips(shared_track, candide_path, tmp_path):
    """default.wmv onto the astronaut, whose photo smiles with parted lips and teeth:
    where the driver's lips touch hers touch too, as MediaPipe sees the render (measured
    here, CPU at 384 px: 141 of 148 touching frames; GL at 512 px, bench_judge: 148 of
    148 [none before: the lower lip stretched over her teeth]), never crossed, and the
    mouth opens with the driver's (inner-lip gap r 0.99, gain 0.92; GL 0.98, 0.89
    [0.95, 0.62])."""
    j = judged("default.wmv", "astronaut", shared_track, candide_path, tmp_path)
    assert j.hit("lips_touch").n_frames > 100 and j.hit("lips_touch").rate >= 0.9, \
        j.hit("lips_touch")
    assert j.lip_cross_frames == 0
    gap = j.agreement("lip_gap")
    assert gap.r > 0.95 and 0.75 < gap.gain < 1.25, gap
