"""The library's option objects and checks: a bad value is an OptionError (a UsageError)
that names the option, as the library spells it and as the command line does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from facemime.errors import InputError, OptionError, OutputError, UsageError
from facemime.export import check_export_path
from facemime.fitting import FitOptions
from facemime.render.compose import ViewSettings
from facemime.render.overlay import check_overlay
from facemime.retarget.animate import AnimationOptions
from facemime.retarget.driver import check_targets
from facemime.retarget.target import target_photo
from facemime.tracking.frames import open_frames
from facemime.tracking.tracker import TrackOptions


def test_option_error_spells_options():
    """The message names the options; spelled() names them the caller's way, and braces
    in the values are not read as fields."""
    error = OptionError("give either {0} or {1}, not both, got {value!r}", "neutral_frame",
                        "neutral", value="{x}")
    assert isinstance(error, UsageError) and isinstance(error, ValueError)
    assert str(error) == "give either neutral_frame or neutral, not both, got '{x}'"
    assert error.spelled({"neutral": "--neutral-from"}) == (
        "give either neutral_frame or --neutral-from, not both, got '{x}'")
    assert error.options == ("neutral_frame", "neutral") and error.exit_code == 2


@pytest.mark.parametrize("changes, message", [
    ({"method": "nope"}, "unknown fitting method 'nope'; expected one of pose, paper"),
    ({"neutral_frame": "abc"}, "neutral_frame must be a frame number or 'auto', got 'abc'"),
    ({"neutral_frame": -1}, "neutral_frame must be >= 0, got -1"),
    ({"neutral_frame": 2.5}, "neutral_frame must be a frame number or 'auto', got 2.5"),
    ({"neutral_count": 0}, "neutral_count must be >= 1, got 0"),
    ({"action_units": []}, "action_units lists no action unit"),
    ({"smoothing": "fast"}, "smoothing must be one of offline, causal, none, got 'fast'"),
    ({"method": "paper", "smoothing": "offline"},
     "smoothing is for the pose method; the paper method has no smoothing"),
    ({"method": "paper", "neutral": "calm.png"},
     "neutral calibrates the pose method; the paper method fits its own neutral frame"),
    ({"neutral_frame": 3, "neutral": "calm.png"}, "give either neutral_frame or neutral, "
                                                  "not both"),
])
def test_fit_options_refuse(changes, message):
    with pytest.raises(OptionError) as info:
        FitOptions(**changes)
    assert str(info.value) == message


def test_fit_options_read_text_and_check_the_recording(tmp_path):
    """Neutral frames given as text are read as the command line gives them; a neutral
    recording that is a file must exist."""
    assert FitOptions(neutral_frame=" Auto ").neutral_frame == "auto"
    assert FitOptions(neutral_frame="7").neutral_frame == 7
    assert FitOptions(neutral_frame=np.int64(3)).neutral_frame == 3
    assert FitOptions(action_units=["AUV0", "AUV11"]).action_units == ("AUV0", "AUV11")
    with pytest.raises(InputError, match="neutral recording '.*missing.png' does not exist"):
        FitOptions(neutral=tmp_path / "missing.png")
    calm = tmp_path / "calm.json"
    calm.write_text("{}")
    assert FitOptions(neutral=calm).neutral == calm


def test_fit_refuses_before_the_track(candide):
    """fit() checks its options before it looks at the track."""
    from facemime.fitting import fit

    with pytest.raises(OptionError, match="neutral_count must be >= 1"):
        fit(None, candide, neutral_count=0)
    with pytest.raises(OptionError, match="smoothing is for the pose method"):
        fit(None, candide, FitOptions(method="paper"), smoothing="causal")


@pytest.mark.parametrize("changes, message", [
    ({"mode": "live"}, "mode must be one of auto, video, image, got 'live'"),
    ({"max_faces": 0}, "max_faces must be a positive integer, got 0"),
    ({"max_faces": True}, "max_faces must be a positive integer, got True"),
    ({"fps": 0.0}, "fps must be a positive number, got 0.0"),
    ({"fps": math.nan}, "fps must be a positive number, got nan"),
    ({"min_confidence": 1.5}, "min_confidence must be in [0, 1], got 1.5"),
])
def test_track_options_refuse(changes, message):
    with pytest.raises(OptionError) as info:
        TrackOptions(**changes)
    assert str(info.value) == message


def test_open_frames_refuses_a_bad_rate(tmp_path):
    with pytest.raises(OptionError, match="fps must be a positive number, got -25"):
        open_frames(tmp_path, fps=-25)


@pytest.mark.parametrize("changes, message", [
    ({"size": 0}, "size must be a positive integer, got 0"),
    ({"size": 64.0}, "size must be a positive integer, got 64.0"),
    ({"yaw": math.inf}, "yaw must be a finite number, got inf"),
    ({"supersample": 0}, "supersample must be a positive integer, got 0"),
    ({"renderer": "vulkan"}, "renderer must be one of auto, gl, cpu, got 'vulkan'"),
    ({"mouth": "teeth"}, "mouth must be one of synthetic, driver, dark, got 'teeth'"),
])
def test_view_settings_refuse(changes, message):
    with pytest.raises(OptionError) as info:
        ViewSettings(**changes)
    assert str(info.value) == message


def test_animation_views():
    """Views: a tuple or comma-separated text of front and profile, at least one."""
    assert AnimationOptions(views="front, profile").views == ("front", "profile")
    assert AnimationOptions(views=["profile"]).views == ("profile",)
    for bad in ("side", "", ()):
        with pytest.raises(OptionError, match="views must be front, profile or "
                                              "front,profile, got"):
            AnimationOptions(views=bad)


def test_export_path(tmp_path):
    """An export's suffix and its glTF-only options are checked before any work."""
    assert check_export_path(tmp_path / "a.GLB", head_motion=True).name == "a.GLB"
    with pytest.raises(UsageError, match=r"export output must end in \.glb, \.gltf, \.csv"):
        check_export_path(tmp_path / "a.obj")
    with pytest.raises(OptionError) as info:
        check_export_path(tmp_path / "a.csv", relative=True)
    assert str(info.value) == "target, head_motion and relative apply to glTF output, not to CSV"
    with pytest.raises(OutputError, match="does not exist"):
        check_export_path(tmp_path / "missing" / "a.glb")


def test_overlay_path(tmp_path):
    assert check_overlay(tmp_path / "o.png", frame=0).name == "o.png"
    with pytest.raises(UsageError, match=r"must end in \.png or \.mp4"):
        check_overlay(tmp_path / "o.gif")
    with pytest.raises(OptionError, match="frame must be a frame number >= 0, got -1"):
        check_overlay(tmp_path / "o.png", frame=-1)


def test_target_photos(tmp_path):
    """Target photos must exist; 'self' is the driver's own face; at least one."""
    photo = tmp_path / "face.jpg"
    photo.write_bytes(b"")
    assert target_photo(photo) == photo
    assert check_targets([str(photo), "self"]) == (str(photo), "self")
    with pytest.raises(InputError, match="target photo '.*nobody.jpg' does not exist"):
        check_targets(["self", str(tmp_path / "nobody.jpg")])
    with pytest.raises(OptionError, match="target names no face"):
        check_targets([])


def test_view_server_port():
    from facemime.viewer import ViewServer

    for port in (-1, 65536, "80"):
        with pytest.raises(OptionError, match="port must be a port number 0..65535"):
            ViewServer(None, port=port)


def test_write_animation_refuses(candide, tmp_path):
    """write_animation: the driver's mouth without its frames, a still out of range."""
    from facemime.retarget.animate import demo_performance, write_animation

    script = demo_performance(candide)
    mouth = AnimationOptions(driver=False, settings=ViewSettings(mouth="driver"))
    with pytest.raises(OptionError, match="mouth driver needs the driver's frames"):
        write_animation(script, [], candide, mouth, tmp_path / "a.mp4")
    with pytest.raises(OptionError) as info:
        write_animation(script, [], candide, AnimationOptions(driver=False),
                        tmp_path / "a.png", still=script.n_frames)
    assert info.value.spelled({"still": "--still"}) == (
        f"--still {script.n_frames} is out of range: the driver has {script.n_frames} frames")
    assert list(tmp_path.iterdir()) == []


def test_load_driver_refuses_a_recording_for_a_performance(candide, tmp_path):
    """A PERF.json driver is already fitted: a neutral recording is refused, before the
    file is read."""
    from facemime.retarget.driver import load_driver

    calm = tmp_path / "calm.png"
    calm.write_bytes(b"")
    with pytest.raises(OptionError, match="neutral calibrates a fit"):
        load_driver(tmp_path / "missing.json", candide, FitOptions(neutral=calm))


def test_animation_output(tmp_path):
    """An animation is an MP4, or with a still a PNG; the still is a frame number."""
    from facemime.retarget.animate import check_animation_output

    assert check_animation_output(tmp_path / "a.mp4").name == "a.mp4"
    assert check_animation_output(tmp_path / "a.png", still=0).name == "a.png"
    with pytest.raises(OptionError) as info:
        check_animation_output(tmp_path / "a.gif")
    assert info.value.spelled({"still": "--still"}).startswith(
        "animate output must end in .mp4 (or .png with --still), got '")
    with pytest.raises(OptionError, match="with still the output must end in .png"):
        check_animation_output(tmp_path / "a.mp4", still=3)
    with pytest.raises(OptionError, match="still must be a frame number >= 0, got -1"):
        check_animation_output(tmp_path / "a.png", still=-1)
