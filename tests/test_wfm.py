"""Tests of :mod:`facemime.model.wfm`: reading, writing and rejecting CANDIDE ``.wfm`` files.

Most tests use the official CANDIDE-3.1.6 file named by ``FACEMIME_CANDIDE`` (relative
paths are taken from the project root) and skip when it is missing. Malformed variants
are built by editing its text in memory; the line numbers they must report are computed
from the edited text, never typed in.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from facemime.errors import InputError, ModelError, WfmFormatError
from facemime.model.candide import CandideModel
from facemime.model.wfm import format_wfm, parse_wfm, read_wfm, write_wfm

OFFICIAL_SHA256 = "1c45d6cb16856058bacfb5a67474f2263ee906290b42ed306c8957576da13aba"

ARRAY_FIELDS = (
    "vertices",
    "triangles",
    "action_units",
    "shape_units",
    "animation_parameters",
    "shape_parameters",
    "texture_coordinates",
    "global_rotation",
    "global_scale",
    "global_translation",
)
TEXT_FIELDS = (
    "action_unit_ids",
    "action_unit_names",
    "action_unit_fapu",
    "shape_unit_ids",
    "shape_unit_names",
    "header",
    "version",
)
SECTIONS = (
    "VERTEX LIST",
    "FACE LIST",
    "ANIMATION UNITS LIST",
    "SHAPE UNITS LIST",
    "ANIMATION PARAMETERS",
    "SHAPE PARAMETERS",
    "TEXTURE",
    "GLOBAL MOTION",
)
AUV_IDS = (
    "AUV0", "AUV11", "AUV2", "AUV3", "AUV14", "AUV5", "AUV6", "AUV7", "AUV8", "AUV9", "AUV10",
)  # fmt: skip
FAP_IDS = tuple(f"FAP{i}" for i in (*range(3, 43), *range(51, 65)))
SHAPE_NAMES = (
    "Head height",
    "Eyebrows vertical position",
    "Eyes vertical position",
    "Eyes, width",
    "Eyes, height",
    "Eye separation distance",
    "Cheeks z",
    "Nose z-extension",
    "Nose vertical position",
    "Nose, pointing up",
    "Mouth vertical position",
    "Mouth width",
    "Eyes vertical difference",
    "Chin width",
)


# -- fixtures ----------------------------------------------------------------------------
# candide_path and candide come from conftest.py.
@pytest.fixture(scope="module")
def official_text(candide_path: Path) -> str:
    """The official file decoded as Latin-1."""
    return candide_path.read_bytes().decode("latin-1")


@pytest.fixture(scope="module")
def official_lines(official_text: str) -> tuple[str, ...]:
    """The official file's lines; index ``i`` is line ``i + 1``."""
    return tuple(official_text.splitlines())


# -- helpers -----------------------------------------------------------------------------
def _join(lines: list[str] | tuple[str, ...]) -> str:
    """Text of ``lines`` with a final newline, as a file would hold them."""
    return "\n".join(lines) + "\n"


def _find(lines: list[str] | tuple[str, ...], text: str, start: int = 0) -> int:
    """0-based index of the first line after ``start`` whose stripped text is ``text``."""
    for i in range(start, len(lines)):
        if lines[i].strip() == text:
            return i
    raise AssertionError(f"no line {text!r} in the official file")


def _assert_models_equal(a: CandideModel, b: CandideModel) -> None:
    """Arrays exactly equal (same shape and dtype) and every text field equal."""
    for name in ARRAY_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        assert np.array_equal(x, y), name
    for name in TEXT_FIELDS:
        assert getattr(a, name) == getattr(b, name), name


def _assert_format_error(text: str, line: int, *fragments: str) -> WfmFormatError:
    """``parse_wfm(text)`` raises WfmFormatError at ``line`` naming every fragment."""
    with pytest.raises(WfmFormatError) as info:
        parse_wfm(text)
    err = info.value
    assert err.line == line, f"line {err.line} != {line}: {err}"
    for fragment in fragments:
        assert fragment in err.reason, f"{fragment!r} not in {err.reason!r}"
    assert str(err) == f"<wfm>:{line}: {err.reason}"
    return err


# -- the official file -------------------------------------------------------------------
def test_official_counts(candide: CandideModel) -> None:
    """The official file holds 113 vertices, 184 triangles, 65 AUs and 14 SUs."""
    assert candide.vertices.shape == (113, 3)
    assert candide.triangles.shape == (184, 3)
    assert candide.action_units.shape == (65, 113, 3)
    assert candide.shape_units.shape == (14, 113, 3)
    assert (candide.n_vertices, candide.n_triangles) == (113, 184)
    assert (candide.n_action_units, candide.n_shape_units) == (65, 14)


def test_official_dtypes(candide: CandideModel) -> None:
    """Coordinates are float64, triangle indices int64."""
    assert candide.triangles.dtype == np.int64
    for name in ARRAY_FIELDS:
        if name != "triangles":
            assert getattr(candide, name).dtype == np.float64, name


def test_official_action_unit_ids(candide: CandideModel) -> None:
    """11 AUV ids in file order, then the 54 FAP ids FAP3..FAP42, FAP51..FAP64."""
    assert len(FAP_IDS) == 54
    assert candide.action_unit_ids == AUV_IDS + FAP_IDS


@pytest.mark.parametrize(
    ("unit", "name"),
    [
        ("AUV0", "Upper lip raiser (AU10)"),
        ("AUV11", "Jaw drop (AU26/27)"),
        ("AUV14", "Lip corner depressor (AU13/15)"),
        ("AUV6", "Eyes closed (AU42/43/44/45)"),
        ("AUV10", "Upper lid raiser (AU5)"),
        ("FAP3", "open_jaw"),
        ("FAP4", "lower_t_midlip"),
        ("FAP23", "yaw_l_eyeball"),
        ("FAP42", "lift_r_cheek"),
        ("FAP51", "lower_t_midlip_o"),
        ("FAP61", "strecth_l_nose"),  # sic: the file's spelling
        ("FAP64", "bend_nose"),
    ],
)
def test_official_action_unit_names(candide: CandideModel, unit: str, name: str) -> None:
    """Action unit names are the label text after the id, as in the file."""
    assert candide.action_unit_names[candide.action_unit_ids.index(unit)] == name


@pytest.mark.parametrize(
    ("unit", "fapu"),
    [
        ("FAP3", "MNS"),
        ("FAP6", "MW"),
        ("FAP19", "IRISD"),
        ("FAP22", "IRISD"),
        ("FAP23", None),
        ("FAP30", None),
        ("FAP31", "ENS"),
        ("FAP37", "ES"),
        ("FAP39", "ES"),
        ("FAP53", "MW"),
        ("FAP64", "ENS"),
    ],
)
def test_official_fapu_tags(candide: CandideModel, unit: str, fapu: str | None) -> None:
    """FAP units carry the FAPU tag of the comment line under their label."""
    assert candide.action_unit_fapu[candide.action_unit_ids.index(unit)] == fapu


def test_official_fapu_tags_overall(candide: CandideModel) -> None:
    """AUV units have no FAPU tag; exactly the eyeball FAPs 23..30 lack one."""
    tags = dict(zip(candide.action_unit_ids, candide.action_unit_fapu, strict=True))
    assert all(tags[u] is None for u in AUV_IDS)
    untagged = [u for u in FAP_IDS if tags[u] is None]
    assert untagged == [f"FAP{i}" for i in range(23, 31)]
    assert {tags[u] for u in FAP_IDS} - {None} == {"MNS", "MW", "IRISD", "ENS", "ES"}


def test_official_shape_units(candide: CandideModel) -> None:
    """Shape unit ids are SU0..SU13 and their names are the file's, in order."""
    assert candide.shape_unit_ids == tuple(f"SU{i}" for i in range(14))
    assert candide.shape_unit_names == SHAPE_NAMES


def test_official_header_version_and_checksum(candide: CandideModel) -> None:
    """Version 3.1.6 from the first header line, the header keeps 'Jörgen', sha256."""
    assert candide.version == "3.1.6"
    assert candide.header[0].strip() == "Candide-3.1.6"
    assert any("Jörgen Ahlberg" in line for line in candide.header)
    assert candide.header[-1].strip() == "Image Coding Group, Linköping University, Sweden"
    assert candide.sha256 == OFFICIAL_SHA256


def test_official_checksum_is_of_the_bytes(candide_path: Path, candide: CandideModel) -> None:
    """``sha256`` is the checksum of the file's bytes."""
    assert candide.sha256 == hashlib.sha256(candide_path.read_bytes()).hexdigest()


def test_official_values(candide: CandideModel) -> None:
    """A few numbers exactly as written in the file."""
    auv11 = candide.action_unit_ids.index("AUV11")
    fap3 = candide.action_unit_ids.index("FAP3")
    assert tuple(candide.vertices[0]) == (0.0, 1.061, -0.371)
    assert tuple(candide.vertices[1]) == (0.174, 0.8, -0.024)
    assert tuple(candide.vertices[112]) == (-0.12, -0.265, 0.1)
    assert tuple(candide.triangles[0]) == (0, 11, 1)
    assert tuple(candide.triangles[-1]) == (107, 23, 72)
    assert tuple(candide.action_units[auv11, 10]) == (0.0, -0.13, -0.15)
    assert tuple(candide.action_units[auv11, 40]) == (0.0, -0.26, -0.05)
    assert tuple(candide.action_units[fap3, 10]) == (0.0, -1.0, 0.0)
    assert tuple(candide.shape_units[0, 0]) == (0.0, 0.2, 0.0)
    assert tuple(candide.shape_units[13, 63]) == (-0.1, 0.0, 0.0)


@pytest.mark.parametrize(
    ("unit", "n_rows"), [("AUV0", 10), ("AUV11", 12), ("AUV2", 18), ("FAP3", 3), ("FAP23", 4)]
)
def test_official_unit_sparsity(candide: CandideModel, unit: str, n_rows: int) -> None:
    """A unit moves exactly the vertices it lists; every other row is zero."""
    k = candide.action_unit_ids.index(unit)
    moved = np.any(candide.action_units[k] != 0, axis=1)
    assert moved.sum() == n_rows


def test_official_unlisted_sections(candide: CandideModel) -> None:
    """Global motion is rotation 0, scale 1, translation 0; no parameters, no texture."""
    assert np.array_equal(candide.global_rotation, np.zeros(3))
    assert np.array_equal(candide.global_scale, np.ones(3))
    assert np.array_equal(candide.global_translation, np.zeros(3))
    assert np.array_equal(candide.animation_parameters, np.zeros(65))
    assert np.array_equal(candide.shape_parameters, np.zeros(14))
    assert candide.texture_coordinates.shape == (0, 2)


def test_parse_text_equals_read_file(candide: CandideModel, official_text: str) -> None:
    """parse_wfm on the decoded text gives the model read_wfm gives, minus the checksum."""
    parsed = parse_wfm(official_text)
    _assert_models_equal(parsed, candide)
    assert parsed.sha256 is None
    assert parse_wfm(official_text, sha256="abc").sha256 == "abc"


def test_crlf_line_ends_read_the_same(candide: CandideModel, official_text: str) -> None:
    """A copy with Windows line ends reads to the same model."""
    _assert_models_equal(parse_wfm(official_text.replace("\n", "\r\n")), candide)


@pytest.mark.parametrize("name", ARRAY_FIELDS)
def test_arrays_are_read_only(candide: CandideModel, name: str) -> None:
    """Every array of the model refuses assignment."""
    array = getattr(candide, name)
    assert not array.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        array[...] = 0


def test_model_is_frozen(candide: CandideModel) -> None:
    """The dataclass refuses attribute assignment."""
    with pytest.raises(dataclasses.FrozenInstanceError):
        candide.vertices = np.zeros((113, 3))  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        candide.version = "4"  # type: ignore[misc]


def test_read_missing_file_is_input_error(tmp_path: Path) -> None:
    """A missing file raises InputError naming it (not a format error)."""
    missing = tmp_path / "nope.wfm"
    with pytest.raises(InputError, match="nope.wfm"):
        read_wfm(missing)


# -- writing -----------------------------------------------------------------------------
def test_write_read_round_trip(candide: CandideModel, tmp_path: Path) -> None:
    """write_wfm then read_wfm gives exactly equal arrays, ids, names, tags and header."""
    out = tmp_path / "copy.wfm"
    write_wfm(candide, out)
    back = read_wfm(out)
    _assert_models_equal(back, candide)
    assert back.sha256 == hashlib.sha256(out.read_bytes()).hexdigest()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.wfm"]  # no temporary left


def test_written_file_is_latin1(candide: CandideModel, tmp_path: Path) -> None:
    """The written file is Latin-1: 'ö' is the single byte 0xF6, so it is not UTF-8."""
    out = tmp_path / "copy.wfm"
    write_wfm(candide, out)
    data = out.read_bytes()
    assert b"J\xf6rgen Ahlberg" in data
    assert b"Lin\xf6ping" not in data and b"Link\xf6ping" in data
    with pytest.raises(UnicodeDecodeError):
        data.decode("utf-8")
    assert "Jörgen Ahlberg" in data.decode("latin-1")
    assert data.decode("latin-1") == format_wfm(candide)


def test_format_is_stable(candide: CandideModel) -> None:
    """Formatting what was parsed from a formatted model gives the same text."""
    text = format_wfm(candide)
    assert format_wfm(parse_wfm(text)) == text
    assert text.splitlines()[0] == "# Candide-3.1.6"
    assert "# END OF FILE" in text


def test_write_replaces_existing_file(candide: CandideModel, tmp_path: Path) -> None:
    """Writing over an existing file replaces its contents."""
    out = tmp_path / "model.wfm"
    out.write_bytes(b"old contents")
    write_wfm(candide, out)
    assert read_wfm(out).n_vertices == 113


def _random_model(base: CandideModel, rng: np.random.Generator) -> CandideModel:
    """``base`` with every number replaced by random floats over many magnitudes."""

    def floats(*shape: int) -> np.ndarray:
        mantissa = rng.standard_normal(shape)
        return mantissa * 10.0 ** rng.integers(-12, 12, size=shape)

    units = floats(*base.action_units.shape)
    units[rng.random(units.shape[:2]) < 0.5] = 0.0  # rows left out of the file
    shapes = floats(*base.shape_units.shape)
    shapes[rng.random(shapes.shape[:2]) < 0.5] = 0.0
    vertices = floats(*base.vertices.shape)
    # Values whose shortest text is unusual: subnormal, huge, negative zero, 0.1 + 0.2.
    vertices[:6, 0] = [5e-324, -1.7976931348623157e308, -0.0, 0.1 + 0.2, 1 / 3, 1e22]
    animation = floats(base.n_action_units)
    animation[rng.random(animation.shape) < 0.3] = 0.0
    return base.replace(
        vertices=vertices,
        triangles=rng.integers(0, base.n_vertices, size=base.triangles.shape),
        action_units=units,
        shape_units=shapes,
        animation_parameters=animation,
        shape_parameters=floats(base.n_shape_units),
        texture_coordinates=floats(17, 2),
        global_rotation=floats(3),
        global_scale=floats(3),
        global_translation=floats(3),
    )


@pytest.mark.parametrize("seed", [0, 1, 20240613])
def test_random_values_round_trip_exactly(candide: CandideModel, seed: int) -> None:
    """format_wfm/parse_wfm keep random float64 values bit for bit."""
    model = _random_model(candide, np.random.default_rng(seed))
    back = parse_wfm(format_wfm(model))
    _assert_models_equal(back, model)
    assert back.vertices[0, 0] == 5e-324
    assert back.vertices[3, 0] == 0.1 + 0.2


def test_empty_model_round_trips() -> None:
    """A model with no triangles, units, parameters or texture reads back equal."""
    model = CandideModel(
        vertices=np.array([[0.5, -0.25, 1e-7]]),
        triangles=np.zeros((0, 3), dtype=np.int64),
        action_units=np.zeros((0, 1, 3)),
        action_unit_ids=(),
        action_unit_names=(),
        action_unit_fapu=(),
        shape_units=np.zeros((0, 1, 3)),
        shape_unit_ids=(),
        shape_unit_names=(),
        animation_parameters=np.zeros(0),
        shape_parameters=np.zeros(0),
    )
    _assert_models_equal(parse_wfm(format_wfm(model)), model)


_NAMES = st.from_regex(r"[A-Za-z][A-Za-z0-9_ ,()/-]{0,12}[A-Za-z0-9)]", fullmatch=True)
_FINITE = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def _small_models(draw: st.DrawFn) -> CandideModel:
    """Small random models with normalised ids, non-empty names and any finite floats."""
    n_v = draw(st.integers(1, 5))
    n_t = draw(st.integers(0, 4))
    n_k = draw(st.integers(0, 3))
    n_l = draw(st.integers(0, 3))

    def array(*shape: int) -> np.ndarray:
        size = int(np.prod(shape))
        return np.array(draw(st.lists(_FINITE, min_size=size, max_size=size))).reshape(shape)

    numbers = draw(st.lists(st.integers(0, 99), min_size=n_k, max_size=n_k, unique=True))
    prefixes = draw(st.lists(st.sampled_from(["AUV", "AU", "FAP"]), min_size=n_k, max_size=n_k))
    fap_ids = [f"{p}{n}" for p, n in zip(prefixes, numbers, strict=True)]
    return CandideModel(
        vertices=array(n_v, 3),
        triangles=np.array(
            draw(st.lists(st.integers(0, n_v - 1), min_size=3 * n_t, max_size=3 * n_t))
        ).reshape(n_t, 3),
        action_units=array(n_k, n_v, 3),
        action_unit_ids=tuple(fap_ids),
        action_unit_names=tuple(draw(st.lists(_NAMES, min_size=n_k, max_size=n_k))),
        action_unit_fapu=tuple(
            draw(st.lists(st.sampled_from([None, "MNS", "MW", "ES"]), min_size=n_k, max_size=n_k))
        ),
        shape_units=array(n_l, n_v, 3),
        shape_unit_ids=tuple(f"SU{i}" for i in range(n_l)),
        shape_unit_names=tuple(draw(st.lists(_NAMES, min_size=n_l, max_size=n_l))),
        animation_parameters=array(n_k),
        shape_parameters=array(n_l),
        texture_coordinates=array(draw(st.integers(0, 3)), 2),
        global_rotation=array(3),
        global_scale=array(3),
        global_translation=array(3),
        header=(" Candide-9.8.7", " a comment", "", " Jörgen"),
        version="9.8.7",
    )


@settings(max_examples=200, deadline=None)
@given(_small_models())
def test_small_random_models_round_trip(model: CandideModel) -> None:
    """Any small model with finite values survives format_wfm/parse_wfm exactly."""
    back = parse_wfm(format_wfm(model))
    _assert_models_equal(back, model)
    assert back.version == "9.8.7"


# -- malformed files ---------------------------------------------------------------------
Case = Callable[[list[str]], tuple[list[str], int, tuple[str, ...]]]


def _truncated_vertices(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    head = _find(lines, "# VERTEX LIST:")
    kept = lines[: head + 2 + 50]  # header, count, vertices 0..49
    return kept, len(kept) + 1, ("unexpected end of file", "expected vertex 50")


def _truncated_faces(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    head = _find(lines, "# FACE LIST:")
    kept = lines[: head + 2 + 100]
    return kept, len(kept) + 1, ("unexpected end of file", "expected face 100")


def _truncated_action_unit(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    label = _find(lines, "# AUV11 Jaw drop (AU26/27)")
    kept = lines[: label + 2 + 5]  # label, count 12, five of its rows
    return kept, len(kept) + 1, ("unexpected end of file", "action unit AUV11", "displacement")


def _truncated_shape_unit(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    label = _find(lines, "# Head height")
    kept = lines[: label + 2 + 3]
    return kept, len(kept) + 1, ("unexpected end of file", "shape unit SU0")


def _truncated_before_count(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    kept = lines[: _find(lines, "# VERTEX LIST:") + 1]
    return kept, len(kept) + 1, ("unexpected end of file", "the number of vertices")


def _truncated_global_motion(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    kept = lines[: _find(lines, "# GLOBAL MOTION:") + 2]  # rotation only
    return kept, len(kept) + 1, ("unexpected end of file", "the global scale")


def _truncated_mid_line(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# VERTEX LIST:") + 3  # vertex 1: "0.174000    0.800000 ..."
    kept = lines[:row] + [lines[row][:16]]
    return kept, row + 1, ("expected vertex 1 (3 numbers)", repr(lines[row][:16].strip()))


def _vertex_not_a_number(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# VERTEX LIST:") + 2 + 7
    lines[row] = "0.000000    abc    0.142000"
    return lines, row + 1, ("expected a number in vertex 7", "'abc'")


def _vertex_not_finite(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# VERTEX LIST:") + 2 + 20
    lines[row] = "nan 0 0"
    return lines, row + 1, ("expected a finite number in vertex 20", "'nan'")


def _face_index_113(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# FACE LIST:") + 2 + 5
    lines[row] = "1 113 2"
    return lines, row + 1, ("expected a vertex index of face 5 in [0, 112]", "got 113")


def _face_index_negative(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# FACE LIST:") + 2 + 183
    lines[row] = "-1 0 1"
    return lines, row + 1, ("expected a vertex index of face 183 in [0, 112]", "got -1")


def _face_index_float(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# FACE LIST:") + 2 + 9
    lines[row] = "0 1.5 2"
    return lines, row + 1, ("expected an integer in face 9", "'1.5'")


def _unit_vertex_out_of_range(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# AUV0   Upper lip raiser (AU10)") + 2
    lines[row] = "113  0.000000    0.086957    0.021739"
    return lines, row + 1, ("expected a vertex index in [0, 112]", "got 113")


def _unit_vertex_twice(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# AUV0   Upper lip raiser (AU10)") + 3
    lines[row] = "7    0.000000    0.065217    0.021739"  # row 0 already moves vertex 7
    return lines, row + 1, ("vertex 7 is listed twice in action unit AUV0",)


def _vertex_four_fields(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# VERTEX LIST:") + 2 + 3
    lines[row] = "0.0 0.278 0.107 1.0"
    return lines, row + 1, ("expected vertex 3 (3 numbers)", "'0.0 0.278 0.107 1.0'")


def _face_two_fields(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# FACE LIST:") + 2 + 3
    lines[row] = "11 12"
    return lines, row + 1, ("expected face 3 (3 numbers)", "'11 12'")


def _unit_row_three_fields(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# AUV11 Jaw drop (AU26/27)") + 2 + 4
    lines[row] = "32 -0.15 -0.13"
    return lines, row + 1, ("expected a displacement of AUV11 (4 numbers)",)


def _count_two_fields(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# FACE LIST:") + 1
    lines[row] = "184 3"
    return lines, row + 1, ("expected the number of faces", "'184 3'")


def _motion_two_fields(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# GLOBAL MOTION:") + 2
    lines[row] = "1.0 1.0"
    return lines, row + 1, ("expected the global scale (3 numbers)",)


def _negative_vertex_count(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# VERTEX LIST:") + 1
    lines[row] = "-1"
    return lines, row + 1, ("expected a non-negative number of vertices", "got -1")


def _negative_face_count(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# FACE LIST:") + 1
    lines[row] = "-184"
    return lines, row + 1, ("expected a non-negative number of faces", "got -184")


def _negative_unit_count(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# ANIMATION UNITS LIST:") + 1
    lines[row] = "-65"
    return lines, row + 1, ("expected a non-negative number of action units",)


def _negative_unit_rows(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# AUV0   Upper lip raiser (AU10)") + 1
    lines[row] = "-10"
    return lines, row + 1, ("expected a non-negative vertex count", "got -10")


def _negative_texture_count(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# TEXTURE:") + 1
    lines[row] = "-2"
    return lines, row + 1, ("expected a non-negative number of texture coordinates",)


def _vertex_count_too_small(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    head = _find(lines, "# VERTEX LIST:")
    lines[head + 1] = "112"  # vertex 112 is then where the face list header should be
    return lines, head + 2 + 112 + 1, ("expected the section header '# FACE LIST:'",)


def _vertex_count_too_large(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    head = _find(lines, "# VERTEX LIST:")
    lines[head + 1] = "114"
    face = _find(lines, "# FACE LIST:")
    return lines, face + 1, ("expected vertex 113 'x y z', got the section header",)


def _sections_out_of_order(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    row = _find(lines, "# FACE LIST:")
    lines[row] = "# TEXTURE:"
    return lines, row + 1, ("expected the section header '# FACE LIST:', got '# TEXTURE:'",)


def _data_in_header(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    lines.insert(1, "113")
    return lines, 2, ("expected a comment or '# VERTEX LIST:'", "'113'")


def _data_after_end(lines: list[str]) -> tuple[list[str], int, tuple[str, ...]]:
    lines.append("1 2 3")
    return lines, len(lines), ("expected the end of the file", "'1 2 3'")


MALFORMED: dict[str, Case] = {
    "truncated-vertex-list": _truncated_vertices,
    "truncated-face-list": _truncated_faces,
    "truncated-action-unit": _truncated_action_unit,
    "truncated-shape-unit": _truncated_shape_unit,
    "truncated-before-count": _truncated_before_count,
    "truncated-global-motion": _truncated_global_motion,
    "truncated-mid-line": _truncated_mid_line,
    "vertex-not-a-number": _vertex_not_a_number,
    "vertex-not-finite": _vertex_not_finite,
    "face-index-113": _face_index_113,
    "face-index-negative": _face_index_negative,
    "face-index-float": _face_index_float,
    "unit-vertex-out-of-range": _unit_vertex_out_of_range,
    "unit-vertex-twice": _unit_vertex_twice,
    "vertex-four-fields": _vertex_four_fields,
    "face-two-fields": _face_two_fields,
    "unit-row-three-fields": _unit_row_three_fields,
    "count-two-fields": _count_two_fields,
    "motion-two-fields": _motion_two_fields,
    "negative-vertex-count": _negative_vertex_count,
    "negative-face-count": _negative_face_count,
    "negative-unit-count": _negative_unit_count,
    "negative-unit-rows": _negative_unit_rows,
    "negative-texture-count": _negative_texture_count,
    "vertex-count-too-small": _vertex_count_too_small,
    "vertex-count-too-large": _vertex_count_too_large,
    "sections-out-of-order": _sections_out_of_order,
    "data-in-header": _data_in_header,
    "data-after-end": _data_after_end,
}


@pytest.mark.parametrize("case", MALFORMED.values(), ids=MALFORMED.keys())
def test_malformed_variant(official_lines: tuple[str, ...], case: Case) -> None:
    """Each edit of the official file fails at the computed line, saying what was wrong."""
    lines, line, fragments = case(list(official_lines))
    err = _assert_format_error(_join(lines), line, *fragments)
    assert isinstance(err, ModelError) and isinstance(err, ValueError)


def test_duplicate_unit_id(official_lines: tuple[str, ...]) -> None:
    """Two units with the same id are refused, naming the repeated id."""
    lines = list(official_lines)
    lines[_find(lines, "# FAP 5 raise_b_midlip")] = "# FAP 3 again"
    with pytest.raises(WfmFormatError) as info:
        parse_wfm(_join(lines))
    # The check runs once all units are read, so the line given is where reading
    # stopped, not the second label (see the report); only its presence is checked.
    assert info.value.line is not None
    assert "expected unique action unit ids" in info.value.reason
    assert "repeated: FAP3" in info.value.reason


@pytest.mark.parametrize("title", SECTIONS)
def test_missing_section_header(official_lines: tuple[str, ...], title: str) -> None:
    """Without a section's header the error is at its first data line, naming the header."""
    lines = list(official_lines)
    removed = _find(lines, f"# {title}:")
    del lines[removed]
    # Blank lines and comments before the removed header are skipped; the parser stops
    # at the first data line from there on: the section's count (or first value).
    row = next(
        i
        for i in range(removed, len(lines))
        if lines[i].strip() and not lines[i].lstrip().startswith("#")
    )
    _assert_format_error(
        _join(lines), row + 1, "expected", f"'# {title}:'", repr(lines[row].strip())
    )


def test_empty_text() -> None:
    """Empty text fails at line 1 asking for the vertex list."""
    _assert_format_error("", 1, "unexpected end of file", "'# VERTEX LIST:'")


def test_only_comments() -> None:
    """A file of comments only fails after its last line."""
    _assert_format_error("# Candide-3\n# nothing else\n", 3, "unexpected end of file")


def test_error_names_the_path(official_lines: tuple[str, ...], tmp_path: Path) -> None:
    """read_wfm puts the path and line in the message: 'path:line: reason'."""
    lines = list(official_lines)
    row = _find(lines, "# FACE LIST:") + 2 + 5
    lines[row] = "1 113 2"
    bad = tmp_path / "bad.wfm"
    bad.write_bytes(_join(lines).encode("latin-1"))
    with pytest.raises(WfmFormatError) as info:
        read_wfm(bad)
    assert info.value.path == str(bad)
    assert info.value.line == row + 1
    assert str(info.value).startswith(f"{bad}:{row + 1}: expected a vertex index")


def test_binary_garbage_is_refused(tmp_path: Path) -> None:
    """Bytes holding NULs (here a PNG signature and random bytes) fail at line 1."""
    rng = np.random.default_rng(7)
    bad = tmp_path / "image.wfm"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + rng.bytes(3000))
    with pytest.raises(WfmFormatError) as info:
        read_wfm(bad)
    assert info.value.line == 1
    assert "expected Latin-1 text, got binary data" in info.value.reason


def test_garbage_without_nul_is_refused(tmp_path: Path) -> None:
    """High bytes with no NUL decode as Latin-1 and fail on their first line."""
    bad = tmp_path / "noise.wfm"
    bad.write_bytes(b"\x89PNG\r\n" + bytes(range(0x86, 0x100)) * 20)
    with pytest.raises(WfmFormatError) as info:
        read_wfm(bad)
    assert info.value.line == 1
    assert "expected a comment or '# VERTEX LIST:'" in info.value.reason


def test_garbage_line_deep_in_file(official_lines: tuple[str, ...], tmp_path: Path) -> None:
    """A binary line past the first 4096 bytes fails on that line, as a bad face."""
    lines = list(official_lines)
    row = _find(lines, "# FACE LIST:") + 2 + 150
    assert len(_join(lines[:row]).encode("latin-1")) > 4096  # past the binary sniff
    data = _join(lines).encode("latin-1").split(b"\n")
    data[row] = b"\x00\xff\xfe\x01\x02garbage\x7f"
    bad = tmp_path / "deep.wfm"
    bad.write_bytes(b"\n".join(data))
    with pytest.raises(WfmFormatError) as info:
        read_wfm(bad)
    assert info.value.line == row + 1
    assert "expected face 150 (3 numbers)" in info.value.reason


# -- fuzzing -----------------------------------------------------------------------------
_GARBAGE = st.one_of(
    st.sampled_from(
        [
            "",
            "#",
            "x",
            "nan",
            "inf",
            "-inf",
            "1e999",
            "-1",
            "0",
            "-0",
            "113",
            "1.5",
            "0x1F",
            "1_000",
            "# FACE LIST:",
            "# END OF FILE",
            "# FAP 3 open_jaw",
            "# MNS",
            "\x00",
            "ö",
            "١٢",
            "\t",
            "#AUV1 x",
        ]
    ),
    # Counts are kept small: a huge count is a known bug (see test_huge_count below).
    st.integers(-10_000, 10_000).map(str),
    st.floats().map(repr),
    st.text(max_size=6),
)


@st.composite
def _mutations(draw: st.DrawFn, lines: tuple[str, ...]) -> str:
    """The official text with one to three line edits, then maybe truncated."""
    out = list(lines)
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(out) - 1))
        kind = draw(st.sampled_from(["delete", "duplicate", "token", "swap", "insert"]))
        if kind == "delete":
            del out[i]
        elif kind == "duplicate":
            out.insert(i, out[i])
        elif kind == "swap":
            j = draw(st.integers(0, len(out) - 1))
            out[i], out[j] = out[j], out[i]
        elif kind == "insert":
            out.insert(i, draw(_GARBAGE))
        else:
            tokens = out[i].split() or [""]
            tokens[draw(st.integers(0, len(tokens) - 1))] = draw(_GARBAGE)
            out[i] = " ".join(tokens)
        if not out:
            break
    text = _join(out)
    if draw(st.booleans()):
        text = text[: draw(st.integers(0, len(text)))]
    return text


def _parse_or_format_error(text: str) -> CandideModel | None:
    """Parse ``text``; a WfmFormatError must name a line inside (or just after) the text."""
    try:
        model = parse_wfm(text)
    except WfmFormatError as err:
        assert err.line is not None and 1 <= err.line <= len(text.splitlines()) + 1, err
        assert err.reason and str(err).startswith(f"<wfm>:{err.line}: ")
        return None
    assert isinstance(model, CandideModel)
    return model


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_fuzz_mutations_of_official_file(official_lines: tuple[str, ...], data) -> None:
    """Edited copies of the official file parse or raise WfmFormatError, nothing else.

    Those that parse must survive a format_wfm/parse_wfm round trip exactly.
    """
    text = data.draw(_mutations(official_lines), label="text")
    model = _parse_or_format_error(text)
    if model is not None:
        back = parse_wfm(format_wfm(model))
        for name in ARRAY_FIELDS:
            assert np.array_equal(getattr(back, name), getattr(model, name)), name
        for name in TEXT_FIELDS:  # unnamed shape units too (test_unnamed_shape_unit_...)
            assert getattr(back, name) == getattr(model, name), name


@settings(max_examples=300, deadline=None)
@given(st.text())
def test_fuzz_arbitrary_text(text: str) -> None:
    """Any text parses or raises WfmFormatError, never another exception."""
    _parse_or_format_error(text)


_VOCABULARY = st.sampled_from(
    [f"# {title}:" for title in SECTIONS]
    + [
        "# END OF FILE",
        "# Candide-3.1.6",
        "# AUV3 Brow lowerer",
        "# FAP 3 open_jaw",
        "# MNS",
        "# Head height",
        "#",
        "",
        "0",
        "1",
        "2",
        "3",
        "-1",
        "0 0 0",
        "0 1 2",
        "1 0 0",
        "0 0 0 0",
        "0 0.5 0 0.1",
        "1 0.25",
        "0.5 0.5",
        "x",
        "1 2 3 4",
    ]
)


@settings(max_examples=300, deadline=None)
@given(st.lists(_VOCABULARY, max_size=40))
def test_fuzz_lines_of_the_format(lines: list[str]) -> None:
    """Random sequences of plausible .wfm lines parse or raise WfmFormatError."""
    _parse_or_format_error(_join(lines))


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=300))
def test_fuzz_arbitrary_bytes(data: bytes) -> None:
    """Any bytes decoded as Latin-1 parse or raise WfmFormatError."""
    _parse_or_format_error(data.decode("latin-1"))


# -- once bugs, now fixed ------------------------------------------------------------------
@pytest.mark.parametrize(
    ("section", "count"),
    [
        ("# VERTEX LIST:", "1" + "0" * 15),
        ("# VERTEX LIST:", "9" * 20),
        ("# ANIMATION UNITS LIST:", "1" + "0" * 12),
        ("# TEXTURE:", "1" + "0" * 17),
    ],
)
def test_huge_count(official_lines: tuple[str, ...], section: str, count: str) -> None:
    """A count larger than the file could hold is a WfmFormatError, at or after its line.

    Either the count's own line (checked against the lines left) or the place where the
    data runs out is a fair answer; a ValueError or MemoryError from numpy is not.
    """
    lines = list(official_lines)
    row = _find(lines, section) + 1
    lines[row] = count
    with pytest.raises(WfmFormatError) as info:
        parse_wfm(_join(lines))
    assert info.value.line is not None and row + 1 <= info.value.line <= len(lines) + 1
    assert "expected" in info.value.reason


def test_unit_label_with_huge_number(official_lines: tuple[str, ...]) -> None:
    """A FAP label whose number has thousands of digits is a WfmFormatError (or read)."""
    lines = list(official_lines)
    lines[_find(lines, "# FAP 3 open_jaw")] = "# FAP " + "9" * 5000 + " open_jaw"
    try:
        parse_wfm(_join(lines))
    except WfmFormatError:
        pass


@pytest.mark.parametrize("char", ["\x85", "\x0c", "\x1c"])
def test_control_characters_in_comments(official_lines: tuple[str, ...], char: str) -> None:
    """A Latin-1 control character in a comment neither breaks the line nor shifts numbers."""
    lines = list(official_lines)
    lines[0] = f"# Candide-3.1.6 {char} edited"
    row = _find(lines, "# VERTEX LIST:") + 2 + 1
    assert parse_wfm(_join(lines)).header[0] == f" Candide-3.1.6 {char} edited"
    lines[row] = "0.174 0.8"
    _assert_format_error(_join(lines), row + 1, "expected vertex 1 (3 numbers)")


def test_unnamed_shape_unit_round_trips(official_lines: tuple[str, ...]) -> None:
    """A shape unit without a name comment keeps its empty name through write and read."""
    lines = list(official_lines)
    del lines[_find(lines, "# Chin width")]
    model = parse_wfm(_join(lines))
    assert model.shape_unit_names[13] == ""
    assert parse_wfm(format_wfm(model)).shape_unit_names[13] == ""
