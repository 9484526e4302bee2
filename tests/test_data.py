"""The data files: one TOML loader, its errors, and every shipped file through its reader."""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pytest

from facemime.data import (
    as_indices,
    as_number,
    as_table,
    as_text,
    check_keys,
    data_names,
    load_data,
    parse_data,
    toml_string,
)
from facemime.errors import DataError, FacemimeError
from facemime.model import vertices
from facemime.model.vertices import named_vertices_from_data

SHIPPED = ("arkit", "candide_vertices", "dlib68_candide", "mediapipe_candide_dense",
           "mediapipe_candide_paper", "mediapipe_regions", "neutral_regions", "openface_aus",
           "pose_units", "smoothing", "vrm")


# -- the loader ---------------------------------------------------------------------
def test_malformed_toml_names_the_file_and_position():
    with pytest.raises(DataError, match=r"^broken\.toml: not valid TOML: .*line 3") as err:
        parse_data("# fine\na = 1\nb = [1, 2 3]\n", "broken.toml")
    assert err.value.file == "broken.toml" and err.value.line == 3
    assert err.value.column is not None
    assert isinstance(err.value, FacemimeError) and isinstance(err.value, ValueError)
    with pytest.raises(DataError, match=r"x\.toml: .*line 2"):
        parse_data("a = 1\na = 2\n", "x.toml")  # a key given twice


def test_unknown_data_file_is_a_data_error():
    with pytest.raises(DataError, match=r"nope\.toml: no such data file"):
        load_data("nope")
    with pytest.raises(DataError, match="lower-case"):
        load_data("../pyproject")


def test_load_data_gives_a_fresh_copy():
    first = load_data("mediapipe_candide_paper")
    first["points"].clear()
    assert len(load_data("mediapipe_candide_paper")["points"]) == 24


def test_schema_checks_name_the_key():
    check_keys({"a": 1, "b": 2}, "f.toml", "t", required=("a",), optional=("b",))
    with pytest.raises(DataError, match=r"^f\.toml: t: lacks a$") as err:
        check_keys({"b": 2}, "f.toml", "t", required=("a",), optional=("b",))
    assert err.value.key == "t"
    with pytest.raises(DataError, match=r"^f\.toml: has unknown c; expected a$"):
        check_keys({"a": 1, "c": 2}, "f.toml", "", required=("a",))
    assert as_number(2, "f", "k") == 2.0 and isinstance(as_number(2, "f", "k"), float)
    assert as_text("x", "f", "k") == "x" and as_text("", "f", "k", empty=True) == ""
    assert as_table({}, "f", "k") == {}
    assert as_indices([3, 0], "f", "k", length=2) == (3, 0)
    for bad, check in ((True, as_number), ("1", as_number), (" ", as_text), ([], as_table),
                       ([1, -1], as_indices), ([1.0], as_indices), ([True], as_indices)):
        with pytest.raises(DataError, match=r"f: k: must be"):
            check(bad, "f", "k")
    with pytest.raises(DataError, match="must have 3 entries"):
        as_indices([1], "f", "k", length=3)


@pytest.mark.parametrize("value", ["plain", 'a "quote" and \\ back', "tab\tnew\nline\x7f\x01",
                                   "ünïcode"])
def test_toml_string_reads_back(value):
    assert parse_data(f"s = {toml_string(value)}\n", "s.toml") == {"s": value}


def test_mediapipe_regions_are_known_and_apart():
    from facemime.fitting.dense import REGIONS, regions_from_data

    regions = {name: [i] for i, name in enumerate(REGIONS)}
    assert regions_from_data({"regions": regions}) == {n: (i,) for i, n in enumerate(REGIONS)}
    with pytest.raises(DataError, match=r"^mediapipe_regions\.toml: regions: has unknown nose"):
        regions_from_data({"regions": {**regions, "nose": [1]}})
    with pytest.raises(DataError, match=r"^mediapipe_regions\.toml: regions: lacks lip_corners"):
        regions_from_data({"regions": {k: v for k, v in regions.items() if k != "lip_corners"}})
    with pytest.raises(DataError, match=r"regions\.lower_lid: landmark 0 is in upper_lid too"):
        regions_from_data({"regions": {**regions, "lower_lid": [0]}})


# -- every shipped file -------------------------------------------------------------
def test_every_data_file_loads_through_its_reader():
    """The shipped files are TOML, and each reader accepts its own."""
    from facemime.channels import channel_map_from_data, vrm_map_from_data
    from facemime.export.openface_aus import au_mapping_from_data
    from facemime.fitting.correspondence import TABLES, correspondences_from_data
    from facemime.fitting.dense import regions_from_data
    from facemime.fitting.neutral import region_table_from_data
    from facemime.fitting.pose import load_unit_set, unit_set_from_data
    from facemime.fitting.smoothing import groups_from_data

    assert data_names() == SHIPPED
    readers = {name: correspondences_from_data for name in TABLES}
    readers.update(candide_vertices=named_vertices_from_data,
                   mediapipe_regions=regions_from_data,
                   neutral_regions=region_table_from_data, pose_units=unit_set_from_data,
                   smoothing=groups_from_data, arkit=channel_map_from_data,
                   vrm=vrm_map_from_data,
                   openface_aus=lambda data, file: au_mapping_from_data(data, load_unit_set(),
                                                                        file))
    assert set(readers) == set(SHIPPED)
    sizes = {"mediapipe_candide_paper": 24, "dlib68_candide": 20, "vrm": 17}
    for name in SHIPPED:
        data = load_data(name)
        assert isinstance(data, dict) and data, name
        read = readers[name](data, name if name in TABLES else f"{name}.toml")
        if name in sizes:
            assert len(read) == sizes[name]


def test_a_malformed_shipped_file_names_itself(monkeypatch, tmp_path):
    """A broken file in the package is a DataError with its name and the TOML position."""
    import facemime.data as data

    (tmp_path / "smoothing.toml").write_text("[groups.rotation]\nbeta = = 1\n", "utf-8")
    monkeypatch.setattr(data, "resources", SimpleNamespace(files=lambda package: tmp_path))
    data._parsed.cache_clear()
    try:
        with pytest.raises(DataError, match=r"^smoothing\.toml: not valid TOML: .*line 2"):
            load_data("smoothing")
    finally:
        data._parsed.cache_clear()


# -- CANDIDE-3's named vertices -------------------------------------------------------
#: What the code held as literals before the names moved to data/candide_vertices.toml.
OLD_LITERALS = {
    "LEFT_EYE_CORNERS": (20, 23), "RIGHT_EYE_CORNERS": (53, 56),
    "OUTER_EYE_CORNERS": (20, 53), "MOUTH_LOOP": (88, 81, 87, 82, 89, 84, 40, 83),
    "INNER_LIP_LEFT": (81, 83), "INNER_LIP_MIDLINE": (87, 40), "INNER_LIP_RIGHT": (82, 84),
    "MOUTH_CORNERS": (31, 64), "NOSE_TIP": 5, "CHIN": 10,
}
OLD_EYES = (
    ("left", 20, 23, (97, 21, 105), (99, 22, 107), (95, 19, 103), (101, 24, 109),
     (67, 68, 71, 72)),
    ("right", 53, 56, (98, 54, 106), (100, 55, 108), (96, 52, 104), (102, 57, 110),
     (69, 70, 73, 74)),
)


def _plain(value):
    """Whether a value is an int or nested tuples of ints (never numpy, never a list)."""
    if isinstance(value, tuple):
        return all(_plain(v) for v in value)
    return type(value) is int


def test_named_vertices_are_the_old_literals():
    for name, value in OLD_LITERALS.items():
        assert getattr(vertices, name) == value, name
        assert _plain(getattr(vertices, name)), name
    for eye, old in zip(vertices.EYES, OLD_EYES, strict=True):
        assert (eye.side, eye.outer, eye.inner, eye.upper, eye.lower, eye.crease, eye.below,
                eye.eyeball) == old
        assert _plain((eye.outer, eye.inner, eye.upper, eye.lower, eye.crease, eye.below,
                       eye.eyeball))


def test_modules_take_their_vertices_from_the_names():
    """The constants the modules kept hold the old values, now from model.vertices."""
    from facemime.fitting import activity, dense, gaze, paper
    from facemime.render import compose, eyes, mouth
    from facemime.retarget import contacts

    assert paper.LEFT_EYE_CORNERS == (20, 23) and paper.RIGHT_EYE_CORNERS == (53, 56)
    assert activity.EYE_CORNERS == (20, 53)
    assert (dense._LEFT_OUTER, dense._RIGHT_OUTER, dense._LEFT_INNER) == (20, 53, 23)
    assert gaze.MODEL_CORNERS == ((20, 23), (53, 56))
    assert mouth.LOOP == compose.MOUTH_LOOP == (88, 81, 87, 82, 89, 84, 40, 83)
    assert mouth._PAIRS == ((81, 83), (87, 40), (82, 84)) and mouth.CHIN == 10
    assert contacts.EYES == (("FAP19", ((21, 22), (97, 99), (105, 107))),
                             ("FAP20", ((54, 55), (98, 100), (106, 108))))
    assert contacts.LIP_PAIRS == (((87, 40), "FAP5"), ((81, 83), "FAP10"),
                                  ((82, 84), "FAP11"))
    assert contacts.CORNERS == ((31, "FAP59"), (64, "FAP60"))
    assert eyes.load_eyes() is vertices.EYES


def test_named_vertices_lie_where_their_names_say(candide):
    """Left is +x, right -x, the midline x = 0; the inner lips coincide at rest."""
    v = candide.vertices
    for eye, sign in zip(vertices.EYES, (1, -1), strict=True):
        parts = (eye.outer, eye.inner, *eye.upper, *eye.lower, *eye.crease, *eye.below,
                 *eye.eyeball)
        assert all(0 <= p < candide.n_vertices for p in parts)
        assert (np.sign(v[list(parts), 0]) == sign).all()
        assert abs(v[eye.outer, 0]) > abs(v[eye.inner, 0])
    assert v[vertices.MOUTH_CORNERS[0], 0] > 0 > v[vertices.MOUTH_CORNERS[1], 0]
    for upper, lower in (vertices.INNER_LIP_LEFT, vertices.INNER_LIP_MIDLINE,
                         vertices.INNER_LIP_RIGHT):
        np.testing.assert_array_equal(v[upper], v[lower])
    assert v[vertices.INNER_LIP_LEFT[0], 0] > 0 > v[vertices.INNER_LIP_RIGHT[0], 0]
    midline = (vertices.NOSE_TIP, vertices.CHIN, *vertices.INNER_LIP_MIDLINE)
    assert (v[list(midline), 0] == 0).all()
    assert int(np.argmax(v[:, 2])) == vertices.NOSE_TIP


def test_named_vertices_from_data_rejects_bad_files():
    good = load_data("candide_vertices")
    assert named_vertices_from_data(good) == vertices.NAMED

    def broken(path: str, value):
        data = load_data("candide_vertices")
        *parents, last = path.split(".")
        table = data
        for key in parents:
            table = table[key]
        if value is None:
            del table[last]
        else:
            table[last] = value
        return data

    bad = {
        "eyes.left: lacks crease": broken("eyes.left.crease", None),
        "eyes.left.corners: must have 2 entries": broken("eyes.left.corners", [20]),
        "eyes.right: needs one vertex a column": broken("eyes.right.lower", [100, 55]),
        "mouth.loop: must have 8 entries": broken("mouth.loop", [88, 81]),
        "mouth.inner_left: (81, 99) must lie on the loop": broken("mouth.inner_left", [81, 99]),
        "midline.chin: must be an integer >= 0": broken("midline.chin", -1),
        "midline: has unknown nose": broken("midline.nose", 5),
    }
    for message, data in bad.items():
        with pytest.raises(DataError, match="^" + re.escape(f"candide_vertices.toml: {message}")):
            named_vertices_from_data(data)
