"""The CANDIDE-3 face mask as an immutable model, and its forward deformation.

CANDIDE-3 (J. Ahlberg, "CANDIDE-3 -- an updated parameterised face", Report
LiTH-ISY-R-2326, Linkoping University, 2001) is a wireframe of 113 vertices and 184
triangles with linear shape units ``S`` (who the person is) and animation units ``A``
(what the face does). The deformed, posed mask is

    g = R s (g0 + S sigma + A alpha) + t                                 (Eq. 1)

This module holds the model data (:class:`CandideModel`) and the pure, batched maths
of Eq. 1 (:func:`deform`, and the pose :func:`model_to_image`). Reading and writing ``.wfm`` files
lives in :mod:`facemime.model.wfm`; finding the file lives in :mod:`facemime.model.files`.

Coordinates are the model's own: x to the subject's left (the viewer's right), y up,
z towards the viewer; the head is about 2 units tall.

Mesh quirks of the official 3.1.6 file
--------------------------------------
- Vertices 4, 35, 36, 37, 38, 39, 41, 42 and 43 are used by no triangle; 35-39 and
  41-43 duplicate midline vertices 2-6 and 8-10 (see :attr:`CandideModel.unused_vertices`).
- Vertices 40/87, 81/83 and 82/84 coincide at rest: they are the inner upper and lower
  lip, which part when the jaw drops.
- Triangle winding is mixed: 38 of the 184 triangles are wound the other way from the
  other 146.
  :func:`oriented_triangles` returns them all wound the same way.
- FAP units (``FAP3`` .. ``FAP64``) hold unit direction vectors in model coordinates;
  the MPEG-4 FAPU named by their tag (``MNS``, ``MW``, ``ENS``, ``ES``, ``IRISD``) is not
  applied, so a fitted FAP coefficient is in model units.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._arrays import readonly

__all__ = ["CandideModel", "deform", "rotation_matrix", "oriented_triangles",
           "vertex_normals", "rotation_matrix_degrees", "euler_degrees", "relative_rotation",
           "rotation_vector", "rotation_from_vector", "mean_rotation",
           "model_to_image"]


@dataclass(frozen=True, eq=False)
class CandideModel:
    """The CANDIDE-3 model: read-only arrays parsed once from a ``.wfm`` file.

    Attributes
    ----------
    vertices : (V, 3) ndarray of float64
        The mean shape ``g0``, model units.
    triangles : (T, 3) ndarray of int64
        Vertex indices of each triangle, as stored in the file (mixed winding).
    action_units : (K, V, 3) ndarray of float64
        Animation unit displacements ``A``, model units per unit of alpha.
    action_unit_ids : tuple of str, length K
        Normalised ids in file order: ``AUV0``, ``AUV11``, ..., ``FAP3``, ... ``FAP64``.
    action_unit_names : tuple of str, length K
        Full names as in the file, e.g. ``Jaw drop (AU26/27)``, ``open_jaw``.
    action_unit_fapu : tuple of (str or None), length K
        The MPEG-4 FAPU tag of each FAP unit (``MNS``, ``MW``, ...), None for AUV units
        and for FAP units without one.
    shape_units : (L, V, 3) ndarray of float64
        Shape unit displacements ``S``.
    shape_unit_ids : tuple of str, length L
        ``SU0`` .. ``SU13``.
    shape_unit_names : tuple of str, length L
        Full names, e.g. ``Head height``.
    animation_parameters : (K,) ndarray of float64
        The file's stored animation parameter values (zero where not given).
    shape_parameters : (L,) ndarray of float64
        The file's stored shape parameter values (zero where not given).
    texture_coordinates : (N, 2) ndarray of float64
        The file's texture section (empty in the official file).
    global_rotation, global_scale, global_translation : (3,) ndarray of float64
        The file's global motion section.
    header : tuple of str
        The comment lines before the vertex list, without the leading ``#``.
    version : str
        Model version from the header (``3.1.6``), or ``""`` if not stated.
    sha256 : str or None
        Checksum of the file the model was read from.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    action_units: np.ndarray
    action_unit_ids: tuple[str, ...]
    action_unit_names: tuple[str, ...]
    action_unit_fapu: tuple[str | None, ...]
    shape_units: np.ndarray
    shape_unit_ids: tuple[str, ...]
    shape_unit_names: tuple[str, ...]
    animation_parameters: np.ndarray
    shape_parameters: np.ndarray
    texture_coordinates: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    global_rotation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    global_scale: np.ndarray = field(default_factory=lambda: np.ones(3))
    global_translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    header: tuple[str, ...] = ()
    version: str = ""
    sha256: str | None = None

    def __post_init__(self) -> None:
        arrays = {
            "vertices": np.float64,
            "triangles": np.int64,
            "action_units": np.float64,
            "shape_units": np.float64,
            "animation_parameters": np.float64,
            "shape_parameters": np.float64,
            "texture_coordinates": np.float64,
            "global_rotation": np.float64,
            "global_scale": np.float64,
            "global_translation": np.float64,
        }
        for name, dtype in arrays.items():
            object.__setattr__(self, name, readonly(getattr(self, name), dtype))
        for name in (
            "action_unit_ids",
            "action_unit_names",
            "action_unit_fapu",
            "shape_unit_ids",
            "shape_unit_names",
            "header",
        ):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        n_v = self.vertices.shape[0]
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"vertices must be (V, 3), got {self.vertices.shape}")
        if self.triangles.ndim != 2 or self.triangles.shape[1] != 3:
            raise ValueError(f"triangles must be (T, 3), got {self.triangles.shape}")
        if self.triangles.size and (self.triangles.min() < 0 or self.triangles.max() >= n_v):
            raise ValueError(f"triangle indices must lie in [0, {n_v})")
        k, ell = len(self.action_unit_ids), len(self.shape_unit_ids)
        if self.action_units.shape != (k, n_v, 3):
            raise ValueError(f"action_units must be ({k}, {n_v}, 3), got {self.action_units.shape}")
        if self.shape_units.shape != (ell, n_v, 3):
            raise ValueError(f"shape_units must be ({ell}, {n_v}, 3), got {self.shape_units.shape}")
        if not (len(self.action_unit_names) == len(self.action_unit_fapu) == k):
            raise ValueError("action unit ids, names and FAPU tags must have one entry per unit")
        if len(self.shape_unit_names) != ell:
            raise ValueError("shape unit ids and names must have one entry per unit")
        if self.animation_parameters.shape != (k,) or self.shape_parameters.shape != (ell,):
            raise ValueError("parameter vectors must have one value per unit")

    # -- sizes -------------------------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        """Number of vertices ``V`` (113 for CANDIDE-3)."""
        return int(self.vertices.shape[0])

    @property
    def n_triangles(self) -> int:
        """Number of triangles ``T`` (184)."""
        return int(self.triangles.shape[0])

    @property
    def n_action_units(self) -> int:
        """Number of animation units ``K`` (65: 11 AUV and 54 FAP units)."""
        return int(self.action_units.shape[0])

    @property
    def n_shape_units(self) -> int:
        """Number of shape units ``L`` (14)."""
        return int(self.shape_units.shape[0])

    @property
    def unused_vertices(self) -> np.ndarray:
        """(M,) int array: vertices referenced by no triangle, ascending."""
        used = np.zeros(self.n_vertices, dtype=bool)
        used[self.triangles.ravel()] = True
        return np.flatnonzero(~used)

    def summary(self) -> str:
        """One line of counts, e.g. ``113 vertices, 184 triangles, 65 animation units, ...``."""
        return self.summary_of(vertices=self.n_vertices, triangles=self.n_triangles,
                               action_units=self.n_action_units, shape_units=self.n_shape_units)

    @staticmethod
    def summary_of(*, vertices: int, triangles: int, action_units: int, shape_units: int) -> str:
        """The :meth:`summary` line for given counts."""
        return (f"{vertices} vertices, {triangles} triangles, "
                f"{action_units} animation units, {shape_units} shape units")

    # -- lookup --------------------------------------------------------------------------
    def action_unit_index(self, unit: str) -> int:
        """Index of an action unit by id (``AUV11``, ``FAP3``; case and spaces ignored).

        Raises
        ------
        KeyError
            If no unit has that id; the message lists the valid ids.
        """
        return _index_of(unit, self.action_unit_ids, "action unit")

    def shape_unit_index(self, unit: str) -> int:
        """Index of a shape unit by id (``SU0`` .. ``SU13``)."""
        return _index_of(unit, self.shape_unit_ids, "shape unit")

    # -- maths -------------------------------------------------------------------------
    def deform(self, sigma: np.ndarray | None = None,
               alpha: np.ndarray | None = None) -> np.ndarray:
        """Deformed mask ``g0 + S sigma + A alpha``; see :func:`deform`."""
        return deform(self.vertices, self.shape_units, self.action_units, sigma, alpha)

    def full_alpha(self, unit_ids: tuple[str, ...] | list[str], values: np.ndarray
                   ) -> np.ndarray:
        """(..., K) alpha over all the model's action units from some units' values.

        Parameters
        ----------
        unit_ids : sequence of str, length J
            Action unit ids (``AUV11``, ``FAP3``, ...).
        values : (..., J) array_like
            Their coefficients; the other units are zero.
        """
        v = np.asarray(values, dtype=np.float64)
        alpha = np.zeros(v.shape[:-1] + (self.n_action_units,))
        alpha[..., [self.action_unit_index(u) for u in unit_ids]] = v
        return alpha

    def oriented_triangles(self) -> np.ndarray:
        """(T, 3) triangles all wound counter-clockwise seen from outside; see
        :func:`oriented_triangles`."""
        return oriented_triangles(self.vertices, self.triangles)

    def replace(self, **changes: Any) -> CandideModel:
        """A copy with some fields changed (the model itself is immutable)."""
        return dataclasses.replace(self, **changes)


def _normalise_id(unit: str) -> str:
    return "".join(unit.split()).upper()


def _index_of(unit: str, ids: tuple[str, ...], kind: str) -> int:
    key = _normalise_id(unit)
    for i, candidate in enumerate(ids):
        if candidate == key:
            return i
    raise KeyError(f"no {kind} {unit!r}; expected one of {', '.join(ids)}")


def deform(
    vertices: np.ndarray,
    shape_units: np.ndarray,
    action_units: np.ndarray,
    sigma: np.ndarray | None = None,
    alpha: np.ndarray | None = None,
) -> np.ndarray:
    """Shape and animate the mask: ``g0 + S sigma + A alpha`` (Eq. 1 without pose).

    Parameters
    ----------
    vertices : (V, 3) array_like
        Mean shape ``g0``.
    shape_units : (L, V, 3) array_like
        Shape unit displacements ``S``.
    action_units : (K, V, 3) array_like
        Action unit displacements ``A``.
    sigma : (..., L) array_like, optional
        Shape coefficients; zero if omitted.
    alpha : (..., K) array_like, optional
        Action coefficients; zero if omitted. Leading axes of ``sigma`` and ``alpha``
        broadcast against each other (e.g. one ``sigma`` with many frames of ``alpha``).

    Returns
    -------
    (..., V, 3) ndarray
        Deformed vertices, model units.
    """
    g = np.array(vertices, dtype=np.float64)
    if sigma is not None:
        sigma = np.asarray(sigma, dtype=np.float64)
        _check_last(sigma, shape_units, "sigma")
        g = g + np.einsum("...l,lvc->...vc", sigma, shape_units)
    if alpha is not None:
        alpha = np.asarray(alpha, dtype=np.float64)
        _check_last(alpha, action_units, "alpha")
        g = g + np.einsum("...k,kvc->...vc", alpha, action_units)
    return g


def _check_last(coefficients: np.ndarray, units: np.ndarray, name: str) -> None:
    if coefficients.ndim == 0 or coefficients.shape[-1] != units.shape[0]:
        raise ValueError(
            f"{name} must end in an axis of length {units.shape[0]}, got shape {coefficients.shape}"
        )


def rotation_matrix(yaw: ArrayLike, pitch: ArrayLike, roll: ArrayLike) -> np.ndarray:
    """Rotation ``R = Rz(roll) Ry(yaw) Rx(pitch)`` from angles in radians.

    Parameters
    ----------
    yaw, pitch, roll : (...) array_like
        Rotation about the y (yaw), x (pitch) and z (roll) axes, radians; broadcast.

    Returns
    -------
    (..., 3, 3) ndarray
    """
    yaw, pitch, roll = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (yaw, pitch, roll))
    )
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    one, zero = np.ones_like(cy), np.zeros_like(cy)
    rx = np.stack([one, zero, zero, zero, cp, -sp, zero, sp, cp], -1).reshape(cy.shape + (3, 3))
    ry = np.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], -1).reshape(cy.shape + (3, 3))
    rz = np.stack([cr, -sr, zero, sr, cr, zero, zero, zero, one], -1).reshape(cy.shape + (3, 3))
    return rz @ ry @ rx


def rotation_matrix_degrees(angles: ArrayLike) -> np.ndarray:
    """(..., 3, 3) rotations from (..., 3) ``[yaw, pitch, roll]`` in degrees
    (:func:`rotation_matrix`'s convention, the performances' order)."""
    a = np.radians(np.asarray(angles, dtype=np.float64))
    return rotation_matrix(a[..., 0], a[..., 1], a[..., 2])


def euler_degrees(rotation: np.ndarray) -> np.ndarray:
    """(..., 3) ``[yaw, pitch, roll]`` in degrees of ``R = Rz(roll) Ry(yaw) Rx(pitch)``:
    the inverse of :func:`rotation_matrix_degrees` (yaw in [-90, 90])."""
    r = np.asarray(rotation, dtype=np.float64)
    yaw = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    pitch = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    roll = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.degrees(np.stack([yaw, pitch, roll], axis=-1))


def relative_rotation(angles: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The rotations that take a reference pose to each pose: ``R_i R_k^T``.

    Rotations compose by multiplying; subtracting Euler angles is right only for turns
    about one axis (a target photo turned 20 degrees and a driver turned 45 came out
    6.6 to 11.2 degrees wrong that way).

    Parameters
    ----------
    angles : (..., 3) array_like
        ``[yaw, pitch, roll]`` of each pose, degrees.
    reference : (3,) array_like
        The reference pose (the driver's neutral frame), degrees.

    Returns
    -------
    (..., 3, 3) ndarray
    """
    r_ref = rotation_matrix_degrees(reference)
    return rotation_matrix_degrees(angles) @ r_ref.T


def _vee(m: np.ndarray) -> np.ndarray:
    """(..., 3) the vector of the skew part of (..., 3, 3) matrices: ``(m - m^T) / 2``."""
    return 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                           m[..., 1, 0] - m[..., 0, 1]], axis=-1)


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """(..., 3) axis times angle (radians) of rotations: the log map, angles in [0, pi].

    Parameters
    ----------
    rotation : (..., 3, 3) array_like

    Returns
    -------
    (..., 3) ndarray
        The inverse of :func:`rotation_from_vector` for angles under pi.
    """
    r = np.asarray(rotation, dtype=np.float64)
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    w = _vee(r)
    sin = np.sin(angle)
    small = sin < 1e-6
    factor = np.where(small, 1.0 + angle ** 2 / 6.0, angle / np.where(small, 1.0, sin))
    out = w * factor[..., None]
    # Near a half turn the skew part vanishes: the axis from R + I instead.
    half = (sin < 1e-6) & (cos < 0)
    if half.any():
        b = (r[half] + np.eye(3)) / 2.0
        col = np.argmax(np.linalg.norm(b, axis=-2), axis=-1)
        axis = np.take_along_axis(b, col[:, None, None], axis=-1)[..., 0]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.where((axis * w[half]).sum(-1) < 0, -1.0, 1.0)[:, None]
        out[half] = axis * angle[half][:, None] * sign
    return out


def rotation_from_vector(vector: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations of axis-times-angle vectors (radians): the exp map (Rodrigues)."""
    v = np.asarray(vector, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1)
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0, np.sin(safe) / safe)[..., None, None]
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe ** 2)[..., None, None]
    return np.eye(3) + a * k + b * (k @ k)


def mean_rotation(rotation: np.ndarray) -> np.ndarray:
    """(3, 3) the rotation nearest the mean of (n, 3, 3) rotations (chordal mean, SVD)."""
    u, _, vt = np.linalg.svd(np.asarray(rotation, dtype=np.float64).mean(axis=0))
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def model_to_image(g: ArrayLike, scale: ArrayLike, rotation_deg: ArrayLike,
                   translation: ArrayLike) -> np.ndarray:
    """Model coordinates to image pixels, the convention of the fits.

    Parameters
    ----------
    g : (..., V, 3) array_like
        Model coordinates (x to the subject's left, y up, z towards the camera).
    scale : (...) array_like
        Pixels per model unit.
    rotation_deg : (..., 3) array_like
        ``[yaw, pitch, roll]`` in degrees, ``R = Rz(roll) Ry(yaw) Rx(pitch)``.
    translation : (..., 2) array_like
        Image position of the model origin (further columns, such as a depth, unused).

    Returns
    -------
    (..., V, 3) ndarray
        x, y in pixels (y down), z in pixels towards the camera.
    """
    g = np.asarray(g, dtype=np.float64)
    r = rotation_matrix_degrees(rotation_deg)
    s = np.asarray(scale, dtype=np.float64)[..., None, None]
    posed = s * (g @ np.swapaxes(r, -1, -2)) * np.array([1.0, -1.0, 1.0])
    t = np.asarray(translation, dtype=np.float64)[..., :2]
    return posed + np.concatenate([t, np.zeros(t.shape[:-1] + (1,))], axis=-1)[..., None, :]


def oriented_triangles(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Rewind triangles so that every normal points out of the head.

    CANDIDE-3 stores triangles with mixed winding. The mask is a shell around a point
    behind the face, so a triangle faces outward when its normal points away from that
    point; those that do not are flipped. Eyeball and pupil triangles sit in front of
    the same point and are treated alike.

    Parameters
    ----------
    vertices : (V, 3) array_like
    triangles : (T, 3) array_like of int

    Returns
    -------
    (T, 3) ndarray of int64
        Counter-clockwise seen from outside (normal ``(b - a) x (c - a)`` outward).
    """
    v = np.asarray(vertices, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    normal = np.cross(b - a, c - a)
    # A centre well behind the face: the mask spans z in about [-0.4, 0.2].
    centre = np.array([0.0, v[:, 1].mean(), v[:, 2].min() - 1.0])
    outward = np.einsum("ij,ij->i", normal, (a + b + c) / 3.0 - centre) >= 0
    out = tri.copy()
    out[~outward] = out[~outward][:, [0, 2, 1]]
    return out


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(..., V, 3) unit normals, the area-weighted mean of the adjacent triangles' normals.

    Parameters
    ----------
    vertices : (..., V, 3) array_like
    triangles : (T, 3) array_like of int
        Wound consistently (see :func:`oriented_triangles`): the normals then point out.

    Returns
    -------
    (..., V, 3) ndarray
        Zero for a vertex in no triangle.
    """
    v = np.asarray(vertices, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    a, b, c = v[..., tri[:, 0], :], v[..., tri[:, 1], :], v[..., tri[:, 2], :]
    face = np.cross(b - a, c - a)
    normals = np.zeros_like(v)
    for corner in range(3):
        np.add.at(normals, (..., tri[:, corner], slice(None)), face)  # type: ignore[arg-type]
    length = np.linalg.norm(normals, axis=-1, keepdims=True)
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)

