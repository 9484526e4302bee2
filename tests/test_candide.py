"""Tests of :mod:`facemime.model.candide`: the model, Eq. 1 and the mesh quirks of CANDIDE-3.1.6.

The official file is named by ``FACEMIME_CANDIDE`` (relative paths are taken from the
project root); tests that need it skip when it is missing. The maths tests that do not
need real data use small random models from seeded generators.
"""

from __future__ import annotations

import numpy as np
import pytest

from facemime.model.candide import (
    CandideModel,
    deform,
    euler_degrees,
    model_to_image,
    oriented_triangles,
    relative_rotation,
    rotation_matrix,
    rotation_matrix_degrees,
)

TOL = 1e-6  # coordinates in the file have 6 decimals

# What the data of CANDIDE-3.1.6 says about left/right symmetry (checked below):
# every AUV unit, the midline FAPs and all shape units but SU12 are mirror symmetric;
# FAP15 (shift_jaw), FAP64 (bend_nose) and SU12 (Eyes vertical difference) move the
# two sides oppositely (antisymmetric, by design); every other FAP is one side of a
# left/right pair whose partner is its mirror image (FAP23/24, eyeball yaw, are both
# +x: the eyes turn the same way, so the mirror of one is minus the other).
SYMMETRIC_UNITS = (
    "AUV0", "AUV11", "AUV2", "AUV3", "AUV14", "AUV5", "AUV6", "AUV7", "AUV8", "AUV9", "AUV10",
    "FAP3", "FAP4", "FAP5", "FAP14", "FAP16", "FAP17", "FAP18", "FAP51", "FAP52", "FAP63",
    "SU0", "SU1", "SU2", "SU3", "SU4", "SU5", "SU6", "SU7", "SU8", "SU9", "SU10", "SU11",
    "SU13",
)  # fmt: skip
ANTISYMMETRIC_UNITS = ("FAP15", "FAP64", "SU12")
MIRROR_PAIRS = tuple(
    (f"FAP{i}", f"FAP{i + 1}")
    for i in (6, 8, 10, 12, 19, 21, 25, 27, 29, 31, 33, 35, 37, 39, 41, 53, 55, 57, 59, 61)
)
ANTIMIRROR_PAIRS = (("FAP23", "FAP24"),)


# -- fixtures ----------------------------------------------------------------------------
# candide_path and candide come from conftest.py.
@pytest.fixture(scope="module")
def mirror(candide: CandideModel) -> np.ndarray:
    """(V,) int: the index of each vertex's mirror image across x = 0."""
    return _mirror_map(candide.vertices)


def _mirror_map(vertices: np.ndarray) -> np.ndarray:
    """Pair each vertex with the vertex at (-x, y, z); midline vertices pair with themselves.

    Where vertices coincide (81/83 and 82/84, the inner lips at rest) the k-th of a
    cluster by index pairs with the k-th of its mirror cluster; the unit symmetry tests
    confirm that choice (AUV11 moves 83/84 but not 81/82).
    """
    v = np.asarray(vertices)
    out = np.arange(len(v))
    for i in np.flatnonzero(np.abs(v[:, 0]) > 1e-9):
        cluster = np.flatnonzero(np.linalg.norm(v - v[i], axis=1) < TOL)
        images = np.flatnonzero(np.linalg.norm(v - v[i] * [-1.0, 1.0, 1.0], axis=1) < TOL)
        assert len(images) == len(cluster), f"vertex {i}: {len(images)} mirror candidates"
        out[i] = images[list(cluster).index(i)]
    return out


def _mirrored(unit: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """The displacement field of ``unit`` reflected across x = 0."""
    return unit[mirror] * [-1.0, 1.0, 1.0]


def _unit(model: CandideModel, unit_id: str) -> np.ndarray:
    if unit_id.startswith("SU"):
        return model.shape_units[model.shape_unit_index(unit_id)]
    return model.action_units[model.action_unit_index(unit_id)]


def _small_model(rng: np.random.Generator, n_v: int = 7, n_k: int = 4, n_l: int = 3):
    """A random model of ``n_v`` vertices, ``n_k`` action and ``n_l`` shape units."""
    return CandideModel(
        vertices=rng.standard_normal((n_v, 3)),
        triangles=rng.integers(0, n_v, size=(5, 3)),
        action_units=rng.standard_normal((n_k, n_v, 3)),
        action_unit_ids=tuple(f"AUV{i}" for i in range(n_k)),
        action_unit_names=tuple(f"unit {i}" for i in range(n_k)),
        action_unit_fapu=(None,) * n_k,
        shape_units=rng.standard_normal((n_l, n_v, 3)),
        shape_unit_ids=tuple(f"SU{i}" for i in range(n_l)),
        shape_unit_names=tuple(f"shape {i}" for i in range(n_l)),
        animation_parameters=np.zeros(n_k),
        shape_parameters=np.zeros(n_l),
    )


# -- the model object --------------------------------------------------------------------
def test_summary(candide: CandideModel) -> None:
    """summary() gives the four counts in one line."""
    assert candide.summary() == "113 vertices, 184 triangles, 65 animation units, 14 shape units"


@pytest.mark.parametrize(
    ("query", "index"),
    [("AUV0", 0), ("auv 11", 1), ("AUV11", 1), (" AuV 1 4 ", 4), ("FAP3", 11), ("fap 64", 64)],
)
def test_action_unit_index(candide: CandideModel, query: str, index: int) -> None:
    """Ids are looked up ignoring case and spaces."""
    assert candide.action_unit_index(query) == index
    assert candide.action_unit_ids[index] == "".join(query.split()).upper()


@pytest.mark.parametrize("query", ["AUV1", "AUV99", "FAP43", "SU0", "", "jaw drop"])
def test_action_unit_index_unknown(candide: CandideModel, query: str) -> None:
    """Unknown ids raise KeyError naming the query and listing every valid id."""
    with pytest.raises(KeyError) as info:
        candide.action_unit_index(query)
    message = str(info.value)
    assert repr(query) in message
    assert ", ".join(candide.action_unit_ids) in message


def test_shape_unit_index(candide: CandideModel) -> None:
    """Shape unit ids SU0..SU13 look up in order; SU14 is a KeyError listing them."""
    assert [candide.shape_unit_index(f"su {i}") for i in range(14)] == list(range(14))
    with pytest.raises(KeyError, match="SU0, SU1, .*SU13"):
        candide.shape_unit_index("SU14")


def test_model_copies_its_inputs() -> None:
    """The model holds read-only copies: changing the arrays passed in changes nothing."""
    rng = np.random.default_rng(3)
    vertices = rng.standard_normal((7, 3))
    model = _small_model(rng).replace(vertices=vertices)
    vertices[0] = 99.0
    assert not np.any(model.vertices == 99.0)
    assert not model.vertices.flags.writeable
    assert model.triangles.dtype == np.int64


def test_replace_keeps_original(candide: CandideModel) -> None:
    """replace() makes a new frozen model and leaves the original as it was."""
    moved = candide.replace(vertices=candide.vertices + 1.0)
    assert np.array_equal(moved.vertices, candide.vertices + 1.0)
    assert not moved.vertices.flags.writeable
    assert candide.vertices[1, 0] == 0.174
    assert moved.action_unit_ids == candide.action_unit_ids


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"vertices": np.zeros((113, 2))}, "vertices must be"),
        ({"action_units": np.zeros((64, 113, 3))}, "action_units must be"),
        ({"triangles": np.zeros((4, 4))}, "triangles must be"),
        ({"triangles": np.array([[0, 1, 113]])}, "triangle indices"),
        ({"triangles": np.array([[0, -1, 2]])}, "triangle indices"),
        ({"shape_units": np.zeros((13, 113, 3))}, "shape_units must be"),
        ({"action_unit_names": ("x",)}, "one entry per unit"),
        ({"shape_unit_names": ()}, "one entry per unit"),
        ({"animation_parameters": np.zeros(64)}, "one value per unit"),
    ],
)
def test_model_validates_shapes(candide: CandideModel, changes: dict, message: str) -> None:
    """Inconsistent arrays are refused with ValueError saying which."""
    with pytest.raises(ValueError, match=message):
        candide.replace(**changes)


# -- deform ------------------------------------------------------------------------------
def test_deform_without_coefficients_is_g0(candide: CandideModel) -> None:
    """No coefficients, or all-zero ones, give the mean shape g0."""
    assert np.array_equal(candide.deform(), candide.vertices)
    zero = candide.deform(np.zeros(14), np.zeros(65))
    assert zero.shape == (113, 3)
    assert np.array_equal(zero, candide.vertices)


@pytest.mark.parametrize("kind", ["shape", "action"])
def test_deform_one_hot_adds_that_unit(candide: CandideModel, kind: str) -> None:
    """A one-hot coefficient vector adds exactly that unit to g0, for every unit."""
    units = candide.shape_units if kind == "shape" else candide.action_units
    for k in range(len(units)):
        onehot = np.zeros(len(units))
        onehot[k] = 1.0
        out = candide.deform(sigma=onehot) if kind == "shape" else candide.deform(alpha=onehot)
        np.testing.assert_array_equal(out, candide.vertices + units[k], err_msg=f"unit {k}")


def test_deform_jaw_drop(candide: CandideModel) -> None:
    """alpha = 0.5 on AUV11 moves the chin (vertex 10) by half of (0, -0.13, -0.15)."""
    alpha = np.zeros(65)
    alpha[candide.action_unit_index("AUV11")] = 0.5
    out = candide.deform(alpha=alpha)
    np.testing.assert_allclose(out[10] - candide.vertices[10], [0.0, -0.065, -0.075], atol=1e-15)
    assert np.array_equal(out[0], candide.vertices[0])  # the top of the head stays


@pytest.mark.parametrize(
    ("sigma_shape", "alpha_shape", "out_shape"),
    [
        ((14,), (5, 65), (5, 113, 3)),
        ((14,), (2, 3, 65), (2, 3, 113, 3)),
        ((5, 14), (5, 65), (5, 113, 3)),
        ((4, 1, 14), (3, 65), (4, 3, 113, 3)),
        ((7, 14), None, (7, 113, 3)),
        (None, (6, 65), (6, 113, 3)),
    ],
)
def test_deform_batched(candide: CandideModel, sigma_shape, alpha_shape, out_shape) -> None:
    """Leading axes of sigma and alpha broadcast; each entry is the unbatched result."""
    rng = np.random.default_rng(11)
    sigma = None if sigma_shape is None else rng.standard_normal(sigma_shape)
    alpha = None if alpha_shape is None else rng.standard_normal(alpha_shape)
    out = candide.deform(sigma, alpha)
    assert out.shape == out_shape
    batch = out_shape[:-2]
    s = np.broadcast_to(sigma, batch + (14,)) if sigma is not None else None
    a = np.broadcast_to(alpha, batch + (65,)) if alpha is not None else None
    for index in np.ndindex(*batch):
        one = candide.deform(None if s is None else s[index], None if a is None else a[index])
        np.testing.assert_allclose(out[index], one, rtol=0, atol=1e-12)


def test_deform_matches_explicit_sum(candide: CandideModel) -> None:
    """deform equals g0 + sum_l sigma_l S_l + sum_k alpha_k A_k summed in a loop."""
    rng = np.random.default_rng(5)
    sigma, alpha = rng.standard_normal(14), rng.standard_normal(65)
    expected = candide.vertices.copy()
    for coefficient, unit in zip(sigma, candide.shape_units, strict=True):
        expected += coefficient * unit
    for coefficient, unit in zip(alpha, candide.action_units, strict=True):
        expected += coefficient * unit
    np.testing.assert_allclose(candide.deform(sigma, alpha), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_deform_is_linear(candide: CandideModel, seed: int) -> None:
    """deform(a + b) - g0 == (deform(a) - g0) + (deform(b) - g0), and scales with c."""
    rng = np.random.default_rng(seed)
    sa, sb = rng.standard_normal((2, 14))
    aa, ab = rng.standard_normal((2, 65))
    g0 = candide.vertices
    both = candide.deform(sa + sb, aa + ab) - g0
    apart = (candide.deform(sa, aa) - g0) + (candide.deform(sb, ab) - g0)
    np.testing.assert_allclose(both, apart, rtol=0, atol=1e-12)
    c = rng.uniform(-3.0, 3.0)
    np.testing.assert_allclose(
        candide.deform(c * sa, c * aa) - g0, c * (candide.deform(sa, aa) - g0), rtol=0, atol=1e-12
    )


def test_deform_function_matches_method() -> None:
    """The module function with the arrays gives what the method gives."""
    rng = np.random.default_rng(8)
    model = _small_model(rng)
    sigma, alpha = rng.standard_normal((4, 3)), rng.standard_normal((4, 4))
    out = deform(model.vertices, model.shape_units, model.action_units, sigma, alpha)
    assert out.shape == (4, 7, 3)
    np.testing.assert_array_equal(out, model.deform(sigma, alpha))
    # Lists work as well as arrays.
    np.testing.assert_array_equal(
        deform(model.vertices.tolist(), model.shape_units, model.action_units, [1, 0, 0]),
        model.vertices + model.shape_units[0],
    )


@pytest.mark.parametrize(
    ("sigma", "alpha", "message"),
    [
        (np.zeros(13), None, "sigma must end in an axis of length 14"),
        (np.zeros(15), None, "sigma must end in an axis of length 14"),
        (np.zeros((14, 1)), None, "sigma must end in an axis of length 14"),
        (np.float64(1.0), None, "sigma must end in an axis of length 14"),
        (None, np.zeros(64), "alpha must end in an axis of length 65"),
        (None, np.zeros((3, 66)), "alpha must end in an axis of length 65"),
        (np.zeros(14), np.zeros(14), "alpha must end in an axis of length 65"),
        (np.zeros(65), np.zeros(65), "sigma must end in an axis of length 14"),
    ],
)
def test_deform_wrong_length(candide: CandideModel, sigma, alpha, message: str) -> None:
    """A coefficient array whose last axis is not L (sigma) or K (alpha) is a ValueError."""
    with pytest.raises(ValueError, match=message):
        candide.deform(sigma, alpha)


# -- rotation and pose -------------------------------------------------------------------
def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_rotation_is_orthonormal_batched() -> None:
    """Random batches of angles give (N, 3, 3) rotations: R R^T = I and det R = 1."""
    rng = np.random.default_rng(21)
    yaw, pitch, roll = rng.uniform(-np.pi, np.pi, size=(3, 50))
    r = rotation_matrix(yaw, pitch, roll)
    assert r.shape == (50, 3, 3)
    np.testing.assert_allclose(
        r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, rtol=0, atol=1e-12)


def test_rotation_broadcasts() -> None:
    """Angles of shapes (4, 1), (1, 5) and () broadcast to (4, 5, 3, 3)."""
    rng = np.random.default_rng(22)
    yaw, pitch = rng.uniform(-1, 1, size=(4, 1)), rng.uniform(-1, 1, size=(1, 5))
    r = rotation_matrix(yaw, pitch, 0.3)
    assert r.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(r[2, 3], rotation_matrix(yaw[2, 0], pitch[0, 3], 0.3), atol=1e-15)
    assert rotation_matrix(0.1, 0.2, 0.3).shape == (3, 3)


def test_rotation_of_zero_is_identity() -> None:
    """Zero angles give the identity exactly."""
    assert np.array_equal(rotation_matrix(0.0, 0.0, 0.0), np.eye(3))


def test_rotation_order_is_rz_ry_rx() -> None:
    """R(yaw, pitch, roll) = Rz(roll) Ry(yaw) Rx(pitch): pitch acts first, roll last."""
    rng = np.random.default_rng(23)
    for yaw, pitch, roll in rng.uniform(-np.pi, np.pi, size=(20, 3)):
        expected = _rz(roll) @ _ry(yaw) @ _rx(pitch)
        np.testing.assert_allclose(rotation_matrix(yaw, pitch, roll), expected, atol=1e-15)
    # With yaw = pitch = 90 degrees, +y goes to +z under pitch, then +z to +x under yaw;
    # the other order (yaw first) would send +y to +z.
    quarter = np.pi / 2
    np.testing.assert_allclose(
        rotation_matrix(quarter, quarter, 0.0) @ [0, 1, 0], [1, 0, 0], atol=1e-15
    )


@pytest.mark.parametrize(
    ("angles", "axis", "image"),
    [
        # Yaw turns the face (which looks along +z) towards +x, the subject's left.
        ((90, 0, 0), (0, 0, 1), (1, 0, 0)),
        ((90, 0, 0), (1, 0, 0), (0, 0, -1)),
        ((90, 0, 0), (0, 1, 0), (0, 1, 0)),
        # Pitch turns +y (up) towards +z (the viewer): the face tilts down.
        ((0, 90, 0), (0, 1, 0), (0, 0, 1)),
        ((0, 90, 0), (0, 0, 1), (0, -1, 0)),
        # Roll turns +x towards +y: counter-clockwise as the viewer sees it.
        ((0, 0, 90), (1, 0, 0), (0, 1, 0)),
        ((0, 0, 90), (0, 1, 0), (-1, 0, 0)),
        ((0, 0, 90), (0, 0, 1), (0, 0, 1)),
        ((180, 0, 0), (0, 0, 1), (0, 0, -1)),
    ],
)
def test_rotation_axes(angles, axis, image) -> None:
    """Quarter turns about each axis map the unit vectors as the convention says."""
    yaw, pitch, roll = np.radians(angles)
    np.testing.assert_allclose(rotation_matrix(yaw, pitch, roll) @ axis, image, atol=1e-15)


def test_model_to_image_matches_loop() -> None:
    """model_to_image gives s R g + t with y flipped to the image's (down), vertex by
    vertex in a loop, batched over poses; one pose gives (V, 3)."""
    rng = np.random.default_rng(31)
    shaped = rng.standard_normal((3, 9, 3))
    angles = rng.uniform(-80, 80, size=(3, 3))
    scale = rng.uniform(0.5, 300.0, size=3)
    translation = rng.standard_normal((3, 2)) * 100
    out = model_to_image(shaped, scale, angles, translation)
    assert out.shape == (3, 9, 3)
    for b in range(3):
        r = rotation_matrix(*np.radians(angles[b]))
        for v in range(9):
            p = scale[b] * (r @ shaped[b, v])
            expected = [p[0] + translation[b, 0], -p[1] + translation[b, 1], p[2]]
            np.testing.assert_allclose(out[b, v], expected, rtol=1e-13, atol=1e-9)
    one = model_to_image(shaped[0], scale[0], angles[0], translation[0])
    np.testing.assert_allclose(one, out[0], atol=1e-12)


def test_euler_degrees_inverts_rotation_matrix_degrees() -> None:
    """Angles to a matrix and back (yaw within +-90), and relative_rotation composes:
    R_rel R_k = R_i."""
    rng = np.random.default_rng(33)
    angles = np.column_stack([rng.uniform(-89, 89, 50), rng.uniform(-179, 179, (50, 2))])
    np.testing.assert_allclose(euler_degrees(rotation_matrix_degrees(angles)), angles,
                               atol=1e-9)
    rel = relative_rotation(angles, angles[0])
    np.testing.assert_allclose(rel @ rotation_matrix_degrees(angles[0]),
                               rotation_matrix_degrees(angles), atol=1e-12)
    np.testing.assert_allclose(rel[0], np.eye(3), atol=1e-12)


def test_pose_identity_keeps_vertices(candide: CandideModel) -> None:
    """No rotation, scale 1 and no translation give the vertices back, y flipped."""
    out = model_to_image(candide.vertices, 1.0, np.zeros(3), np.zeros(2))
    assert np.array_equal(out, candide.vertices * [1.0, -1.0, 1.0])


# -- mesh quirks of the official file ----------------------------------------------------
def test_unused_vertices(candide: CandideModel) -> None:
    """Vertices 4, 35-39 and 41-43 belong to no triangle."""
    assert candide.unused_vertices.tolist() == [4, 35, 36, 37, 38, 39, 41, 42, 43]


def test_coincident_vertices(candide: CandideModel) -> None:
    """Exactly these pairs of vertices coincide at rest (midline copies and inner lips)."""
    v = candide.vertices
    distance = np.linalg.norm(v[:, None] - v[None], axis=-1)
    pairs = {(int(i), int(j)) for i, j in np.argwhere(distance < TOL) if i < j}
    copies = {(2, 35), (3, 36), (4, 37), (5, 38), (6, 39), (8, 41), (9, 42), (10, 43)}
    assert pairs == copies | {(40, 87), (81, 83), (82, 84)}


def test_mirror_pairing_is_a_bijection(candide: CandideModel, mirror: np.ndarray) -> None:
    """Each off-midline vertex has a mirror at (-x, y, z); the pairing is an involution."""
    v = candide.vertices
    off = np.abs(v[:, 0]) > 1e-9
    assert off.sum() == 92  # 21 vertices lie on the midline x = 0
    np.testing.assert_allclose(v[mirror], v * [-1.0, 1.0, 1.0], rtol=0, atol=TOL)
    assert sorted(mirror.tolist()) == list(range(113))
    assert np.array_equal(mirror[mirror], np.arange(113))
    assert not np.any(mirror[off] == np.flatnonzero(off))
    assert np.array_equal(mirror[~off], np.flatnonzero(~off))


def test_every_unit_is_classified(candide: CandideModel) -> None:
    """Symmetric, antisymmetric and paired units together are all 79 units, once each."""
    listed = (
        list(SYMMETRIC_UNITS)
        + list(ANTISYMMETRIC_UNITS)
        + [u for pair in MIRROR_PAIRS + ANTIMIRROR_PAIRS for u in pair]
    )
    assert sorted(listed) == sorted(candide.action_unit_ids + candide.shape_unit_ids)


@pytest.mark.parametrize("unit", SYMMETRIC_UNITS)
def test_symmetric_units(candide: CandideModel, mirror: np.ndarray, unit: str) -> None:
    """A symmetric unit moves a vertex and its mirror as mirror images (dx -> -dx)."""
    field = _unit(candide, unit)
    assert np.any(field != 0)
    np.testing.assert_allclose(_mirrored(field, mirror), field, rtol=0, atol=TOL)


@pytest.mark.parametrize("unit", ANTISYMMETRIC_UNITS)
def test_antisymmetric_units(candide: CandideModel, mirror: np.ndarray, unit: str) -> None:
    """FAP15, FAP64 and SU12 move the two sides oppositely: mirror image == minus itself."""
    field = _unit(candide, unit)
    np.testing.assert_allclose(_mirrored(field, mirror), -field, rtol=0, atol=TOL)
    assert np.abs(_mirrored(field, mirror) - field).max() > 0.01  # so not symmetric


@pytest.mark.parametrize(("left", "right"), MIRROR_PAIRS)
def test_left_right_fap_pairs(candide: CandideModel, mirror: np.ndarray, left, right) -> None:
    """Each one-sided FAP's mirror image is its partner for the other side."""
    a, b = _unit(candide, left), _unit(candide, right)
    np.testing.assert_allclose(_mirrored(a, mirror), b, rtol=0, atol=TOL)
    assert not np.array_equal(a, b)


def test_eyeball_yaw_pair(candide: CandideModel, mirror: np.ndarray) -> None:
    """FAP23/24 (eyeball yaw) both move +x, so the mirror of one is minus the other."""
    a, b = _unit(candide, "FAP23"), _unit(candide, "FAP24")
    np.testing.assert_allclose(_mirrored(a, mirror), -b, rtol=0, atol=TOL)
    assert set(np.unique(a[:, 0])) == {0.0, 1.0} and set(np.unique(b[:, 0])) == {0.0, 1.0}


def test_triangles_mirror_except_pupils(candide: CandideModel, mirror: np.ndarray) -> None:
    """The triangle set is mirror symmetric but for the pupils' split diagonals.

    Each pupil quad (67, 68, 71, 72 left; 69, 70, 73, 74 right) is cut into two triangles
    along a diagonal that does not mirror the other eye's.
    """
    tris = {frozenset(t) for t in candide.triangles.tolist()}
    mirrored = {frozenset(mirror[list(t)].tolist()) for t in tris}
    unmatched = sorted(sorted(t) for t in tris - mirrored)
    assert unmatched == [[67, 68, 72], [67, 71, 72], [69, 70, 73], [70, 73, 74]]


def test_oriented_triangles_keep_vertex_sets(candide: CandideModel) -> None:
    """Each oriented triangle is its original, or the original with two corners swapped."""
    tri = candide.triangles
    out = candide.oriented_triangles()
    assert out.shape == tri.shape and out.dtype == np.int64
    same = np.all(out == tri, axis=1)
    swapped = np.all(out == tri[:, [0, 2, 1]], axis=1)
    assert np.all(same | swapped)
    assert np.array_equal(np.sort(out, axis=1), np.sort(tri, axis=1))
    assert not candide.triangles.flags.writeable  # the model's own array is untouched


def test_oriented_triangles_flip_count(candide: CandideModel) -> None:
    """146 of the 184 triangles are flipped; 38 are already wound outward.

    The file winds most triangles clockwise seen from outside (normal (b - a) x (c - a)
    pointing into the head). The 38 stored the other way are 10 around the lower lip and
    chin (71..84), 9 on the cheeks beside the mouth (88..98, about vertices 90 and 91),
    5 at the eyelids (122..125, 143) and 14 of the 28 triangles round the eyeballs and
    pupils (156..183). (The module docstring's "36" is off by two.)
    """
    flipped = np.any(candide.oriented_triangles() != candide.triangles, axis=1)
    assert flipped.sum() == 146
    kept = np.flatnonzero(~flipped)
    assert len(kept) == 38
    assert np.count_nonzero(kept < 156) == 24
    assert np.count_nonzero(np.isin(candide.triangles[kept], np.arange(67, 75)).any(axis=1)) == 14


@pytest.mark.parametrize("behind", ["library", (0.0, 0.0, -1.0), (0.0, 0.0, -1.371)])
def test_oriented_normals_point_outward(candide: CandideModel, behind) -> None:
    """Every normal (b - a) x (c - a) points away from a point well behind the face.

    "library" is the point oriented_triangles uses, (0, mean y, min z - 1).
    """
    v = candide.vertices
    if behind == "library":
        behind = (0.0, v[:, 1].mean(), v[:, 2].min() - 1.0)
    tri = candide.oriented_triangles()
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    normal = np.cross(b - a, c - a)
    assert np.linalg.norm(normal, axis=1).min() > 1e-5  # no degenerate triangle
    away = np.einsum("ij,ij->i", normal, (a + b + c) / 3.0 - np.asarray(behind))
    assert np.all(away > 0)


def test_oriented_normals_mostly_face_viewer(candide: CandideModel) -> None:
    """180 outward normals have z > 0; the other 4 are nearly horizontal.

    They are the lip-corner triangles 72 and 78 and the eyelid/eyeball triangles 166
    and 176; seen from a point further back (z = -3) these four are the only ones that
    seem to face away, which is why the orientation uses a point close behind the face.
    """
    v = candide.vertices
    tri = candide.oriented_triangles()
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    normal = np.cross(b - a, c - a)
    assert np.flatnonzero(normal[:, 2] <= 0).tolist() == [72, 78, 166, 176]
    far = np.einsum("ij,ij->i", normal, (a + b + c) / 3.0 - [0.0, 0.0, -3.0])
    assert np.flatnonzero(far <= 0).tolist() == [72, 78, 166, 176]


def test_oriented_triangles_ignore_input_winding(candide: CandideModel) -> None:
    """Whatever the winding given, the result is the same; orienting twice changes nothing."""
    rng = np.random.default_rng(41)
    reference = candide.oriented_triangles()
    scrambled = candide.triangles.copy()
    swap = rng.random(len(scrambled)) < 0.5
    scrambled[swap] = scrambled[swap][:, [0, 2, 1]]
    roll = rng.integers(0, 3, size=len(scrambled))  # cyclic shifts keep the winding
    scrambled = np.take_along_axis(scrambled, (np.arange(3) + roll[:, None]) % 3, axis=1)
    out = oriented_triangles(candide.vertices, scrambled)
    # Same winding as the reference: equal up to a cyclic shift of each row.
    shifts = [np.roll(out, k, axis=1) for k in range(3)]
    assert np.all(np.any([np.all(x == reference, axis=1) for x in shifts], axis=0))
    assert np.array_equal(oriented_triangles(candide.vertices, reference), reference)
