"""Rigs for the tests, authored here procedurally: a user's character in miniature.

:func:`arkit_head` is a skinned head (a UV sphere on a three-joint skeleton) with 52
ARKit-named morph targets, teeth with two more (``jawOpen`` and one no channel drives),
a material with an extension and an animation of its own, so that a test can check
that exporting onto it changes nothing but adds one animation. :func:`vrm_head` is the
same head as a VRM 1.0 avatar: its targets named as VRoid names them, bound to VRM's
preset expressions, and a humanoid whose head bone is the head joint.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from facemime.channels import ARKIT_NAMES

#: VRoid-style target names of the VRM head, and the preset each is bound to.
VRM_TARGETS = {"Fcl_MTH_A": "aa", "Fcl_MTH_I": "ih", "Fcl_MTH_U": "ou", "Fcl_MTH_E": "ee",
               "Fcl_MTH_O": "oh", "Fcl_EYE_Close": "blink", "Fcl_EYE_Close_L": "blinkLeft",
               "Fcl_EYE_Close_R": "blinkRight", "Fcl_ALL_Joy": "happy",
               "Fcl_ALL_Angry": "angry", "Fcl_ALL_Sorrow": "sad", "Fcl_ALL_Fun": "relaxed",
               "Fcl_ALL_Surprised": "surprised", "Fcl_EYE_LookUp": "lookUp",
               "Fcl_EYE_LookDown": "lookDown", "Fcl_EYE_LookLeft": "lookLeft",
               "Fcl_EYE_LookRight": "lookRight"}


def _sphere(rows: int = 12, cols: int = 16, radius: float = 0.1):
    """(V, 3) positions, (V, 3) normals and (T, 3) triangles of a UV sphere, y up."""
    theta = np.linspace(0, np.pi, rows + 1)
    phi = np.linspace(0, 2 * np.pi, cols, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    normals = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], -1)
    normals = normals.reshape(-1, 3)
    tris = []
    for r in range(rows):
        for c in range(cols):
            a, b = r * cols + c, r * cols + (c + 1) % cols
            d, e = a + cols, b + cols
            if r > 0:
                tris.append((a, d, b))
            if r < rows - 1:
                tris.append((b, d, e))
    return normals * radius, normals, np.array(tris, dtype=np.uint16)


def _targets(positions: np.ndarray, normals: np.ndarray, count: int, seed: int) -> np.ndarray:
    """(count, V, 3) displacements: each a bump on a front patch of its own."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(count, 3)) * [0.6, 0.6, 0.2] + [0, 0, 1]
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    bumps = np.exp(-np.sum((normals[None] - centres[:, None]) ** 2, -1) / 0.08)
    return (0.02 * bumps[..., None] * normals[None]).astype(np.float32)


class _Builder:
    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, kind: str, component: int, *, bounds: bool = False,
            target: int | None = None) -> int:
        data = np.ascontiguousarray(array)
        self.blob += b"\0" * (-len(self.blob) % 4)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": data.nbytes}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.blob += data.tobytes()
        count = data.shape[0] if data.ndim > 1 else data.size
        accessor = {"bufferView": len(self.views) - 1, "componentType": component,
                    "count": int(count), "type": kind}
        if bounds:
            flat = data.reshape(count, -1)
            accessor["min"] = flat.min(axis=0).astype(float).tolist()
            accessor["max"] = flat.max(axis=0).astype(float).tolist()
        self.accessors.append(accessor)
        return len(self.accessors) - 1


def _primitive(b: _Builder, positions, normals, tris, targets, material: int,
               skinned: bool) -> dict:
    attributes = {"POSITION": b.add(positions.astype(np.float32), "VEC3", 5126, bounds=True,
                                    target=34962),
                  "NORMAL": b.add(normals.astype(np.float32), "VEC3", 5126, target=34962)}
    if skinned:
        joints = np.zeros((len(positions), 4), np.uint8)
        joints[:, 0] = 2  # the head joint
        weights = np.zeros((len(positions), 4), np.float32)
        weights[:, 0] = 1
        attributes["JOINTS_0"] = b.add(joints, "VEC4", 5121, target=34962)
        attributes["WEIGHTS_0"] = b.add(weights, "VEC4", 5126, target=34962)
    morphs = [{"POSITION": b.add(t, "VEC3", 5126, bounds=True, target=34962)}
              for t in targets]
    return {"attributes": attributes, "indices": b.add(tris.reshape(-1), "SCALAR", 5123,
                                                       target=34963),
            "material": material, "targets": morphs}


def _document(target_names: list[str], vrm: bool) -> tuple[dict, bytes]:
    b = _Builder()
    positions, normals, tris = _sphere()
    positions = positions + [0, 1.6, 0]  # bound to the head joint, where it stands at rest
    head = _primitive(b, positions, normals, tris,
                      _targets(positions, normals, len(target_names), 1), 0, skinned=True)
    small, small_n, small_t = _sphere(4, 8, 0.02)
    teeth = _primitive(b, small + [0, -0.04, 0.08], small_n, small_t,
                       _targets(small, small_n, 2, 2), 1, skinned=False)
    inverse = np.tile(np.eye(4, dtype=np.float32), (3, 1, 1))
    inverse[1, 3, 1] = -1.5  # neck at y = 1.5 (column-major: translation in row 3)
    inverse[2, 3, 1] = -1.6  # head at y = 1.6
    ibm = b.add(inverse.reshape(3, 16), "MAT4", 5126)
    times = b.add(np.array([0.0, 1.0, 2.0], np.float32), "SCALAR", 5126, bounds=True)
    turn = np.array([[0, 0, 0, 1], [0, 0.0998, 0, 0.995], [0, 0, 0, 1]], np.float32)
    idle = b.add(turn, "VEC4", 5126)
    face_names = target_names
    doc = {
        "asset": {"version": "2.0", "generator": "facemime tests (rigs.py)"},
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0,
        "scenes": [{"nodes": [0, 3, 4]}],
        "nodes": [
            {"name": "Root", "children": [1]},
            {"name": "Neck", "translation": [0, 1.5, 0], "children": [2]},
            {"name": "Head", "translation": [0, 0.1, 0], "rotation": [0, 0, 0.0499792, 0.9987503]},
            {"name": "Face", "mesh": 0, "skin": 0},
            {"name": "Teeth", "mesh": 1, "translation": [0, 1.6, 0]},
        ],
        "skins": [{"joints": [0, 1, 2], "inverseBindMatrices": ibm, "skeleton": 0}],
        "meshes": [{"name": "Face", "primitives": [head],
                    "weights": [0.0] * len(face_names),
                    "extras": {"targetNames": face_names}},
                   {"name": "Teeth", "primitives": [teeth], "weights": [0.0, 0.0],
                    "extras": {"targetNames": ["jawOpen", "customBite"]}}],
        "materials": [{"name": "Skin", "pbrMetallicRoughness": {
                          "baseColorFactor": [0.9, 0.7, 0.6, 1.0]},
                       "extensions": {"KHR_materials_unlit": {}}},
                      {"name": "Enamel", "pbrMetallicRoughness": {
                          "baseColorFactor": [1, 1, 0.95, 1.0]}}],
        "animations": [{"name": "idle", "samplers": [{"input": times, "output": idle}],
                        "channels": [{"sampler": 0, "target": {"node": 1,
                                                               "path": "rotation"}}]}],
        "bufferViews": b.views,
        "accessors": b.accessors,
        "buffers": [{"byteLength": len(b.blob)}],
    }
    if vrm:
        doc["extensionsUsed"].append("VRMC_vrm")
        doc["extensions"] = {"VRMC_vrm": {
            "specVersion": "1.0",
            "meta": {"name": "facemime test head", "authors": ["facemime tests"],
                     "licenseUrl": "https://vrm.dev/licenses/1.0/"},
            "humanoid": {"humanBones": {"hips": {"node": 0}, "neck": {"node": 1},
                                        "head": {"node": 2}}},
            "expressions": {"preset": {
                preset: {"morphTargetBinds": [{"node": 3, "index": i, "weight": 1.0}]}
                for i, preset in enumerate(VRM_TARGETS.values())}},
        }}
    return doc, bytes(b.blob)


def write_glb(path: Path, doc: dict, blob: bytes) -> Path:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    body = (struct.pack("<II", len(text), 0x4E4F534A) + text
            + struct.pack("<II", len(blob), 0x004E4942) + blob)
    path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
    return path


def arkit_head(path: Path, names: list[str] | None = None) -> Path:
    """Write the ARKit head (``names``: its 52 target names, default ARKit's own)."""
    doc, blob = _document(list(names or ARKIT_NAMES), vrm=False)
    return write_glb(path, doc, blob)


def vrm_head(path: Path) -> Path:
    """Write the VRM 1.0 head."""
    doc, blob = _document(list(VRM_TARGETS), vrm=True)
    return write_glb(path, doc, blob)
