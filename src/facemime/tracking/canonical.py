"""MediaPipe's canonical face mesh, read from inside the FaceLandmarker ``.task`` bundle.

The bundle is a zip archive; its member ``geometry_pipeline_metadata_landmarks.binarypb``
is a serialised protocol buffer (MediaPipe's ``GeometryPipelineMetadata``) holding the
canonical face model that the facial transformation matrix maps to camera space: 468
vertices in centimetres (x to the subject's left, y up, z towards the viewer) with
texture coordinates, its triangles, and the weighted landmarks of its Procrustes fit.

Only the protocol buffer *wire format* is needed to read it, so it is decoded here
directly (:func:`wire_fields`) rather than through generated message classes::

    GeometryPipelineMetadata   1: canonical_mesh (Mesh3d)
                               2: procrustes_landmark_basis (repeated WeightedLandmarkRef)
                               3: input_source (enum)
    Mesh3d                     1: vertex_type   2: primitive_type
                               3: vertex_buffer (float, x y z u v per vertex)
                               4: index_buffer (uint32, three per triangle)
    WeightedLandmarkRef        1: landmark_id   2: weight

:func:`canonical_mesh` is what the dense MediaPipe to CANDIDE-3 correspondence table
(``mediapipe_candide_dense``) is derived from (:mod:`facemime.fitting.dense`).
"""

from __future__ import annotations

import os
import struct
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache

import numpy as np

from .._arrays import readonly
from ..errors import ModelError

__all__ = ["CanonicalMesh", "canonical_mesh", "parse_geometry_metadata", "wire_fields"]

METADATA_MEMBER = "geometry_pipeline_metadata_landmarks.binarypb"
N_CANONICAL = 468
_VARINT, _FIXED64, _BYTES, _FIXED32 = 0, 1, 2, 5


@dataclass(frozen=True, eq=False)
class CanonicalMesh:
    """MediaPipe's canonical face model.

    Attributes
    ----------
    vertices : (468, 3) ndarray of float64
        Positions in centimetres: x to the subject's left, y up, z towards the viewer.
    uv : (468, 2) ndarray of float64
        Texture coordinates.
    triangles : (T, 3) ndarray of int64
    procrustes_landmarks : (M,) ndarray of int64
        Landmarks MediaPipe uses to fit the transformation matrix ...
    procrustes_weights : (M,) ndarray of float64
        ... and their weights.
    """

    vertices: np.ndarray
    uv: np.ndarray
    triangles: np.ndarray
    procrustes_landmarks: np.ndarray
    procrustes_weights: np.ndarray

    def __post_init__(self) -> None:
        for name, dtype in (("vertices", np.float64), ("uv", np.float64),
                            ("triangles", np.int64), ("procrustes_landmarks", np.int64),
                            ("procrustes_weights", np.float64)):
            object.__setattr__(self, name, readonly(getattr(self, name), dtype))


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if i >= len(data):
            raise ValueError("truncated varint")
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def wire_fields(data: bytes) -> Iterator[tuple[int, int, int | bytes]]:
    """Decode one level of a protocol buffer: ``(field number, wire type, value)``.

    Varints come back as ``int``; fixed32, fixed64 and length-delimited fields as their
    raw ``bytes``.

    Raises
    ------
    ValueError
        On a truncated message or a wire type this reader does not know (groups).
    """
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        number, wire = key >> 3, key & 7
        value: int | bytes
        if wire == _VARINT:
            value, i = _varint(data, i)
        elif wire in (_FIXED32, _FIXED64, _BYTES):
            if wire == _BYTES:
                size, i = _varint(data, i)
            else:
                size = 4 if wire == _FIXED32 else 8
            if i + size > len(data):
                raise ValueError(f"field {number} runs past the end of the message")
            value, i = data[i:i + size], i + size
        else:
            raise ValueError(f"unsupported wire type {wire} in field {number}")
        yield number, wire, value


def _as_bytes(value: int | bytes) -> bytes:
    """A field's raw bytes (fixed or length-delimited), or a ValueError for a varint."""
    if not isinstance(value, bytes):
        raise ValueError("expected a fixed-size or length-delimited field, got a varint")
    return value


def _floats(wire: int, value: int | bytes) -> list[float]:
    if wire == _FIXED32:  # one unpacked float
        return [struct.unpack("<f", _as_bytes(value))[0]]
    if wire == _BYTES:  # packed
        return list(np.frombuffer(_as_bytes(value), dtype="<f4"))
    raise ValueError("expected a float field")


def _uints(wire: int, value: int | bytes) -> list[int]:
    if wire == _VARINT and isinstance(value, int):
        return [value]
    if wire == _BYTES:  # packed varints
        packed = _as_bytes(value)
        out, i = [], 0
        while i < len(packed):
            v, i = _varint(packed, i)
            out.append(v)
        return out
    raise ValueError("expected a varint field")


def parse_geometry_metadata(data: bytes) -> CanonicalMesh:
    """Decode a serialised ``GeometryPipelineMetadata`` into a :class:`CanonicalMesh`.

    Raises
    ------
    ValueError
        If the message is malformed or its mesh is not 468 vertices of x y z u v.
    """
    vertex_buffer: list[float] = []
    index_buffer: list[int] = []
    landmarks: list[int] = []
    weights: list[float] = []
    for number, wire, value in wire_fields(data):
        if number == 1 and wire == _BYTES:
            for field, fwire, fvalue in wire_fields(_as_bytes(value)):
                if field == 3:
                    vertex_buffer.extend(_floats(fwire, fvalue))
                elif field == 4:
                    index_buffer.extend(_uints(fwire, fvalue))
        elif number == 2 and wire == _BYTES:
            ref = {field: fvalue for field, _, fvalue in wire_fields(_as_bytes(value))}
            index = ref.get(1, 0)
            if not isinstance(index, int):
                raise ValueError("a Procrustes landmark index is not a varint")
            landmarks.append(index)
            weights.append(struct.unpack("<f", _as_bytes(ref[2]))[0] if 2 in ref else 0.0)
    if len(vertex_buffer) != N_CANONICAL * 5:
        raise ValueError(f"expected {N_CANONICAL} vertices of x y z u v, got "
                         f"{len(vertex_buffer)} floats")
    if not index_buffer or len(index_buffer) % 3 or max(index_buffer) >= N_CANONICAL:
        raise ValueError("the index buffer is not triangles over the canonical vertices")
    buffer = np.array(vertex_buffer, dtype=np.float64).reshape(N_CANONICAL, 5)
    return CanonicalMesh(
        vertices=buffer[:, :3],
        uv=buffer[:, 3:],
        triangles=np.array(index_buffer, dtype=np.int64).reshape(-1, 3),
        procrustes_landmarks=np.array(landmarks, dtype=np.int64),
        procrustes_weights=np.array(weights, dtype=np.float64),
    )


@cache
def _cached(path: str, mtime: float) -> CanonicalMesh:
    try:
        with zipfile.ZipFile(path) as bundle:
            data = bundle.read(METADATA_MEMBER)
    except (OSError, zipfile.BadZipFile, KeyError) as exc:
        raise ModelError(f"cannot read the canonical face mesh from {path}: {exc}") from None
    try:
        return parse_geometry_metadata(data)
    except ValueError as exc:
        raise ModelError(f"{path}: {METADATA_MEMBER}: {exc}") from None


def canonical_mesh(task_path: str | os.PathLike) -> CanonicalMesh:
    """The canonical face mesh inside a FaceLandmarker ``.task`` bundle (read once).

    Raises
    ------
    ModelError
        If the bundle cannot be read or holds no valid geometry metadata.
    """
    path = os.fspath(task_path)
    try:
        mtime = os.stat(path).st_mtime
    except OSError as exc:
        raise ModelError(f"cannot read the canonical face mesh from {path}: "
                         f"{exc.strerror}") from None
    return _cached(path, mtime)
