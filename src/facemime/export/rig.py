"""Driving the user's own character: ARKit channels onto a rig's morph targets.

``facemime export PERF.json --rig avatar.glb -o animated.glb`` reads the user's glTF
(``.glb``, ``.gltf`` or ``.vrm``), finds its morph targets by ARKit name, or by VRM 1.0
expression where it has none, and writes the file back with one animation more, first
among its animations: the weights of those targets at the driver's timestamps (and the
head's rotation with ``head_motion``). Nothing else in the file changes: meshes,
materials, skins, other animations and extensions are written back as they were read,
and the new data is appended to the binary chunk; the scene's ``extras`` gain
``facemime``, the source's frame rate and range, for Blender (``docs/blender.md``).

Names are matched loosely (:func:`canonical_name`): case, separators and the common
prefixes of exporters (``blendShape1.``, ``Face:``, ``BS_``, ``ARKit_``) do not count,
and ``_L``/``_R`` read as ``Left``/``Right``. A map file (``--map``, TOML: ``rig name =
"arkitName"``) names the rest.

Targets are found in each mesh's ``extras.targetNames`` (what Blender, three.js and most
exporters write), or its first primitive's. A VRM 1.0 file's presets
(``VRMC_vrm.expressions.preset``) bind morph targets to expressions: each bound target's
weight is the sum of its presets' weights times the bind's weight
(:func:`~facemime.channels.vrm_expressions`), clipped to [0, 1]. The head is the VRM
humanoid's ``head`` bone, else the node named ``head`` (any case, with a prefix), and
turns by the driver's rotation relative to its neutral frame, in the character's axes
(glTF: +Y up, +Z the way the character faces).
"""

from __future__ import annotations

import base64
import json
import os
import re
import struct
import urllib.parse
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..channels import ARKIT_NAMES, arkit_channels, vrm_expressions
from ..data import parse_data
from ..errors import InputError, UsageError
from ..io import atomic_output
from ..performance import Performance

__all__ = ["RIG_SUFFIXES", "Rig", "RigBinding", "read_rig", "canonical_name", "bind_rig",
           "read_target_map", "animate_rig", "write_rig", "rig_bytes", "target_names"]

#: What ``--rig`` reads, and what ``-o`` may be with it.
RIG_SUFFIXES = (".glb", ".gltf", ".vrm")
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = 0x46546C67, 0x4E4F534A, 0x004E4942
_FLOAT = 5126  # glTF componentType FLOAT
#: Name prefixes exporters put before a target's own name (after canonical lower-casing).
_PREFIXES = ("blendshape", "arkit", "shapekey", "morph", "bs")


@dataclass
class Rig:
    """A glTF document and its binary chunk, as read.

    Attributes
    ----------
    document : dict
        The JSON, every key as the file had it.
    blob : bytearray
        The binary chunk (buffer 0), new data appended by :func:`animate_rig`.
    path : Path
    """

    document: dict
    blob: bytearray
    path: Path

    @property
    def is_vrm(self) -> bool:
        return "VRMC_vrm" in self.document.get("extensions", {})


def _read_glb(data: bytes, where: str) -> tuple[dict, bytearray]:
    if len(data) < 20:
        raise InputError(f"{where} is too short for a GLB file")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != _GLB_MAGIC or version != 2:
        raise InputError(f"{where} is not a glTF 2.0 binary (GLB) file")
    offset, document, blob = 12, None, bytearray()
    while offset + 8 <= min(length, len(data)):
        size, kind = struct.unpack_from("<II", data, offset)
        chunk = data[offset + 8: offset + 8 + size]
        if kind == _JSON_CHUNK:
            document = json.loads(chunk.decode("utf-8"))
        elif kind == _BIN_CHUNK:
            blob = bytearray(chunk)
        offset += 8 + size
    if not isinstance(document, dict):
        raise InputError(f"{where} has no JSON chunk")
    return document, blob


def _uri_bytes(uri: str, folder: Path, where: str) -> bytes:
    if uri.startswith("data:"):
        return base64.b64decode(uri.split(",", 1)[1])
    path = folder / urllib.parse.unquote(uri)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"{where}: cannot read {uri!r} beside it: {exc}") from exc


def _embedded(document: dict, folder: Path, where: str) -> tuple[dict, bytearray]:
    """A ``.gltf`` as one buffer: its buffers and image files joined into one blob."""
    blob = bytearray()
    starts = []
    for buffer in document.get("buffers", []):
        starts.append(len(blob))
        blob += _uri_bytes(buffer.get("uri", ""), folder, where)
        blob += b"\0" * (-len(blob) % 4)
    for view in document.get("bufferViews", []):
        view["byteOffset"] = view.get("byteOffset", 0) + starts[view.get("buffer", 0)]
        view["buffer"] = 0
    for image in document.get("images", []):
        if "uri" in image:
            data = _uri_bytes(image.pop("uri"), folder, where)
            document.setdefault("bufferViews", []).append(
                {"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
            image["bufferView"] = len(document["bufferViews"]) - 1
            image.setdefault("mimeType", "image/png" if data[:4] == b"\x89PNG"
                             else "image/jpeg")
            blob += data + b"\0" * (-len(data) % 4)
    document["buffers"] = [{"byteLength": len(blob)}] if blob else []
    return document, blob


def read_rig(path: str | os.PathLike[str]) -> Rig:
    """Read a ``.glb``, ``.vrm`` or ``.gltf`` (external buffers and images embedded).

    Raises
    ------
    InputError
        If the file is missing, of another kind, or not glTF 2.0.
    """
    path = Path(path)
    where = repr(str(path))
    if path.suffix.lower() not in RIG_SUFFIXES:
        raise InputError(f"{where}: a rig is {', '.join(RIG_SUFFIXES)}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read rig {where}: {exc}") from exc
    try:
        if path.suffix.lower() == ".gltf":
            document, blob = _embedded(json.loads(data.decode("utf-8")), path.parent, where)
        else:
            document, blob = _read_glb(data, where)
    except (UnicodeDecodeError, json.JSONDecodeError, ValueError, struct.error) as exc:
        raise InputError(f"{where} is not a valid glTF file: {exc}") from exc
    if not str(document.get("asset", {}).get("version", "")).startswith("2"):
        raise InputError(f"{where} is not glTF 2.0")
    return Rig(document=document, blob=blob, path=path)


def canonical_name(name: str) -> str:
    """A target name reduced for matching: ``blendShape1.Eye_Blink_L`` -> ``eyeblinkleft``.

    The part after the last ``.``, ``:``, ``|`` or ``/``; a final ``_L``/``_R`` (or
    ``.l``, ``-R``, ..) as ``left``/``right``; lower case without separators; then
    without a known exporter prefix (``blendshape``, ``arkit``, ``bs``, ..) or a code
    such as Character Creator's ``A01`` where what is left is an ARKit name.
    """
    text = re.split(r"[.:|/]", name)[-1] if re.search(r"[.:|/].", name) else name
    text = re.sub(r"[_\-. ]([LlRr])$", lambda m: "left" if m.group(1) in "Ll" else "right",
                  text)
    text = re.sub(r"[^0-9a-z]", "", text.lower())
    if text in _ARKIT_CANONICAL:
        return text
    for prefix in (*_PREFIXES, *re.findall(r"^[a-z]{0,2}[0-9]+", text)):
        if text.startswith(prefix) and text[len(prefix):] in _ARKIT_CANONICAL:
            return text[len(prefix):]
    return text


_ARKIT_CANONICAL = {n.lower(): n for n in ARKIT_NAMES}


def read_target_map(path: str | os.PathLike[str]) -> dict[str, str]:
    """A ``--map`` file: TOML ``"rig target name" = "arkitName"`` lines.

    Raises
    ------
    InputError
        If it cannot be read, is not TOML, or names something not an ARKit channel.
    """
    path = Path(path)
    try:
        data = parse_data(path.read_text("utf-8"), str(path))
    except OSError as exc:
        raise InputError(f"cannot read map {str(path)!r}: {exc}") from exc
    except Exception as exc:  # DataError: not TOML
        raise InputError(str(exc)) from exc
    out = {}
    for key, value in data.items():
        if not isinstance(value, str) or value not in ARKIT_NAMES:
            raise InputError(f"{str(path)!r}: {key!r} = {value!r} is not an ARKit channel "
                             f"name (as {ARKIT_NAMES[0]!r})")
        out[key] = value
    return out


@dataclass(frozen=True)
class RigBinding:
    """Which weights of which nodes the channels drive.

    Attributes
    ----------
    nodes : dict
        Node index to a list, one entry per morph target of its mesh: the ARKit channel
        (or ``vrm:PRESET`` bind list) driving it, or None.
    by : str
        ``arkit`` or ``vrm``.
    matched : tuple of str
        The ARKit channels (or VRM presets) found on the rig.
    vrm_binds : dict
        ``vrm`` only: (node, target index) to ``[(preset, weight), ...]``.
    """

    nodes: Mapping[int, list[str | None]]
    by: str
    matched: tuple[str, ...]
    vrm_binds: Mapping[tuple[int, int], list[tuple[str, float]]]


def target_names(mesh: dict) -> list[str]:
    """A mesh's morph target names (``extras.targetNames``), '' where unnamed."""
    names = mesh.get("extras", {}).get("targetNames")
    if not names and mesh.get("primitives"):
        names = mesh["primitives"][0].get("extras", {}).get("targetNames")
    count = len(mesh["primitives"][0].get("targets", [])) if mesh.get("primitives") else 0
    names = list(names or [])[:count]
    return names + [""] * (count - len(names))


#: A VRM avatar is driven by ARKit name where it has this many of the 52 ("perfect
#: sync" avatars have all of them), else through its preset expressions.
PERFECT_SYNC = 26


def bind_rig(rig: Rig, target_map: Mapping[str, str] | None = None) -> RigBinding:
    """Find the rig's targets by ARKit name (then ``target_map``), or its VRM presets.

    A VRM 1.0 file that binds presets is driven through them unless it names at least
    :data:`PERFECT_SYNC` of ARKit's channels.

    Raises
    ------
    UsageError
        If no morph target matches an ARKit channel and the file binds no VRM preset:
        the message lists some of the targets it has.
    """
    doc = rig.document
    meshes = doc.get("meshes", [])
    target_map = dict(target_map or {})
    nodes: dict[int, list[str | None]] = {}
    seen: list[str] = []
    found: set[str] = set()
    for n, node in enumerate(doc.get("nodes", [])):
        if "mesh" not in node:
            continue
        names = target_names(meshes[node["mesh"]])
        seen += names
        channels = [target_map.get(t) or _ARKIT_CANONICAL.get(canonical_name(t))
                    for t in names]
        if any(channels):
            nodes[n] = channels
            found |= {c for c in channels if c}
    binds = _vrm_binds(doc)
    if nodes and (not binds or len(found) >= PERFECT_SYNC):
        return RigBinding(nodes, "arkit", tuple(c for c in ARKIT_NAMES if c in found), {})
    if binds:
        by_node: dict[int, list[str | None]] = {}
        for (node, index), _ in binds.items():
            mesh = meshes[doc["nodes"][node]["mesh"]]
            slots = by_node.setdefault(node, [None] * len(target_names(mesh)))
            if index < len(slots):
                slots[index] = "vrm"
        presets = sorted({p for b in binds.values() for p, _ in b})
        return RigBinding(by_node, "vrm", tuple(presets), binds)
    shown = ", ".join(repr(s) for s in seen[:8] if s) or "none"
    raise UsageError(f"{str(rig.path)!r}: no morph target is named as an ARKit channel "
                     f"(its targets: {shown}) and it binds no VRM 1.0 expression; name "
                     "them in a --map file (\"rig name\" = \"jawOpen\")")


def _vrm_binds(doc: dict) -> dict[tuple[int, int], list[tuple[str, float]]]:
    presets = (doc.get("extensions", {}).get("VRMC_vrm", {}).get("expressions", {})
               .get("preset", {}))
    binds: dict[tuple[int, int], list[tuple[str, float]]] = {}
    for name, expression in presets.items():
        for bind in expression.get("morphTargetBinds", []):
            node, index = int(bind["node"]), int(bind["index"])
            if 0 <= node < len(doc.get("nodes", [])) and "mesh" in doc["nodes"][node]:
                binds.setdefault((node, index), []).append((name, float(bind.get("weight", 1))))
    return binds


def _head_node(doc: dict) -> int | None:
    bones = doc.get("extensions", {}).get("VRMC_vrm", {}).get("humanoid", {}).get(
        "humanBones", {})
    if "head" in bones:
        return int(bones["head"]["node"])
    named = [(i, n.get("name", "")) for i, n in enumerate(doc.get("nodes", []))]
    for test in (lambda s: s.lower() == "head",
                 lambda s: re.search(r"(^|[^a-z])head$", s.lower()) is not None):
        hits = [i for i, name in named if test(name)]
        if hits:
            return hits[0]
    return None


def _quaternion_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _parent_rotation(doc: dict, node: int) -> np.ndarray:
    """(3, 3) the world rotation of ``node``'s parent at rest (scale ignored)."""
    parents = {c: p for p, n in enumerate(doc.get("nodes", [])) for c in n.get("children", [])}
    rotation = np.eye(3)
    current = parents.get(node)
    while current is not None:
        q = np.array(doc["nodes"][current].get("rotation", [0, 0, 0, 1]), dtype=np.float64)
        rotation = _quaternion_matrix(q) @ rotation
        current = parents.get(current)
    return rotation


def _head_rotations(performance: Performance, doc: dict, node: int) -> np.ndarray:
    """(n, 4) the head node's local rotation each frame: its rest turned by the driver's
    rotation relative to its neutral frame, in the character's axes."""
    from ..model.candide import rotation_matrix
    from ..performance.series import fill_missing

    p = performance
    ok = p.success & np.isfinite(p.rotation).all(axis=1)
    angles = fill_missing(np.asarray(p.rotation, dtype=np.float64), ok, p.time) if ok.any() \
        else np.zeros((p.n_frames, 3))
    ref = p.neutral_frame if 0 <= p.neutral_frame < p.n_frames and ok[p.neutral_frame] \
        else int(np.flatnonzero(ok)[0]) if ok.any() else 0
    r = rotation_matrix(*np.radians(angles).T)  # (n, 3, 3) model axes = character axes
    delta = r @ r[ref].T
    parent = _parent_rotation(doc, node)
    rest = _quaternion_matrix(np.array(doc["nodes"][node].get("rotation", [0, 0, 0, 1]),
                                       dtype=np.float64))
    local = parent.T @ delta @ parent @ rest
    from .gltf import quaternions

    return quaternions(local)


def _weights(binding: RigBinding, names: tuple[str, ...], values: np.ndarray, node: int,
             count: int) -> np.ndarray:
    """(n, count) the weights of one node's targets each frame, from ``values`` (n, C),
    the filled channels ``names`` (ARKit's, or VRM's presets)."""
    out = np.zeros((len(values), count))
    for index, channel in enumerate(binding.nodes[node]):
        if channel is None:
            continue
        if binding.by == "arkit":
            out[:, index] = values[:, names.index(channel)]
            continue
        for preset, weight in binding.vrm_binds.get((node, index), []):
            if preset in names:
                out[:, index] += weight * values[:, names.index(preset)]
    return np.clip(out, 0.0, 1.0)


class _Appender:
    """Appends accessors to a rig's binary chunk."""

    def __init__(self, rig: Rig) -> None:
        self.doc, self.blob = rig.document, rig.blob
        if not self.doc.get("buffers"):
            self.doc["buffers"] = [{"byteLength": 0}]

    def accessor(self, array: np.ndarray, kind: str, *, bounds: bool = False) -> int:
        """Append ``array`` (float32) as an accessor of ``kind`` (``SCALAR``: one value a
        float; ``VEC4``: rows of four); its index."""
        data = np.ascontiguousarray(array, dtype="<f4")
        self.blob += b"\0" * (-len(self.blob) % 4)
        views = self.doc.setdefault("bufferViews", [])
        views.append({"buffer": 0, "byteOffset": len(self.blob), "byteLength": data.nbytes})
        self.blob += data.tobytes()
        count = data.size if kind == "SCALAR" else data.shape[0]
        accessor: dict[str, Any] = {"bufferView": len(views) - 1, "componentType": _FLOAT,
                                    "count": int(count), "type": kind}
        if bounds:
            accessor["min"] = [float(data.min())]
            accessor["max"] = [float(data.max())]
        accessors = self.doc.setdefault("accessors", [])
        accessors.append(accessor)
        self.doc["buffers"][0]["byteLength"] = len(self.blob)
        return len(accessors) - 1


def _key_times(performance: Performance) -> np.ndarray:
    time = np.asarray(performance.time, dtype=np.float64)
    time = time - time[0]
    if len(time) > 1 and not (np.diff(time.astype(np.float32)) > 0).all():
        raise UsageError("the performance's timestamps do not increase frame to frame")
    return time


def animate_rig(rig: Rig, performance: Performance, *, source: str = "fit",
                target_map: Mapping[str, str] | None = None, head_motion: bool = False,
                name: str = "facemime") -> RigBinding:
    """Add to ``rig`` (in place) an animation of its targets from ``performance``.

    Parameters
    ----------
    rig : Rig
    performance : Performance
    source : {'fit', 'mediapipe', 'blend'}
        Where the ARKit channels come from (:func:`~facemime.channels.arkit_channels`).
    target_map : mapping, optional
        Rig target name to ARKit channel, for names :func:`canonical_name` does not match.
    head_motion : bool, default False
        Also turn the head node (see the module's documentation).
    name : str
        The new animation's name.

    Returns
    -------
    RigBinding
        What was found and driven.

    Raises
    ------
    UsageError
        If nothing on the rig can be driven, or ``head_motion`` finds no head.
    """
    binding = bind_rig(rig, target_map)
    doc = rig.document
    head = _head_node(doc) if head_motion else None
    if head_motion and head is None:
        raise UsageError(f"{str(rig.path)!r} has no head node (a VRM humanoid head, or a "
                         "node named 'head'): leave out --head-motion")
    channels = arkit_channels(performance, source)
    if binding.by == "vrm":
        channels = vrm_expressions(channels)
    values = channels.filled()
    pack = _Appender(rig)
    times = pack.accessor(_key_times(performance), "SCALAR", bounds=True)
    samplers, targets = [], []
    for node in sorted(binding.nodes):
        mesh = doc["meshes"][doc["nodes"][node]["mesh"]]
        count = len(target_names(mesh))
        weights = _weights(binding, channels.names, values, node, count)
        samplers.append({"input": times, "output": pack.accessor(weights.reshape(-1), "SCALAR"),
                         "interpolation": "LINEAR"})
        targets.append({"node": node, "path": "weights"})
    if head is not None:
        rotations = _head_rotations(performance, doc, head)
        samplers.append({"input": times, "output": pack.accessor(rotations, "VEC4"),
                         "interpolation": "LINEAR"})
        targets.append({"node": head, "path": "rotation"})
    channel_list = [{"sampler": k, "target": t} for k, t in enumerate(targets)]
    # First: the animation players and Blender's importer play (Blender makes the first
    # one each object has its active action and stashes the others).
    doc.setdefault("animations", []).insert(
        0, {"name": name, "samplers": samplers, "channels": channel_list})
    _mark_frames(doc, performance)
    return binding


def _mark_frames(doc: dict, performance: Performance) -> None:
    """The source's frame rate and range in the scene's ``extras.facemime``, where
    docs/blender.md's import reads them (the scene's other extras kept)."""
    from .gltf import frame_range

    scenes = doc.get("scenes") or []
    index = doc.get("scene", 0)
    if not 0 <= index < len(scenes):
        return
    extras = scenes[index].setdefault("extras", {})
    if isinstance(extras, dict):
        extras["facemime"] = frame_range(performance)


def rig_bytes(rig: Rig) -> bytes:
    """The rig as a GLB file's bytes."""
    text = json.dumps(rig.document, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * (-len(text) % 4)
    blob = bytes(rig.blob) + b"\0" * (-len(rig.blob) % 4)
    chunks = struct.pack("<II", len(text), _JSON_CHUNK) + text
    if blob:
        chunks += struct.pack("<II", len(blob), _BIN_CHUNK) + blob
    return struct.pack("<III", _GLB_MAGIC, 2, 12 + len(chunks)) + chunks


def write_rig(rig: Rig, path: str | os.PathLike[str]) -> Path:
    """Write the rig as GLB (``.glb`` or ``.vrm``), atomically."""
    path = Path(path)
    if path.suffix.lower() not in (".glb", ".vrm"):
        raise UsageError(f"a rig is written as .glb or .vrm, got {str(path)!r}")
    data = rig_bytes(rig)
    with atomic_output(path) as tmp:
        Path(tmp).write_bytes(data)
    return path
