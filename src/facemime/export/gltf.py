"""glTF 2.0 morph-target animation of a performance (``.glb``, or ``.gltf`` + ``.bin``).

The file holds one mesh, the neutral CANDIDE-3 mask of the face being animated
(``g0 + S sigma``: the target's fitted shape units, or the model's mean shape without a
target), with vertex normals and consistently wound triangles, textured from the
target's photo where there is one. Each action unit ``k`` of the performance is two
morph targets, ``"<id>+ <name>"`` holding ``c_k A_k`` and ``"<id>- <name>"`` holding
``-c_k A_k`` (model units), where the scale ``c_k`` (:func:`unit_scales`) is the unit's
typical largest coefficient, so that weight 1 is its full typical displacement. The
animation plays ``max(alpha_k, 0) / c_k`` and ``max(-alpha_k, 0) / c_k`` on them
(:func:`split_weights`) at the driver's timestamps: every weight is in [0, 1], so no
importer's clamp at 0 or at 1 changes the motion, and at time ``t`` the mesh is still
``g0 + S sigma + sum_k alpha_k(t) A_k`` (Eq. 5 of the report). The gaze's four signed
targets are split the same way (scale 1). With head motion a second set of channels
moves the node: rotation, translation and scale relative to the driver's neutral frame.
The scene's extras hold the source's frame rate and frame range (:func:`frame_range`),
which Blender's importer turns into the scene's custom properties.

The mesh has a second primitive, the inside of the mouth (:mod:`facemime.render.mouth`:
a cavity closed at the back, teeth and a tongue, textured by facemime's own atlas), with
the same morph targets: its vertices are affine in the mask's, so each unit's
displacement of it is exact, and it opens and closes with the lips and the jaw. No
viewer sees the background through an open mouth.

Axes: CANDIDE's model axes (x to the subject's left, y up, z towards the camera) are
glTF's (+y up, the asset faces +z), so the vertices go in unchanged, in model units
(the mask is about 2 units tall).
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, UsageError
from ..io.files import PendingFile, full_disk_is_an_error
from ..model.candide import CandideModel, euler_degrees, relative_rotation, rotation_matrix_degrees
from ..model.candide import vertex_normals as mask_normals
from ..performance import Performance, portable_source
from ..performance.series import ease_low_confidence, fill_missing, relative_actions
from ..render.lips import face_image
from ..render.mouth import lip_backs, mouth_atlas, mouth_interior, photo_tone
from ..retarget.target import Target

__all__ = ["GltfScene", "build_gltf", "write_gltf", "vertex_normals", "normal_deltas",
           "quaternions", "weight_track", "head_track", "texture_image", "glb_bytes",
           "to_pygltf", "mouth_image", "mouth_primitive", "gaze_targets", "gaze_weights",
           "GAZE_TARGETS", "typical_scales", "unit_scales", "split_weights", "merge_weights",
           "split_names", "frame_range"]

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
#: Longest side of the texture cut from the target photo, pixels.
TEXTURE_SIZE = 1024
#: Colour of the untextured mask (linear RGB).
MASK_COLOUR = (0.80, 0.62, 0.52, 1.0)


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit vertex normals for glTF (:func:`facemime.model.candide.vertex_normals`), float32.

    Parameters
    ----------
    vertices : (V, 3) array_like
    triangles : (T, 3) array_like of int
        Counter-clockwise seen from outside (see :meth:`CandideModel.oriented_triangles`).

    Returns
    -------
    (V, 3) ndarray of float32
        Unit length; vertices in no triangle (or only degenerate ones) get ``+z``.
    """
    normals = mask_normals(vertices, triangles)
    normals = np.where(np.linalg.norm(normals, axis=1, keepdims=True) > 1e-12, normals,
                       [0.0, 0.0, 1.0]).astype(np.float32)
    # Renormalise in float32, so that the validator's unit-length check holds exactly.
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


#: Displacement (model units) of a unit's largest-moving vertex at which its normals'
#: change is taken when no weight is given for it (:func:`normal_deltas`).
NORMAL_STEP = 0.01


def normal_deltas(base: np.ndarray, units: np.ndarray, triangles: np.ndarray,
                  reach: np.ndarray | None = None) -> np.ndarray:
    """(K, V, 3) morph-target normal deltas: how the normals turn per unit of each weight.

    Renderers show ``n(base) + sum_k w_k delta_k``, renormalised. Each delta is the
    secant of the unit normals along its unit, from the neutral mask to the weight
    ``reach[k]``, so that the morph is right where the animation goes; the mask bends
    non-linearly, so a tangent at zero would miss at the larger weights.

    Parameters
    ----------
    base : (V, 3) array_like
        The neutral mask.
    units : (K, V, 3) array_like
        Action unit displacements.
    triangles : (T, 3) array_like of int
        Consistently wound.
    reach : (K,) array_like, optional
        The weight to take each secant at (e.g. a performance's typical magnitude);
        zero or missing: where the unit's largest-moving vertex has moved
        :data:`NORMAL_STEP` model units.
    """
    base = np.asarray(base, dtype=np.float64)
    units = np.asarray(units, dtype=np.float64)
    size = np.linalg.norm(units, axis=2).max(axis=1)
    fallback = np.where(size > 0, NORMAL_STEP / np.maximum(size, 1e-12), 0.0)
    step = fallback if reach is None else np.asarray(reach, dtype=np.float64)
    step = np.where(np.isfinite(step) & (np.abs(step) * size > 1e-4), step, fallback)
    moved = mask_normals(base + step[:, None, None] * units, triangles)
    rest = mask_normals(base, triangles)
    with np.errstate(invalid="ignore", divide="ignore"):
        deltas = (moved - rest) / step[:, None, None]
    return np.where(step[:, None, None] != 0, deltas, 0.0)


def quaternions(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` (glTF's order) of rotation matrices.

    Parameters
    ----------
    rotation : (..., 3, 3) array_like

    Returns
    -------
    (..., 4) ndarray
        ``w >= 0``.
    """
    m = np.asarray(rotation, dtype=np.float64)
    # Four candidate formulas; each is well conditioned where its component is largest.
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = np.stack([
        np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                  m[..., 1, 0] - m[..., 0, 1], 1 + trace], -1),
        np.stack([1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0],
                  m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], -1),
        np.stack([m[..., 0, 1] + m[..., 1, 0], 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                  m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1],
                  1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2], m[..., 1, 0] - m[..., 0, 1]],
                 -1),
    ], -2)
    diag = np.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0, -q, q)


def weight_track(performance: Performance, *, relative: bool = False) -> np.ndarray:
    """(n, K) morph weights: the performance's action units, frames without a face filled.

    A missing frame holds the last fitted values for a second, then eases to zero (the
    neutral face), as :func:`facemime.performance.series.fill_missing` does for the animation;
    frames of low confidence are eased over
    (:func:`facemime.performance.series.ease_low_confidence`). With ``relative`` the driver's
    neutral frame is subtracted first, as ``animate`` does
    (:func:`facemime.performance.series.relative_actions`).
    """
    performance = ease_low_confidence(performance)
    actions = relative_actions(performance) if relative else performance.actions
    return fill_missing(actions, performance.success, performance.time)


def head_track(performance: Performance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The head's motion relative to the driver's neutral frame, in glTF node terms.

    Rotation: the motion since the neutral frame, ``R_i R_k^T`` (``R = Rz(roll) Ry(yaw)
    Rx(pitch)`` of each frame's angles; composed, not the angles subtracted).
    Translation: the image displacement of the model origin divided by the neutral
    frame's scale, so in model units, with y up, and z = 0: the fits are weak
    perspective, so coming nearer shows as the scale, the ratio of the frame's scale to
    the neutral frame's (the pose method's depth column is that same scale turned into
    millimetres, ``depth_mm``, and is not applied twice). Frames without a face hold the last
    pose for a second, then ease back to the neutral pose; frames of low confidence are
    eased over (:func:`facemime.performance.series.ease_low_confidence`).

    Returns
    -------
    translation : (n, 3) ndarray
        Model units.
    rotation : (n, 4) ndarray
        Unit quaternions ``(x, y, z, w)``.
    scale : (n, 3) ndarray
        Uniform.
    """
    p = ease_low_confidence(performance)
    k = p.neutral_frame
    s0 = p.scale[k]
    t = np.asarray(p.translation, dtype=np.float64)
    moved = np.zeros((p.n_frames, 3))
    moved[:, 0] = (t[:, 0] - t[k, 0]) / s0
    moved[:, 1] = -(t[:, 1] - t[k, 1]) / s0
    angles = np.full((p.n_frames, 3), np.nan)
    ok = np.isfinite(p.rotation).all(axis=1)
    angles[ok] = euler_degrees(relative_rotation(p.rotation[ok], p.rotation[k]))
    log_scale = np.log(p.scale / s0)[:, None]
    filled = fill_missing(np.column_stack([moved, angles, log_scale]), p.success, p.time)
    scale = np.repeat(np.exp(filled[:, 6:7]), 3, axis=1)
    return filled[:, :3], quaternions(rotation_matrix_degrees(filled[:, 3:6])), scale


def texture_image(target: Target, *, size: int = TEXTURE_SIZE) -> tuple[bytes, np.ndarray]:
    """The face region of the target photo as a JPEG, and the vertices' texture coordinates.

    Parameters
    ----------
    target : Target
    size : int
        Longest side of the texture, pixels; each side is the crop's rounded up to a
        power of two, at most this.

    Returns
    -------
    jpeg : bytes
    uv : (V, 2) ndarray of float32
        In [0, 1], origin at the top-left corner (glTF's convention).
    """
    from PIL import Image

    h, w = target.image.shape[:2]
    uv = np.asarray(target.uv, dtype=np.float64)
    low, high = uv.min(axis=0), uv.max(axis=0)
    margin = 0.1 * (high - low).max()
    x0, y0 = (int(max(0, np.floor(c - margin))) for c in low)
    x1, y1 = int(min(w, np.ceil(high[0] + margin))), int(min(h, np.ceil(high[1] + margin)))
    crop = Image.fromarray(np.ascontiguousarray(face_image(target)[y0:y1, x0:x1]))
    # Power-of-two sides (rounded up, at most ``size``): mipmaps everywhere, and the
    # validator has nothing to say. The coordinates are relative, so stretching is free.
    sides = (_power_of_two(crop.size[0], size), _power_of_two(crop.size[1], size))
    crop = crop.resize(sides, Image.Resampling.LANCZOS)
    buffer = io.BytesIO()
    crop.save(buffer, format="JPEG", quality=90)
    coords = (uv - [x0, y0]) / [x1 - x0, y1 - y0]
    return buffer.getvalue(), np.clip(coords, 0.0, 1.0).astype(np.float32)


#: Side of the mouth's atlas in the file, pixels (square: a power of two).
MOUTH_TEXTURE_SIZE = 512


def mouth_image(tone: float = 1.0) -> bytes:
    """The mouth's atlas (:func:`facemime.render.mouth.mouth_atlas`) as a PNG, toned."""
    from PIL import Image

    atlas = np.clip(np.rint(mouth_atlas() * tone), 0, 255).astype(np.uint8)
    side = MOUTH_TEXTURE_SIZE
    buffer = io.BytesIO()
    Image.fromarray(atlas).resize((side, side), Image.Resampling.LANCZOS).save(buffer, format="PNG")
    return buffer.getvalue()


def mouth_primitive(base: np.ndarray, units: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray, np.ndarray]:
    """The mouth's inside on a neutral mask, and its morph targets.

    Parameters
    ----------
    base : (V, 3) ndarray
        The neutral mask (it also sizes the mouth).
    units : (K, V, 3) ndarray
        The morph targets' displacements of the mask.

    Returns
    -------
    vertices : (M, 3) ndarray
    triangles : (T, 3) ndarray of int64
    uv : (M, 2) ndarray
        Atlas coordinates in [0, 1], glTF's (top-left origin).
    displacements : (K, M, 3) ndarray
        Exact: the mouth is affine in the mask.
    """
    mouth = mouth_interior(base, base)
    moved = np.stack([mouth_interior(base + d, base).vertices - mouth.vertices for d in units]
                     ) if len(units) else np.zeros((0, *mouth.vertices.shape))
    return mouth.vertices, mouth.triangles, mouth.uv, moved


#: The gaze's morph targets, after the action units' where the performance has a gaze.
GAZE_TARGETS = ("gaze yaw left", "gaze pitch left", "gaze yaw right", "gaze pitch right")


def gaze_targets(base: np.ndarray) -> np.ndarray:
    """(4, V, 3) the gaze's morph targets: each eyeball quad (``data/candide_vertices.toml``) moved
    across (to the subject's left) and up by the largest iris shift
    (:data:`facemime.render.gaze.MAX_SHIFT` of the eye's width), as CANDIDE-3's own
    FAP23-26 move it: at weight 1 the iris is at its furthest."""
    from ..render.eyes import load_eyes
    from ..render.gaze import MAX_SHIFT

    out = np.zeros((4, *np.shape(base)))
    for e, eye in enumerate(load_eyes()):
        width = float(np.linalg.norm(base[eye.outer] - base[eye.inner]))
        quad = list(eye.eyeball)
        out[2 * e, quad, 0] = MAX_SHIFT * width
        out[2 * e + 1, quad, 1] = MAX_SHIFT * width
    return out


def gaze_weights(performance: Performance, base: np.ndarray) -> np.ndarray:
    """(n, 4) weights of :data:`GAZE_TARGETS`: the iris's shift at the driver's gaze
    relative to its rest (:func:`facemime.performance.series.relative_gaze`), over the largest."""
    from ..fitting.gaze import iris_offset
    from ..performance.series import relative_gaze
    from ..render.gaze import MAX_SHIFT

    gaze = relative_gaze(performance)
    if gaze is None:
        raise ValueError("the performance has no gaze")
    moved = iris_offset(gaze, 1.0)  # (n, 2, 3), in eye widths
    shift = moved[..., :2] / MAX_SHIFT  # x across, y up, in the largest shifts
    return np.clip(shift, -1.0, 1.0).reshape(len(moved), 4)


def typical_scales(model: CandideModel, unit_ids: tuple[str, ...] | list[str]) -> np.ndarray:
    """(K,) each action unit's typical largest coefficient, CANDIDE's units: weight 1 of
    its morph targets.

    A unit of ``data/pose_units.toml`` takes the larger magnitude of its bounds there
    (measured on the 15 shared clips: their 0.5th to 99.5th percentiles widened by half
    the range each side, so real faces stay inside). Another AUV unit takes 1, the
    unit's full displacement as CANDIDE-3 defines it (the file's AUV bounds are 0.3 to
    1.6). Another FAP unit (its direction in model units: a coefficient is model units
    of the moved vertex) takes the median of that file's FAP units with the same MPEG-4
    FAPU tag (``MNS``, ``MW``, ``ENS``, ``ES``, ``IRISD``: units measured against the same
    facial distance move alike), or of all its FAP units where none shares the tag.
    """
    from ..fitting.pose import load_unit_set

    listed = load_unit_set()
    bound = dict(zip(listed.ids, np.maximum(np.abs(listed.lower), np.abs(listed.upper)),
                     strict=True))
    fapu = dict(zip(model.action_unit_ids, model.action_unit_fapu, strict=True))
    listed_faps = [u for u in listed.ids if u.startswith("FAP")]

    def typical(unit: str) -> float:
        if unit in bound:
            return float(bound[unit])
        if not unit.startswith("FAP"):
            return 1.0
        alike = [bound[u] for u in listed_faps if fapu.get(u) == fapu.get(unit)]
        return float(np.median(alike or [bound[u] for u in listed_faps]))

    return np.array([typical(u) for u in unit_ids], dtype=np.float64)


def unit_scales(model: CandideModel, unit_ids: tuple[str, ...] | list[str],
                weights: np.ndarray) -> np.ndarray:
    """(K,) morph-target scales ``c_k``: the typical largest coefficient
    (:func:`typical_scales`), or the largest magnitude the animation keys where that is
    more (a clip beyond the typical range, or ``--relative`` weights), so that every
    keyed weight of :func:`split_weights` is at most 1.

    Parameters
    ----------
    model : CandideModel
    unit_ids : sequence of str, length K
    weights : (n, K) array_like
        The coefficients the animation keys (finite), CANDIDE's units.
    """
    weights = np.asarray(weights, dtype=np.float64).reshape(-1, len(unit_ids))
    largest = np.abs(weights).max(axis=0, initial=0.0)
    return np.maximum(typical_scales(model, unit_ids), largest)


def split_weights(weights: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """(n, 2K) the non-negative weights of the split morph targets.

    Column ``2k`` is ``max(w_k, 0) / c_k`` (target ``+``, holding ``c_k A_k``) and column
    ``2k + 1`` is ``max(-w_k, 0) / c_k`` (target ``-``, holding ``-c_k A_k``), so that
    ``sum_j split_j D_j = sum_k w_k A_k`` exactly, and each weight is in ``[0, |w_k| /
    c_k]``.

    Parameters
    ----------
    weights : (n, K) array_like
        Signed coefficients.
    scales : (K,) array_like
        Positive.
    """
    w = np.asarray(weights, dtype=np.float64) / np.asarray(scales, dtype=np.float64)
    return np.stack([np.maximum(w, 0.0), np.maximum(-w, 0.0)], axis=-1).reshape(len(w), -1)


def merge_weights(split: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """(n, K) the signed coefficients back from :func:`split_weights`'s (n, 2K)."""
    pairs = np.asarray(split, dtype=np.float64).reshape(len(split), -1, 2)
    return (pairs[..., 0] - pairs[..., 1]) * np.asarray(scales, dtype=np.float64)


def split_names(ids: Sequence[str], names: Sequence[str] | None = None) -> list[str]:
    """The split targets' names, two an id: ``"AUV2+ Lip stretcher (AU20)"`` and
    ``"AUV2- Lip stretcher (AU20)"``; ``"gaze yaw left+"``, ``"gaze yaw left-"`` where
    there is no name."""
    names = [""] * len(ids) if names is None else names
    return [f"{uid}{sign} {name}".strip()
            for uid, name in zip(ids, names, strict=True) for sign in "+-"]


def frame_range(performance: Performance) -> dict:
    """The source's frame rate and the first and last frame numbers of the animation.

    Frame ``f`` is at ``f / fps`` seconds: Blender's glTF importer keys a time ``t`` at
    frame ``t * fps`` of the scene's frame rate, so with the scene at ``fps`` the keys
    land on these frames. The rate is the source's (``source.fps``), else the median of
    the frame times' steps, else 25.

    Returns
    -------
    dict
        ``fps`` (float), ``frame_start`` and ``frame_end`` (int), ``frames`` (the keys).
    """
    t = np.asarray(performance.time, dtype=np.float64)
    fps = performance.source.get("fps")
    if not fps or not np.isfinite(fps) or fps <= 0:
        steps = np.diff(t)
        fps = 1.0 / float(np.median(steps)) if steps.size else 25.0
    return {"fps": float(fps), "frame_start": int(np.rint(t[0] * fps)),
            "frame_end": int(np.rint(t[-1] * fps)), "frames": int(t.size)}


def _power_of_two(side: int, largest: int) -> int:
    """The smallest power of two at least ``side`` (no detail lost), at most ``largest``."""
    return int(min(2 ** int(np.ceil(np.log2(max(side, 1)))), 2 ** int(np.log2(largest))))


@dataclass(frozen=True)
class GltfScene:
    """A built glTF document: its JSON object, binary buffer and texture.

    Attributes
    ----------
    document : dict
        The glTF JSON (buffer 0 without a ``uri``).
    blob : bytes
        Buffer 0, padded to 4 bytes.
    texture : bytes or None
        The JPEG texture (also inside ``blob`` as buffer view ``texture_view``).
    texture_view : int or None
        Index of the buffer view holding the texture.
    """

    document: dict
    blob: bytes
    texture: bytes | None
    texture_view: int | None


class _Packer:
    """Buffer views and accessors over one growing binary buffer."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.length = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        view = {"buffer": 0, "byteOffset": self.length, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.chunks.append(data)
        pad = -len(data) % 4
        self.chunks.append(b"\0" * pad)
        self.length += len(data) + pad
        self.views.append(view)
        return len(self.views) - 1

    def accessor(self, array: np.ndarray, kind: str, *, target: int | None = None,
                 bounds: bool = False, name: str | None = None) -> int:
        component = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint16): _USHORT,
                     np.dtype(np.uint32): _UINT}[array.dtype]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[kind]
        flat = np.ascontiguousarray(array).reshape(-1, width)
        accessor = {"bufferView": self.view(flat.tobytes(), target), "componentType": component,
                    "count": int(flat.shape[0]), "type": kind}
        if bounds:
            accessor["min"] = [_number(x) for x in flat.min(axis=0)]
            accessor["max"] = [_number(x) for x in flat.max(axis=0)]
        if name:
            accessor["name"] = name
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def blob(self) -> bytes:
        return b"".join(self.chunks)


def _number(x: np.generic) -> float | int:
    """A JSON number that reads back as exactly the same float32 (or integer)."""
    if np.issubdtype(type(x), np.integer):
        return int(x)
    return float(np.float32(x))


def _times(performance: Performance) -> np.ndarray:
    t = np.asarray(performance.time, dtype=np.float32)
    if t.size == 0:
        raise InputError("the performance has no frames: nothing to export")
    if not np.isfinite(t).all() or (t.size > 1 and not (np.diff(t) > 0).all()):
        raise InputError("the performance's frame times are not strictly increasing: "
                         "cannot make an animation of them")
    return t


def build_gltf(performance: Performance, model: CandideModel, *, target: Target | None = None,
               head_motion: bool = False, relative: bool = False,
               contacts: bool = True) -> GltfScene:
    """The glTF document of a performance, on a target's face or the bare mask.

    Parameters
    ----------
    performance : Performance
        Its action units become morph targets and weights; each must be in ``model``.
    model : CandideModel
    target : Target, optional
        Shape units and texture; without one, the mean CANDIDE-3 shape, untextured.
    head_motion : bool, default False
        Also animate the node's rotation, translation and scale (:func:`head_track`).
    relative : bool, default False
        Weights relative to the driver's neutral frame (see :func:`weight_track`). With a
        target, the target's face as ``animate`` draws it
        (:func:`facemime.retarget.animate.target_actions`): its photo's own rest units,
        the driver's relative to its neutral, and the contacts (lids closing by the
        driver's fraction, lips touching, corners lifting in proportion); the units the
        contacts move are morph targets too.
    contacts : bool, default True
        With a target and ``relative``: the contact corrections (as
        :class:`~facemime.retarget.animate.AnimationOptions` ``contacts``).

    Returns
    -------
    GltfScene

    Raises
    ------
    UsageError
        If the performance lists action units the model does not have.
    InputError
        If its frame times are not strictly increasing.
    """
    try:
        units = [model.action_unit_index(u) for u in performance.action_unit_ids]
    except KeyError as exc:
        raise UsageError(f"the performance's action units do not fit this model: "
                         f"{exc.args[0]}") from None
    times = _times(performance)
    sigma = target.shape_units if target is not None else np.zeros(model.n_shape_units)
    base = model.deform(sigma=sigma)
    triangles = model.oriented_triangles()
    retargeted = target is not None and relative
    if target is not None and relative:
        from ..retarget.animate import target_actions

        ids, signed = target_actions(performance, model, target, contacts=contacts)
        units = [model.action_unit_index(u) for u in ids]
        labels = [model.action_unit_names[k] for k in units]
    else:
        ids, signed = performance.action_unit_ids, weight_track(performance, relative=relative)
        labels = list(performance.action_unit_names)
    # The buffer's views and accessors are made in this order: the face, its morph
    # targets, the mouth, the animation, and the photo last.
    plan = _morph_plan(performance, model, list(ids), labels, signed, base)
    pack = _Packer()
    face, texture = _face_primitive(pack, base, triangles, target)
    morphs = _face_morphs(pack, plan, base, triangles)
    mouth = _mouth_primitive(pack, base, plan, target)
    if morphs:
        face["targets"], mouth["targets"] = morphs, mouth.pop("moved")
    else:
        mouth.pop("moved")
    doc = _document(performance, target, [face, mouth], plan, mouth.pop("image"),
                    textured=texture is not None)
    animation = _animation(pack, performance, times, plan.keyed if morphs else None,
                           head_motion=head_motion)
    if animation is not None:
        doc["animations"] = [animation]
    texture_view = None
    if texture is not None:
        texture_view = pack.view(texture)  # the last view: a .gltf cuts it off the buffer
        doc["images"][1]["bufferView"] = texture_view
    blob = pack.blob()
    doc["bufferViews"] = pack.views
    doc["accessors"] = pack.accessors
    doc["buffers"] = [{"byteLength": len(blob)}]
    doc["asset"]["extras"] = {
        "source": {k: portable_source(performance.source).get(k)
                   for k in ("path", "frames", "fps")},
        "units": "CANDIDE-3 model units; the mask is about 2 units tall",
        "head_motion": bool(head_motion),
        "weights": ("the target's, as animate draws them" + (" (no contacts)" if not contacts
                                                               else "")) if retargeted
        else "relative to the neutral frame" if relative else "as fitted",
    }
    return GltfScene(document=doc, blob=blob, texture=texture, texture_view=texture_view)


def _face_primitive(pack: _Packer, base: np.ndarray, triangles: np.ndarray,
                    target: Target | None) -> tuple[dict, bytes | None]:
    """The face's primitive (positions, normals, the photo's coordinates, the lips two
    -sided) and the photo's JPEG bytes (None untextured)."""
    attributes = {
        "POSITION": pack.accessor(base.astype(np.float32), "VEC3", target=_ARRAY_BUFFER,
                                  bounds=True),
        "NORMAL": pack.accessor(vertex_normals(base, triangles), "VEC3",
                                target=_ARRAY_BUFFER),
    }
    texture = None
    if target is not None:
        texture, uv = texture_image(target)
        attributes["TEXCOORD_0"] = pack.accessor(uv, "VEC2", target=_ARRAY_BUFFER)
    index_type = np.uint16 if len(base) < 65536 else np.uint32
    # The lips two-sided (their backs after the mask's own triangles): a corner that
    # folds over must not open a window onto the background.
    drawn = np.concatenate([triangles, lip_backs(triangles)])
    indices = pack.accessor(drawn.astype(index_type), "SCALAR", target=_ELEMENT_ARRAY_BUFFER)
    return {"attributes": attributes, "indices": indices, "material": 0, "mode": 4}, texture


@dataclass(frozen=True)
class _MorphPlan:
    """The split morph targets of a performance, before they are packed.

    Attributes
    ----------
    names : list of str, length 2J
        ``"<id>+ <name>"``, ``"<id>- <name>"`` a unit (then the gaze's, ``"gaze yaw left+"``..).
    displacements : (2J, V, 3) ndarray
        Of the mask, model units: ``+c A`` and ``-c A`` a unit.
    keyed : (n, 2J) ndarray
        The weights at each frame, in [0, 1].
    reach : (2J,) ndarray
        Each target's typical weight (the 90th percentile of its positive weights on
        fitted frames; NaN where it is never positive), for :func:`normal_deltas`.
    records : list of dict, length 2J
        ``unit``, ``sign`` (+1 or -1) and ``scale`` of each target, for the file's extras.
    n_units : int
        K: the first 2K targets are the action units', the rest the gaze's.
    gaze : bool
    """

    names: list[str]
    displacements: np.ndarray
    keyed: np.ndarray
    reach: np.ndarray
    records: list[dict]
    n_units: int
    gaze: bool


def _morph_plan(performance: Performance, model: CandideModel, ids: list[str],
                labels: list[str], signed: np.ndarray, base: np.ndarray) -> _MorphPlan:
    """Two targets an action unit (``ids``, keyed ``signed`` (n, J)), scaled by
    :func:`unit_scales`, and two a gaze target."""
    units = [model.action_unit_index(u) for u in ids]
    scales = unit_scales(model, ids, np.where(np.isfinite(signed), signed, 0.0))
    moves = model.action_units[units]
    gaze = performance.gaze is not None
    if gaze:  # four more signed targets, each eyeball's quad across and up; scale 1
        signed = np.concatenate([signed, gaze_weights(performance, base)], axis=1)
        scales = np.concatenate([scales, np.ones(len(GAZE_TARGETS))])
        moves = np.concatenate([moves, gaze_targets(base)])
        labels += [""] * len(GAZE_TARGETS)
        ids += list(GAZE_TARGETS)
    keyed = split_weights(signed, scales)
    scaled = moves * scales[:, None, None]
    displacements = np.stack([scaled, -scaled], axis=1).reshape(-1, *np.shape(base))
    used = performance.success[:, None] & (keyed > 0)  # a target never used: NaN, the fallback
    reach = np.array([np.percentile(w[u], 90) if u.any() else np.nan
                      for w, u in zip(keyed.T, used.T, strict=True)])
    records = [{"unit": uid, "sign": sign, "scale": float(c)}
               for uid, c in zip(ids, scales, strict=True) for sign in (1, -1)]
    return _MorphPlan(names=split_names(ids, labels), displacements=displacements, keyed=keyed,
                      reach=reach, records=records, n_units=len(units), gaze=gaze)


def _face_morphs(pack: _Packer, plan: _MorphPlan, base: np.ndarray,
                 triangles: np.ndarray) -> list[dict]:
    """The face's morph targets: positions and normal deltas (none for the gaze's)."""
    k = 2 * plan.n_units
    turns = np.zeros(plan.displacements.shape, np.float32)
    turns[:k] = normal_deltas(base, plan.displacements[:k], triangles, reach=plan.reach[:k])
    names = [f"{r['unit']}{'+' if r['sign'] > 0 else '-'}" for r in plan.records]
    return [{"POSITION": pack.accessor(d.astype(np.float32), "VEC3", target=_ARRAY_BUFFER,
                                       bounds=True, name=name),
             "NORMAL": pack.accessor(turn, "VEC3", target=_ARRAY_BUFFER)}
            for name, d, turn in zip(names, plan.displacements, turns, strict=True)]


def _mouth_primitive(pack: _Packer, base: np.ndarray, plan: _MorphPlan,
                     target: Target | None) -> dict:
    """The mouth's primitive; its morph targets under ``moved`` (the same as the face's,
    the gaze's still) and its atlas's buffer view under ``image``."""
    k = 2 * plan.n_units
    m_vertices, m_triangles, m_uv, m_moved = mouth_primitive(base, plan.displacements[:k])
    # the mouth does not move with the eyes
    m_moved = np.concatenate([m_moved, np.zeros((len(plan.names) - k, *m_vertices.shape))])
    attributes = {
        "POSITION": pack.accessor(m_vertices.astype(np.float32), "VEC3",
                                  target=_ARRAY_BUFFER, bounds=True),
        "NORMAL": pack.accessor(vertex_normals(m_vertices, m_triangles), "VEC3",
                                target=_ARRAY_BUFFER),
        "TEXCOORD_0": pack.accessor(m_uv.astype(np.float32), "VEC2", target=_ARRAY_BUFFER),
    }
    indices = pack.accessor(m_triangles.astype(np.uint16), "SCALAR",
                            target=_ELEMENT_ARRAY_BUFFER)
    moved = [{"POSITION": pack.accessor(d.astype(np.float32), "VEC3", target=_ARRAY_BUFFER,
                                        bounds=True)} for d in m_moved]
    tone = photo_tone(target.image, target.uv) if target is not None else 1.0
    return {"attributes": attributes, "indices": indices, "material": 1, "mode": 4,
            "moved": moved, "image": pack.view(mouth_image(tone))}


def _document(performance: Performance, target: Target | None, primitives: list[dict],
              plan: _MorphPlan, mouth_view: int, *, textured: bool) -> dict:
    """The glTF document around the mesh: scene, node, materials, images, samplers."""
    morphed = "targets" in primitives[0]
    material: dict = {"name": "face", "pbrMetallicRoughness": {
        "metallicFactor": 0.0, "roughnessFactor": 0.85}}
    doc: dict = {
        "asset": {"version": "2.0", "generator": _generator()},
        "scene": 0,
        # Blender's importer makes a scene's extras the scene's custom properties.
        "scenes": [{"name": "facemime", "nodes": [0],
                    "extras": {"facemime": frame_range(performance)}}],
        "nodes": [{"name": "face", "mesh": 0}],
        "meshes": [{
            "name": "CANDIDE-3" if target is None else f"CANDIDE-3 on {target.name}",
            "primitives": primitives,
            **({"weights": [0.0] * len(primitives[0]["targets"])} if morphed else {}),
            "extras": {"targetNames": plan.names,
                       "facemime": {"action_units": [r["unit"] for r in
                                                     plan.records[:2 * plan.n_units:2]],
                                    **({"gaze": list(GAZE_TARGETS)} if plan.gaze else {}),
                                    "morph_targets": plan.records}},
        }],
        "materials": [material, {"name": "mouth", "pbrMetallicRoughness": {
            "metallicFactor": 0.0, "roughnessFactor": 0.6,
            "baseColorTexture": {"index": 0}}}],
        # The mouth's atlas is image and texture 0; the photo, where there is one, 1.
        "images": [{"mimeType": "image/png", "name": "mouth", "bufferView": mouth_view}],
        "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}],
        "textures": [{"sampler": 0, "source": 0}],
    }
    if textured and target is not None:
        doc["images"].append({"mimeType": "image/jpeg", "name": target.name})
        doc["textures"].append({"sampler": 0, "source": 1})
        material["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 1}
    else:
        material["pbrMetallicRoughness"]["baseColorFactor"] = list(MASK_COLOUR)
    return doc


def _animation(pack: _Packer, performance: Performance, times: np.ndarray,
               keyed: np.ndarray | None, *, head_motion: bool) -> dict | None:
    """The animation: the morph weights ``keyed`` (None: no morph targets), and the
    head's motion with ``head_motion``; None where there is nothing to animate."""
    samplers: list[dict] = []
    channels: list[dict] = []
    time_accessor = pack.accessor(times, "SCALAR", bounds=True, name="time")

    def channel(values: np.ndarray, kind: str, path: str) -> None:
        samplers.append({"input": time_accessor, "interpolation": "LINEAR",
                         "output": pack.accessor(values.astype(np.float32), kind)})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": 0, "path": path}})

    if keyed is not None:
        channel(keyed, "SCALAR", "weights")
    if head_motion:
        translation, rotation, scale = head_track(performance)
        channel(translation, "VEC3", "translation")
        rotation32 = rotation.astype(np.float32)
        channel(rotation32 / np.linalg.norm(rotation32, axis=1, keepdims=True), "VEC4",
                "rotation")
        channel(scale, "VEC3", "scale")
    if not channels:
        return None
    return {"name": "performance", "samplers": samplers, "channels": channels}


def _generator() -> str:
    from .. import __version__

    return f"facemime {__version__}"


def to_pygltf(scene: GltfScene):
    """The scene as a :class:`pygltflib.GLTF2` with its binary blob set."""
    import pygltflib

    gltf = pygltflib.GLTF2.from_json(json.dumps(scene.document, allow_nan=False))
    gltf.set_binary_blob(scene.blob)
    return gltf


def glb_bytes(scene: GltfScene) -> bytes:
    """The binary glTF (``.glb``) of a scene, as pygltflib packs it."""
    return b"".join(to_pygltf(scene).save_to_bytes())


def write_gltf(path: str | os.PathLike[str], performance: Performance, model: CandideModel, *,
               target: Target | None = None, head_motion: bool = False,
               relative: bool = False, contacts: bool = True) -> list[Path]:
    """Export a performance as ``.glb`` or as ``.gltf`` with its buffer and texture beside it.

    ``NAME.gltf`` is written with ``NAME.bin`` (the buffer) and, with a target,
    ``NAME.jpg`` (the texture), referenced by relative URIs. Every file is written to a
    temporary name first; none appears under its own name unless all were written.

    Parameters
    ----------
    path : path-like
        ``.glb`` or ``.gltf``.
    performance, model, target, head_motion, relative, contacts
        See :func:`build_gltf`.

    Returns
    -------
    list of Path
        The files written, the glTF first.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".glb", ".gltf"):
        raise UsageError(f"a glTF output must end in .glb or .gltf, got {str(path)!r}")
    scene = build_gltf(performance, model, target=target, head_motion=head_motion,
                       relative=relative, contacts=contacts)
    if suffix == ".glb":
        files = {path: glb_bytes(scene)}
    else:
        files = _separate_files(path, scene)
    pending = [PendingFile(p) for p in files]
    try:
        for file, data in zip(pending, files.values(), strict=True):
            with full_disk_is_an_error(file.path):
                Path(file.tmp).write_bytes(data)
        for file in reversed(pending):  # the .gltf last: it names the others
            file.commit()
    finally:
        for file in pending:
            file.discard()
    return list(files)


def _separate_files(path: Path, scene: GltfScene) -> dict[Path, bytes]:
    """``NAME.gltf``, ``NAME.bin`` and ``NAME.jpg``: the texture as a file of its own."""
    doc = json.loads(json.dumps(scene.document))
    blob = scene.blob
    files: dict[Path, bytes] = {}
    bin_path, image_path = path.with_suffix(".bin"), path.with_suffix(".jpg")
    if scene.texture_view is not None:
        # The texture is the last buffer view: cut it off the buffer, point at the file.
        view = doc["bufferViews"].pop(scene.texture_view)
        assert scene.texture_view == len(doc["bufferViews"]), "texture must be the last view"
        blob = blob[:view["byteOffset"]]
        image = doc["images"][1]
        del image["bufferView"], image["mimeType"]
        image["uri"] = image_path.name
    doc["buffers"] = [{"byteLength": len(blob), "uri": bin_path.name}]
    import pygltflib

    files[path] = pygltflib.GLTF2.from_json(json.dumps(doc)).gltf_to_json(indent=1).encode()
    files[bin_path] = blob
    if scene.texture_view is not None and scene.texture is not None:
        files[image_path] = scene.texture
    return files
