"""Animation: targets, retargeting, views, the animate and demo commands, the round trip."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from conftest import one_error_line, shared_file
from facemime.cli import main
from facemime.errors import InputError
from facemime.fitting import fit
from facemime.model.candide import model_to_image, rotation_matrix_degrees
from facemime.performance import Performance
from facemime.performance.series import fill_missing, relative_actions
from facemime.render.compose import ViewSettings, front_view, profile_frame, profile_view
from facemime.retarget.target import Target
from facemime.tracking.tracker import track


@pytest.fixture(scope="module")
def audrey(candide, landmarker_path) -> Target:
    return Target.from_photo(shared_file("data", "images", "audrey.jpg"), candide,
                             landmarker=landmarker_path)


@pytest.fixture(scope="module")
def grid_clip():
    return shared_file("data", "videos", "grid", "id2_vcd_swwp2s.mpg")


@pytest.fixture(scope="module")
def grid_perf(grid_clip, candide, landmarker_path) -> Performance:
    return fit(track(grid_clip, landmarker=landmarker_path), candide, vertices=True)


def test_target_from_photo(audrey, candide, landmarker_path):
    """A target photo: its texture coordinates are its fitted mask posed in the photo, and
    that mask's eye and mouth corners lie where MediaPipe, run on the photo on its own,
    puts them (within 6% of the eye-corner distance; observed at most 3.5%)."""
    assert audrey.uv.shape == (113, 2)
    g = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    screen = model_to_image(g, audrey.scale, audrey.rotation, audrey.translation)
    np.testing.assert_allclose(screen[:, :2], audrey.uv, atol=1e-6)
    seen = track(shared_file("data", "images", "audrey.jpg"),
                 landmarker=landmarker_path).landmarks[0, :, :2]
    # CANDIDE's outer and inner eye corners and outer lip corners, subject's left then
    # right, and MediaPipe's same points.
    pairs = {20: 263, 53: 33, 23: 362, 56: 133, 31: 291, 64: 61}
    eyes = np.linalg.norm(seen[263] - seen[33])
    off = [np.linalg.norm(audrey.uv[v] - seen[m]) / eyes for v, m in pairs.items()]
    assert max(off) < 0.06, off


def test_target_without_a_face_is_an_input_error(candide, landmarker_path):
    """dogs.jpg as a target: InputError naming the file (exit code 2)."""
    with pytest.raises(InputError, match="dogs.jpg.*no face") as info:
        Target.from_photo(shared_file("data", "images", "dogs.jpg"), candide,
                          landmarker=landmarker_path)
    assert info.value.exit_code == 2


def test_front_view_at_rest_is_the_photo(audrey, candide):
    """With no expression the composited front view equals the resized photo (the mask
    is textured from where it sits), but for resampling at the seam."""
    settings = ViewSettings(size=256)
    g = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    view = front_view(audrey, g, candide.oriented_triangles(), settings).astype(int)
    h, w = audrey.image.shape[:2]
    f = 256 / max(h, w)
    cw, ch = round(w * f), round(h * f)
    photo = np.asarray(Image.fromarray(np.asarray(audrey.image)).resize((cw, ch),
                                                                       Image.LANCZOS)).astype(int)
    x0 = round((256 - cw) / 2)
    diff = np.abs(view[:, x0:x0 + cw] - photo)
    assert np.median(diff) == 0 and np.percentile(diff, 99) <= 12


def test_jaw_drop_changes_the_mouth_only(audrey, candide):
    """Jaw drop moves pixels around the mouth and chin, and none near the eyes."""
    settings = ViewSettings(size=256)
    tri = candide.oriented_triangles()
    rest_mask = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    rest = front_view(audrey, rest_mask, tri, settings)
    alpha = audrey.rest_alpha.copy()
    alpha[candide.action_unit_index("AUV11")] += 0.8
    open_ = front_view(audrey, candide.deform(sigma=audrey.shape_units, alpha=alpha), tri,
                       settings)
    changed = np.abs(open_.astype(int) - rest.astype(int)).max(axis=2) > 30
    f = 256 / max(audrey.image.shape[:2])
    eye_y = audrey.uv[[20, 53], 1].mean() * f
    mouth_y = audrey.uv[[31, 64], 1].mean() * f
    ys, _ = np.nonzero(changed)
    assert changed.sum() > 200
    assert ys.min() > eye_y + 0.3 * (mouth_y - eye_y)


def test_profile_view_is_lit_and_framed(audrey, candide):
    """The profile view shows the mask on the background, shaded, and holds still."""
    settings = ViewSettings(size=200)
    g = candide.deform(sigma=audrey.shape_units, alpha=audrey.rest_alpha)
    framing = profile_frame(g, settings.yaw, settings.size)
    lit = profile_view(audrey, g, candide.oriented_triangles(), settings, framing)
    flat = profile_view(audrey, g, candide.oriented_triangles(),
                        ViewSettings(size=200, light=False), framing)
    background = np.all(lit == lit[0, 0], axis=2)
    assert 0.1 < 1 - background.mean() < 0.7
    assert np.abs(lit.astype(int) - flat.astype(int)).mean() > 2


def test_relative_actions_and_holding_missing_frames():
    """Units relative to the neutral frame; a gap holds for 1 s, then eases to zero."""
    actions = np.array([[0.2], [0.5], [np.nan], [np.nan], [np.nan], [np.nan]])
    success = np.array([True, True, False, False, False, False])
    t = np.array([0.0, 0.1, 0.5, 1.0, 1.35, 2.0])
    filled = fill_missing(actions - 0.2, success, t, hold_s=1.0, ease_s=0.5)
    np.testing.assert_allclose(filled[:4, 0], [0.0, 0.3, 0.3, 0.3])
    assert 0 < filled[4, 0] < 0.3 and filled[5, 0] == 0.0


def test_animate_writes_a_browser_playable_mp4(grid_clip, tmp_path, candide_path,
                                               landmarker_path):
    """animate: H.264 yuv420p MP4, the driver's frame count and rate, a labelled grid."""
    import av

    out = tmp_path / "anim.mp4"
    assert main(["animate", str(grid_clip), "--target",
                 str(shared_file("data", "images", "audrey.jpg")), "-o", str(out),
                 "--size", "128", "-q"]) == 0
    with av.open(str(out)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.codec_context.pix_fmt == "yuv420p"
        assert float(stream.average_rate) == pytest.approx(25.0)
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    assert len(frames) == 75
    assert frames[0].shape == (128, 3 * 128, 3)  # driver, front, profile


def test_animate_still_and_frames_dir(grid_clip, tmp_path, candide_path, landmarker_path):
    """--still N -o FIG.png writes one grid; --frames-dir writes every frame as PNG."""
    still = tmp_path / "still.png"
    target = str(shared_file("data", "images", "audrey.jpg"))
    assert main(["animate", str(grid_clip), "--target", target, "-o", str(still),
                 "--still", "40", "--views", "profile", "--size", "96", "-q"]) == 0
    assert Image.open(still).size == (2 * 96, 96)
    frames = tmp_path / "frames"
    assert main(["animate", str(grid_clip), "--target", target, "--target", "self",
                 "-o", str(tmp_path / "a.mp4"), "--frames-dir", str(frames),
                 "--views", "front", "--size", "64", "-q"]) == 0
    pngs = sorted(frames.glob("frame_*.png"))
    assert len(pngs) == 75 and Image.open(pngs[0]).size == (3 * 64, 64)


@pytest.mark.parametrize(("args", "message"), [
    (["--target", "{dogs}", "-o", "{tmp}/a.mp4"], "no face"),
    (["--target", "{tmp}/missing.jpg", "-o", "{tmp}/a.mp4"], "does not exist"),
    (["--target", "{audrey}", "-o", "{tmp}/no/such/a.mp4"], "does not exist"),
    (["--target", "{audrey}", "-o", "{tmp}/a.gif"], "must end in .mp4"),
    (["--target", "{audrey}", "-o", "{tmp}/a.mp4", "--still", "3"], "must end in .png"),
    (["--target", "{audrey}", "-o", "{tmp}/a.png", "--still", "999"], "out of range"),
    (["--target", "{audrey}", "-o", "{tmp}/a.mp4", "--views", "side"], "front, profile"),
])
def test_animate_bad_input(args, message, grid_clip, tmp_path, capsys, candide_path,
                           landmarker_path):
    """Bad targets, outputs and options: one line, exit 2, nothing written."""
    names = {"dogs": shared_file("data", "images", "dogs.jpg"),
             "audrey": shared_file("data", "images", "audrey.jpg"), "tmp": tmp_path}
    argv = ["animate", str(grid_clip)] + [a.format(**names) for a in args] + ["-q"]
    assert main(argv) == 2
    assert message in one_error_line(capsys.readouterr().err)
    assert not [p for p in tmp_path.rglob("*") if p.suffix in (".mp4", ".png")]


def test_round_trip_rendered_video_fits_back(grid_perf, grid_clip, audrey, candide, tmp_path,
                                             landmarker_path):
    """The honest test: animate a target from GRID, then fit the rendered video.

    Its action units follow the driver's (Pearson r; jaw drop at least 0.8, observed
    0.95 at 320 px), and the target keeps its identity: the shape units fitted on the
    rendered face stay close to those fitted on the photo.
    """
    out = tmp_path / "round.mp4"
    assert main(["animate", str(grid_clip), "--target",
                 str(shared_file("data", "images", "audrey.jpg")), "--views", "front",
                 "--no-driver", "--size", "320", "-o", str(out), "-q"]) == 0
    rendered_track = track(out, landmarker=landmarker_path)
    rendered = fit(rendered_track, candide)  # the pose method, as animate fitted the driver
    assert rendered.n_fitted == 75 and rendered.method == grid_perf.method == "pose"
    a, b = relative_actions(grid_perf), relative_actions(rendered)
    r = {u: np.corrcoef(a[:, i], b[:, i])[0, 1] for i, u in enumerate(grid_perf.action_unit_ids)}
    assert r["AUV11"] >= 0.8, r
    # The mouth units carry GRID's speech (observed r 0.76 to 0.95); units that barely
    # move in this clip (the brows) or share their motion with others are not compared.
    mouth = [u for u in ("AUV0", "AUV11", "AUV2", "AUV14")
             if np.nanstd(a[:, grid_perf.action_unit_ids.index(u)]) > 0.05]
    assert len(mouth) >= 3 and all(r[u] >= 0.6 for u in mouth), r
    # Identity: the shape units fitted on the rendered face stay close to the photo's.
    fitted = [candide.shape_unit_index(u) for u in rendered.shape_units_fitted]
    photo_sigma = audrey.shape_units[fitted]
    # observed: at most 0.037 apart (SU11 mouth width), both fitted by the pose method
    assert np.abs(rendered.shape_units[fitted] - photo_sigma).max() < 0.1


def test_demo_writes_video_and_still(tmp_path, candide_path, landmarker_path, capsys):
    """facemime demo: the astronaut animated by the script, as MP4 and a still."""
    import av

    from facemime.model.files import load_candide
    from facemime.retarget.animate import demo_performance

    out = tmp_path / "demo.mp4"
    assert main(["demo", "-o", str(out), "--size", "96", "-q"]) == 0
    assert out.exists() and (tmp_path / "demo.png").exists()
    with av.open(str(out)) as container:
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    script = demo_performance(load_candide(candide_path))
    assert len(frames) == script.n_frames  # every frame of the script, none dropped
    # The face moves: frames differ from the first (neutral) one, the most at the
    # script's strongest expression, which is the still.
    change = [np.abs(f.astype(int) - frames[0].astype(int)).mean() for f in frames]
    strongest = int(np.nanargmax(np.nansum(np.abs(script.actions), axis=1)))
    assert change[strongest] > 1.0 and max(change) > 1.0
    still = np.asarray(Image.open(tmp_path / "demo.png").convert("RGB")).astype(int)
    assert np.abs(still - frames[strongest].astype(int)).mean() < 3.0  # H.264 aside
    assert "demo:" in capsys.readouterr().out


def test_demo_without_scikit_image_says_how(tmp_path, monkeypatch, capsys):
    """scikit-image is the demo extra: without it the demo exits 2 with one line that says
    how to install it, and writes nothing."""
    import sys

    monkeypatch.setitem(sys.modules, "skimage", None)  # import skimage raises ImportError
    out = tmp_path / "demo.mp4"
    assert main(["demo", "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert one_error_line(err).startswith("facemime: error: ")
    assert "pip install 'facemime[demo]'" in err
    assert list(tmp_path.iterdir()) == []


def test_profile_occlusion_the_nose_hides_the_far_cheek(candide):
    """CANDIDE turned by 70 degrees: triangles of the far cheek lose pixels to the nose.

    Of the pixels the far-side triangles (all vertices at x > 0.1, the subject's left)
    would cover on their own, some are owned by nearer triangles, among them triangles
    of the nose (around the tip, vertex 5).
    """
    from facemime.model.candide import rotation_matrix
    from facemime.render.cpu import rasterize

    tri = candide.oriented_triangles()
    p = candide.vertices @ rotation_matrix(np.radians(70.0), 0.0, 0.0).T
    size = 400
    screen = np.stack([(p[:, 0] + 1.0) * size / 2, (1.2 - p[:, 1]) * size / 2.4,
                       p[:, 2] * size / 2], axis=1)
    raster = rasterize(screen, tri, size, size)
    far = np.flatnonzero((candide.vertices[tri][:, :, 0] > 0.1).all(axis=1))
    nose = {k for k, t in enumerate(tri) if 5 in t or 6 in t}
    stolen = np.zeros((size, size), bool)
    for k in far:
        alone = rasterize(screen, tri[[k]], size, size).covered
        stolen |= alone & (raster.triangle != k)
    owners = set(np.unique(raster.triangle[stolen]).tolist()) - {-1}
    assert stolen.sum() > 200
    assert owners & nose, "the nose hides none of the far cheek"


@pytest.mark.parametrize(("name", "warned"), [("audrey.jpg", False), ("SeanConnery.jpg", False),
                                              ("single_face.jpg", True)])
def test_non_neutral_target_warns(name, warned, candide, landmarker_path, caplog):
    """A smiling target photo is accepted with a warning; neutral ones without."""
    with caplog.at_level("WARNING", logger="facemime"):
        Target.from_photo(shared_file("data", "images", name), candide,
                          landmarker=landmarker_path)
    said = [r.getMessage() for r in caplog.records if "does not look neutral" in r.getMessage()]
    assert bool(said) == warned, said


def test_several_faces_in_a_target_warns(candide, landmarker_path, caplog):
    """A target photo with several faces: the largest is used, with a warning."""
    with caplog.at_level("WARNING", logger="facemime"):
        target = Target.from_photo(shared_file("data", "images", "multi_face.jpg"), candide,
                                   landmarker=landmarker_path)
    assert any("faces: animating the largest" in r.getMessage() for r in caplog.records)
    assert np.isfinite(target.uv).all()


def test_driver_running_short_keeps_the_layout(audrey, candide):
    """A driver video shorter than its performance: every frame keeps the same size."""
    from facemime.retarget.animate import AnimationOptions, animation_frames, demo_performance

    perf = demo_performance(candide)
    options = AnimationOptions(views=("front",), settings=ViewSettings(size=64))
    images = [np.zeros((48, 64, 3), np.uint8)] * 2
    shapes = {f.shape for f in animation_frames(perf, [audrey], candide, options,
                                                driver_images=images, frames=range(4))}
    assert shapes == {(64, 128, 3)}


def test_head_motion_follows_the_driver(grid_perf, audrey, candide):
    """--head-motion: the target's pose is its own at the driver's neutral frame and
    moves by the driver's change of rotation, scale and position elsewhere."""
    from facemime.retarget.animate import _head_pose

    k = grid_perf.neutral_frame
    scale, rotation, translation = _head_pose(grid_perf, audrey, k)
    assert scale == pytest.approx(audrey.scale)
    np.testing.assert_allclose(rotation, audrey.rotation)
    np.testing.assert_allclose(translation, audrey.translation)
    i = int(np.nanargmax(np.abs(grid_perf.rotation[:, 2] - grid_perf.rotation[k, 2])))
    scale, rotation, _ = _head_pose(grid_perf, audrey, i)
    # The target turns by what the driver turned since its neutral frame: composed.
    moved = rotation_matrix_degrees(rotation) @ rotation_matrix_degrees(audrey.rotation).T
    np.testing.assert_allclose(moved, rotation_matrix_degrees(grid_perf.rotation[i])
                               @ rotation_matrix_degrees(grid_perf.rotation[k]).T, atol=1e-12)
    assert scale / audrey.scale == pytest.approx(grid_perf.scale[i] / grid_perf.scale[k])


def test_head_motion_composes_rotations(grid_perf, audrey):
    """A target photo turned 20 degrees, a driver whose neutral frame is turned 45 and
    which then nods by 20 and rolls by 10: the target turns by the same rotation
    (R_i R_k^T R_t), which adding and subtracting the angles misses by degrees."""
    import dataclasses

    from facemime.retarget.animate import _head_pose

    k = grid_perf.neutral_frame
    i = (k + 1) % grid_perf.n_frames
    rotation = np.array(grid_perf.rotation, dtype=np.float64)
    rotation[k], rotation[i] = [45.0, 0.0, 0.0], [45.0, 20.0, 10.0]
    perf = dataclasses.replace(grid_perf, rotation=rotation)
    target = dataclasses.replace(audrey, rotation=np.array([20.0, 0.0, 0.0]))
    _, turned, _ = _head_pose(perf, target, i)
    want = (rotation_matrix_degrees(rotation[i]) @ rotation_matrix_degrees(rotation[k]).T
            @ rotation_matrix_degrees(target.rotation))
    np.testing.assert_allclose(rotation_matrix_degrees(turned), want, atol=1e-12)
    added = rotation_matrix_degrees(target.rotation + rotation[i] - rotation[k])
    error = np.degrees(np.arccos(np.clip((np.trace(added.T @ want) - 1) / 2, -1, 1)))
    assert error > 5.0, error


def test_animate_options_together(grid_clip, tmp_path, candide_path, landmarker_path):
    """--head-motion --no-overlay --no-light --yaw 40 --renderer cpu: a still, as asked."""
    out = tmp_path / "s.png"
    assert main(["animate", str(grid_clip), "--target",
                 str(shared_file("data", "images", "audrey.jpg")), "-o", str(out),
                 "--still", "30", "--head-motion", "--no-overlay", "--no-light", "--yaw", "40",
                 "--renderer", "cpu", "--size", "96", "-q"]) == 0
    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.shape == (96, 3 * 96, 3)
    assert image[:, 2 * 96:].std() > 5  # the profile cell shows a face


def test_driver_cell_is_the_drawn_frame_resized(grid_perf, grid_clip, candide):
    """The driver cell: the fitted mesh drawn on the full frame, then resized (bilinear)
    and centred, as drawing, resizing and pasting one after the other would give."""
    from facemime.render.draw import draw_mesh
    from facemime.retarget.animate import _driver_cell
    from facemime.tracking.frames import open_frames

    image = next(f.image for f in open_frames(grid_clip) if f.index == 10)
    mesh = grid_perf.vertices_2d[10]
    cell = _driver_cell(image, mesh, candide.triangles, 128)
    h, w = image.shape[:2]
    small = np.asarray(Image.fromarray(draw_mesh(image, mesh, candide.triangles))
                       .resize((128, round(h * 128 / w)), Image.BILINEAR))
    top = (128 - small.shape[0]) // 2
    np.testing.assert_array_equal(cell[top:top + small.shape[0]], small)
    assert not cell[:top].any() and not cell[top + small.shape[0]:].any()
    # The mesh is there: the cell differs from the bare frame's.
    assert not np.array_equal(cell, _driver_cell(image, None, candide.triangles, 128))


def test_seam_blur_is_twice_a_box_blur_along_each_axis():
    """The seam's blur equals a direct box convolution with edges repeated, twice, and
    blurs each channel of a colour image as it blurs one."""
    from facemime.render.cpu import box_blur

    rng = np.random.default_rng(40213)
    mask = (rng.random((37, 52)) > 0.6).astype(np.float32)
    for radius in (1, 3, 6):
        ref = mask.astype(np.float64)
        kernel = np.ones(2 * radius + 1) / (2 * radius + 1)
        for _ in range(2):
            for axis in (0, 1):
                pad = [(0, 0), (0, 0)]
                pad[axis] = (radius, radius)
                ref = np.apply_along_axis(np.convolve, axis, np.pad(ref, pad, mode="edge"),
                                          kernel, mode="valid")
        np.testing.assert_allclose(box_blur(mask, radius), ref, atol=1e-5)
        colour = np.stack([mask, 1 - mask, 0.5 * mask], axis=-1)
        np.testing.assert_allclose(box_blur(colour, radius)[..., 1], box_blur(1 - mask, radius),
                                   atol=1e-6)


def test_grid_pastes_each_cell_with_its_label():
    """The grid holds each cell with its label, as draw_label draws it, in order."""
    from facemime.render.compose import BACKGROUND, LABEL_COLOUR, grid
    from facemime.render.draw import draw_label

    rng = np.random.default_rng(7)
    cells = [rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for _ in range(3)]
    labels = ["driver", "a front", "a profile (no driver face)"]
    out = grid(cells, labels, columns=2)
    assert out.shape == (128, 128, 3)
    for i, (cell, label) in enumerate(zip(cells, labels, strict=True)):
        r, c = divmod(i, 2)
        np.testing.assert_array_equal(out[r * 64:(r + 1) * 64, c * 64:(c + 1) * 64],
                                      draw_label(cell, label, colour=LABEL_COLOUR))
    assert (out[64:, 64:] == BACKGROUND).all()  # the empty slot
