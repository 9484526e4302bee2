"""The OpenFace-compatible CSV: OpenFace 2.2's columns and separator, action units from
``data/openface_aus.toml``, head position in millimetres, zeros where no face; read as
OpenFace's readers read it (pandas, py-feat's ``read_openface``)."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose

import factories
from conftest import one_error_line
from facemime.cli import main
from facemime.data import DataError, load_data
from facemime.export.csvfile import FACEMIME_COLUMNS, csv_table, write_csv
from facemime.export.openface_aus import (
    OPENFACE_DETECTED,
    OPENFACE_GRADED,
    au_intensities,
    au_mapping_from_data,
    load_au_mapping,
)
from facemime.fitting.pose import load_unit_set
from facemime.fitting.pose_method import FOCAL_PER_WIDTH, MM_PER_UNIT
from facemime.performance import Camera, Performance

pd = pytest.importorskip("pandas")

UNITS = load_unit_set().ids  # every unit the pose method fits
FAILED = (4, 17, 18)
#: The columns of a pose-method performance with a gaze, as this version writes them.
COLUMNS = (
    "frame, face_id, timestamp, confidence, success, gaze_0_x, gaze_0_y, gaze_0_z, "
    "gaze_1_x, gaze_1_y, gaze_1_z, gaze_angle_x, gaze_angle_y, pose_Tx, pose_Ty, pose_Tz, "
    "pose_Rx, pose_Ry, pose_Rz, AU01_r, AU02_r, AU04_r, AU05_r, AU09_r, AU10_r, AU12_r, "
    "AU15_r, AU17_r, AU20_r, AU23_r, AU25_r, AU26_r, AU45_r, AU01_c, AU02_c, AU04_c, "
    "AU05_c, AU09_c, AU10_c, AU12_c, AU15_c, AU17_c, AU20_c, AU23_c, AU25_c, AU26_c, "
    "AU28_c, AU45_c")
#: py-feat 2.1.5's OpenFace AU columns (feat.utils.openface_AU_columns, the list its
#: ``read_openface`` documents): intensities, then presence sorted by name.
PYFEAT_AU_COLUMNS = [f"AU{a:02d}_r" for a in (1, 2, 4, 5, 6, 7, 9, 10, 12, 14, 15, 17, 20,
                                              23, 25, 26, 45)] + sorted(
    f"AU{a:02d}_c" for a in (1, 2, 4, 5, 6, 7, 9, 10, 12, 14, 15, 17, 20, 23, 25, 26, 28, 45))


def jaw_performance(candide, n=60, seed=1832148575) -> Performance:
    """A seeded pose-method performance: every unit of pose_units.toml near its neutral
    (3% of its range),
    the jaw (AUV11) opening and closing above it, a gaze, frames without a face."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    bounds = load_unit_set()
    neutral = rng.uniform(-0.1, 0.1, len(UNITS)) * bounds.upper
    # Noise of 3% of each unit's range: intensities of about 0.15.
    actions = neutral + rng.normal(0, 0.03, (n, len(UNITS))) * bounds.upper
    jaw = UNITS.index("AUV11")
    actions[:, jaw] = neutral[jaw] + 0.45 * (1 - np.cos(t / 4)) + rng.uniform(0, 0.02, n)
    success = np.ones(n, bool)
    success[list(FAILED)] = False
    per_frame = {
        "actions": actions, "rotation": np.column_stack([10 * np.sin(t / 9), 5 * np.cos(t / 7),
                                                          3 * np.sin(t / 5)]),
        "translation": np.column_stack([300 + 30 * np.sin(t / 6), 250 + 10 * np.cos(t / 4)]),
        "scale": 110 + 5 * np.sin(t / 8), "gaze": rng.uniform(-10, 10, (n, 2, 2)),
        "depth_mm": 500 * MM_PER_UNIT / (110 + 5 * np.sin(t / 8)),
        "confidence": rng.uniform(0.5, 1, n)}
    for name, values in per_frame.items():
        values = np.array(values, dtype=float)
        values[~success] = np.nan
        per_frame[name] = values
    return factories.performance(
        candide, n, units=UNITS, success=success, method="pose", neutral_actions=neutral,
        camera=Camera("weak perspective", 500.0, MM_PER_UNIT), **per_frame)


@pytest.fixture(scope="module")
def jaw(candide):
    return jaw_performance(candide)


def read_openface_csv(path):
    """As pandas users read OpenFace's files."""
    return pd.read_csv(path, skipinitialspace=True)


# -- the mapping ---------------------------------------------------------------------------
def test_mapping_covers_openface_and_takes_its_gains_from_the_bounds():
    """Every OpenFace action unit is mapped or left out with a reason (AU06, AU07, AU14);
    each weight is 5 * sign over the unit's bound in that direction (pose_units.toml)."""
    mapping = load_au_mapping()
    assert set(mapping.aus) | set(mapping.left_out) == set(OPENFACE_DETECTED)
    assert sorted(mapping.left_out) == ["AU06", "AU07", "AU14"]
    assert all(mapping.left_out.values()) and all(mapping.reasons)
    assert list(mapping.graded) == [au in OPENFACE_GRADED for au in mapping.aus]
    bounds = load_unit_set()
    rows = load_data("openface_aus")["aus"]
    for a, au in enumerate(mapping.aus):
        for unit, sign in rows[au]["units"].items():
            i = bounds.ids.index(unit)
            full = bounds.upper[i] if sign > 0 else -bounds.lower[i]
            assert mapping.weights[a, mapping.units.index(unit)] == pytest.approx(5 * sign / full)
        assert np.count_nonzero(mapping.weights[a]) == len(rows[au]["units"])


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["aus"]["AU26"]["units"].update(AUV11=2), "aus.AU26.units.AUV11"),
    (lambda d: d["aus"]["AU26"]["units"].update(AUV7=1), "aus.AU26.units.AUV7"),
    (lambda d: d["aus"].pop("AU45"), "aus"),
    (lambda d: d["left_out"].update(AU26="no"), "aus"),
    (lambda d: d["aus"].update(AU01=d["aus"].pop("AU01")), "aus"),  # AU01 moved last
    (lambda d: d["aus"]["AU28"].pop("intensity"), "aus.AU28.intensity"),
    (lambda d: d["aus"]["AU26"].pop("why"), "aus.AU26"),
    (lambda d: d.update(presence_threshold=5), "presence_threshold"),
])
def test_mapping_errors_name_the_key(edit, key):
    """A broken mapping is refused, naming the key: a sign other than +-1, a unit without
    bounds, a missing or doubly listed action unit, rows out of order, an AU28 graded."""
    data = load_data("openface_aus")
    edit(data)
    with pytest.raises(DataError) as err:
        au_mapping_from_data(data, load_unit_set(), "openface_aus.toml")
    assert err.value.key == key


def test_each_action_unit_follows_its_units():
    """Each row's units moved by half their full range in their direction give 2.5; the
    opposite direction gives 0 (clipped); a row whose units are absent is left out."""
    mapping = load_au_mapping()
    rows = load_data("openface_aus")["aus"]
    bounds = load_unit_set()
    for a, au in enumerate(mapping.aus):
        rel = np.zeros((2, len(UNITS)))
        for unit, sign in rows[au]["units"].items():
            i = UNITS.index(unit)
            full = bounds.upper[i] if sign > 0 else -bounds.lower[i]
            rel[0, i], rel[1, i] = 0.5 * sign * full, -0.5 * sign * full
        aus, intensity = au_intensities(rel, UNITS, mapping)
        assert aus == mapping.aus
        assert intensity[:, a] == pytest.approx([2.5, 0.0]), au
    aus, _ = au_intensities(np.zeros((1, 1)), ("AUV11",), mapping)
    assert aus == ("AU17", "AU25", "AU26")


# -- the file --------------------------------------------------------------------------------
def test_header_cells_and_separator_are_openfaces(jaw, tmp_path):
    """OpenFace's header exactly, ", " between cells, the same count on every line, no
    empty cell and no NaN anywhere."""
    path = write_csv(tmp_path / "jaw.csv", jaw)
    lines = path.read_text().splitlines()
    assert lines[0] == COLUMNS
    assert len(lines) == jaw.n_frames + 1
    width = len(COLUMNS.split(", "))
    for line in lines[1:]:
        cells = line.split(", ")
        assert len(cells) == width and all(re.fullmatch(r"-?\d+(\.\d+)?", c) for c in cells)


def test_action_units_carry_the_motion(jaw, tmp_path):
    """Read as OpenFace's readers do: AU26_r tracks the jaw drop (r > 0.99, and exactly
    5 (AUV11 - neutral) / its bound); every value 0-5, presence 0/1 and 1 exactly above
    the threshold; zeros after the timestamp on the frames without a face."""
    path = write_csv(tmp_path / "jaw.csv", jaw)
    df = read_openface_csv(path)
    ok = jaw.success
    jaw_rel = jaw.action("AUV11") - jaw.neutral_actions[UNITS.index("AUV11")]
    r = np.corrcoef(df["AU26_r"][ok], jaw_rel[ok])[0, 1]
    assert r > 0.99
    upper = load_unit_set().upper[UNITS.index("AUV11")]
    assert_allclose(df["AU26_r"][ok], np.clip(5 * jaw_rel[ok] / upper, 0, 5), atol=1e-4)
    assert df["AU26_r"].max() > 2  # the jaw opens to 0.9 of a bound of 1.3: 3.4
    graded = [c for c in df.columns if c.endswith("_r")]
    present = [c for c in df.columns if c.endswith("_c")]
    assert ((df[graded] >= 0) & (df[graded] <= 5)).all().all()
    assert set(np.unique(df[present])) <= {0, 1}
    for column in graded:
        assert (df[column.replace("_r", "_c")] == (df[column] > 1.0)).all(), column
    assert (df.loc[~ok, ["face_id", "confidence", "success"]].to_numpy() == 0).all()
    assert_allclose(df["timestamp"], jaw.time, atol=1e-6)  # kept, as OpenFace keeps it
    assert (df.loc[~ok, "gaze_0_x":].to_numpy() == 0).all()
    assert (df["frame"] == np.arange(1, jaw.n_frames + 1)).all()
    # The rest of the face stays near its neutral: no other action unit is present.
    others = [c for c in present if c not in ("AU25_c", "AU26_c")]
    assert (df[others] == 0).all().all()


def test_neutral_is_the_performances_reference(candide):
    """Intensities are relative to neutral_actions where the performance has them, else
    to its neutral frame's actions."""
    p = jaw_performance(candide)
    _, with_reference = csv_table(p)
    shifted = dataclasses.replace(p, neutral_actions=p.neutral_actions + 0.1)
    _, lower = csv_table(shifted)
    header, _ = csv_table(p)
    col = header.index("AU26_r")
    upper = load_unit_set().upper[UNITS.index("AUV11")]
    ok = p.success & (with_reference[:, col] > 5 * 0.1 / upper)
    assert_allclose(lower[ok, col], with_reference[ok, col] - 5 * 0.1 / upper, atol=1e-9)
    frame = 30
    by_frame = dataclasses.replace(p, neutral_actions=None, neutral_frame=frame)
    _, table = csv_table(by_frame)
    assert (table[frame, header.index("AU01_r"):] == 0).all()


def test_pose_translation_is_back_projected_in_millimetres(candide):
    """pose_T*: a head at (X, Y, Z) mm, projected by the fit's camera (f 500 px, the
    principal point at the image centre), comes back to 1e-6 mm; the paper method's Z is
    the pose method's estimate from its scale; without the frame size, zeros."""
    rng = np.random.default_rng(7)
    n = 20
    head = np.column_stack([rng.uniform(-80, 80, n), rng.uniform(-60, 60, n),
                            rng.uniform(400, 900, n)])
    f, cx, cy = 500.0, 320.0, 240.0
    uv = np.column_stack([cx + f * head[:, 0] / head[:, 2], cy + f * head[:, 1] / head[:, 2]])
    p = factories.performance(candide, n, translation=uv, depth_mm=head[:, 2], method="pose",
                              camera=Camera("weak perspective", f, MM_PER_UNIT))
    header, table = csv_table(p)
    tx = header.index("pose_Tx")
    assert_allclose(table[:, tx:tx + 3], head, atol=1e-6)
    paper = factories.performance(candide, n, translation=uv, scale=np.full(n, 125.0))
    _, table = csv_table(paper)
    z = FOCAL_PER_WIDTH * 640 * MM_PER_UNIT / 125.0
    assert_allclose(table[:, tx + 2], z)
    assert_allclose(table[:, tx], (uv[:, 0] - 320) * z / (FOCAL_PER_WIDTH * 640))
    blind = dataclasses.replace(paper, source={"path": "x.mp4", "frames": n, "fps": 25.0})
    _, table = csv_table(blind)
    assert (table[:, tx:tx + 3] == 0).all()


# -- OpenFace's readers -------------------------------------------------------------------
def test_pyfeat_column_handling(jaw, tmp_path):
    """As py-feat's read_openface reads a file (read_csv(sep=","), names stripped of
    spaces, AU columns taken by OpenFace's names): every AU column written is one of
    OpenFace's, in its order, numeric; time, pose and gaze columns by OpenFace's names."""
    df = pd.read_csv(write_csv(tmp_path / "jaw.csv", jaw), sep=",")
    df.columns = df.columns.str.strip(" ")
    ours = [c for c in df.columns if c.startswith("AU")]
    assert ours == [c for c in PYFEAT_AU_COLUMNS if c in ours]
    assert sorted(set(PYFEAT_AU_COLUMNS) - set(ours)) == [
        "AU06_c", "AU06_r", "AU07_c", "AU07_r", "AU14_c", "AU14_r"]
    assert all(df[c].dtype.kind in "if" for c in df.columns)
    assert {"frame", "timestamp", "confidence", "success", "pose_Tx", "pose_Rz",
            "gaze_angle_x"} <= set(df.columns)
    assert_allclose(df["AU26_r"], read_openface_csv(tmp_path / "jaw.csv")["AU26_r"])


def test_pyfeat_read_openface(jaw, tmp_path):
    """py-feat's own reader, where it imports: the poses, the time and every AU column
    written, as pandas reads them. (Its ``Fex.aus`` lists all 35 of OpenFace's AU
    columns, so on a facemime file, which leaves out AU06, AU07 and AU14, it needs
    ``au_columns`` set to the columns there.)"""
    try:
        from feat.utils.io import read_openface
    except Exception as err:  # py-feat absent, or its torchvision built for another torch
        pytest.skip(f"py-feat's reader does not import here: {type(err).__name__}: {err}")
    path = write_csv(tmp_path / "jaw.csv", jaw)
    fex = read_openface(str(path))
    expected = read_openface_csv(path)
    ours = [c for c in expected.columns if c.startswith("AU")]
    assert_allclose(fex.poses.to_numpy(dtype=float),
                    expected.loc[:, "pose_Tx":"pose_Rz"].to_numpy(), atol=1e-9)
    assert_allclose(fex.time.to_numpy(dtype=float),
                    expected[["frame", "timestamp"]].to_numpy(), atol=1e-9)
    assert_allclose(fex[ours].to_numpy(dtype=float), expected[ours].to_numpy())
    with pytest.raises(KeyError):
        fex.aus  # noqa: B018 - OpenFace's full list, three of them not written
    fex.au_columns = ours
    assert_allclose(fex.aus.to_numpy(dtype=float), expected[ours].to_numpy())


# -- the command line ---------------------------------------------------------------------
def test_cli_export_layouts(jaw, tmp_path, capsys):
    """export -o x.csv: OpenFace's table by default, --layout facemime the fit's own;
    --layout with glTF output refused in one line, nothing written."""
    perf = tmp_path / "perf.json"
    jaw.save(perf)
    assert main(["export", str(perf), "-o", str(tmp_path / "a.csv")]) == 0
    assert (tmp_path / "a.csv").read_text().splitlines()[0] == COLUMNS
    assert main(["export", str(perf), "-o", str(tmp_path / "b.csv"), "--layout",
                 "facemime"]) == 0
    header = (tmp_path / "b.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == (*FACEMIME_COLUMNS, "depth_mm", *UNITS)
    capsys.readouterr()
    assert main(["export", str(perf), "-o", str(tmp_path / "c.glb"), "--layout",
                 "openface"]) == 2
    assert "--layout applies to CSV output" in one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "c.glb").exists()


# -- a real fit ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def grid_perf(shared_track, candide):
    from facemime.fitting import fit

    return fit(shared_track("grid/bbaf2n.mpg"), candide)


def test_real_fit_of_a_grid_clip(grid_perf, tmp_path):
    """GRID bbaf2n (a speaker, 75 frames, 360x288), fitted by the pose method.

    Observed: every frame a face; pose_Tz 316-324 mm, pose_Tx -28 to -26 mm; AU26_r up to
    1.37, AU26_c on 6.7% of the frames (the widest syllables), AU45_c on 10.7% (its
    blinks), AU04_c and AU12_c on none, every intensity's median under 0.4. Bounds: the
    head 0.2-1.5 m away and inside the frame; AU26_r's maximum 0.8-5, AU26_c on 2-70%,
    AU45_c on 2-25%, AU04_c and AU12_c under 10%, every median under 1.
    """
    df = read_openface_csv(write_csv(tmp_path / "grid.csv", grid_perf))
    assert (df["success"] == 1).all()
    assert df["pose_Tz"].between(200, 1500).all()
    half_width = grid_perf.source["width"] / 2 * df["pose_Tz"] / grid_perf.camera.focal_px
    assert (df["pose_Tx"].abs() < half_width).all()
    assert 0.8 <= df["AU26_r"].max() <= 5
    assert 0.02 <= df["AU26_c"].mean() <= 0.7
    assert 0.02 <= df["AU45_c"].mean() <= 0.25
    assert df["AU04_c"].mean() < 0.1 and df["AU12_c"].mean() < 0.1
    graded = [c for c in df.columns if c.endswith("_r")]
    assert len(graded) == 14 and (df[graded].median() < 1).all()
