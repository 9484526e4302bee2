"""The data files: one TOML loader, its errors, and every shipped file through its reader."""

from __future__ import annotations

import pytest

from facemime.data import (
    as_indices,
    as_number,
    as_table,
    as_text,
    check_keys,
    load_data,
    parse_data,
    toml_string,
)
from facemime.errors import DataError, FacemimeError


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
