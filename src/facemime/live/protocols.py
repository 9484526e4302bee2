"""The packets of the protocols avatar apps listen to, one frame at a time.

Pure functions from a frame's channels and head to bytes:

:func:`vmc_bundle`
    The VMC protocol (OSC, as VSeeFace, VNyan, Warudo, VMagicMirror and Virtual Motion
    Capture read it): ``/VMC/Ext/OK`` (int 1: loaded), ``/VMC/Ext/T`` (float32 seconds),
    ``/VMC/Ext/Bone/Pos`` for ``Head`` (position 0, 0, 0 and the rotation as a
    quaternion, float32, in Unity's axes: x right, y up, z forward, left-handed), one
    ``/VMC/Ext/Blend/Val`` (string, float32) a channel, then ``/VMC/Ext/Blend/Apply``, in
    one OSC bundle.
:func:`livelink_packet`
    Unreal's Live Link Face UDP packet, version 6, big-endian: the version byte, the
    device id and subject name (each a 32-bit length and its UTF-8 bytes), the frame
    time (frame number, sub-frame as float32, frame-rate numerator and denominator), the
    count 61 and 61 float32: ARKit's 52 in Apple's order, then head yaw, pitch, roll and
    each eye's yaw, pitch, roll, radians.
:func:`ifm_packet`
    iFacialMocap's text: ``name-value|`` a channel (ARKit's names with ``_L``/``_R`` for
    the side, values 0-100), then ``=head#rx,ry,rz,x,y,z|rightEye#rx,ry,rz|
    leftEye#rx,ry,rz|`` in degrees (rx pitch, ry yaw, rz roll).
"""

from __future__ import annotations

import functools
import math
import struct

import numpy as np

from ..channels import ARKIT_NAMES

__all__ = ["vmc_bundle", "livelink_packet", "ifm_packet", "ifm_name", "unity_quaternion",
           "LIVELINK_VERSION"]

LIVELINK_VERSION = 6


def unity_quaternion(rotation_deg: np.ndarray) -> np.ndarray:
    """(4,) ``x, y, z, w`` of the head's rotation in Unity's axes.

    facemime's model axes (x to the subject's left, y up, z towards the camera, the way
    the face looks: right-handed) are glTF's; Unity's are left-handed with x to the
    character's right, so a glTF quaternion ``(x, y, z, w)`` is ``(x, -y, -z, w)`` there
    (x mirrored). The glTF quaternion is that of ``R = Rz(roll) Ry(yaw) Rx(pitch)``
    (:func:`facemime.model.candide.rotation_matrix`), the product ``qz qy qx`` of the
    three half-angle quaternions, ``w`` non-negative.
    """
    yaw, pitch, roll = np.radians(np.asarray(rotation_deg, dtype=np.float64)) / 2.0
    cx, sx = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    cz, sz = math.cos(roll), math.sin(roll)
    # qz qy = (cz cy, -sz sy, cz sy, sz cy) as (w, x, y, z); then times qx = (cx, sx, 0, 0)
    w, x, y, z = cz * cy, -sz * sy, cz * sy, sz * cy
    q = np.array([w * sx + x * cx, y * cx + z * sx, z * cx - y * sx, w * cx - x * sx])
    if q[3] < 0:
        q = -q
    return np.array([q[0], -q[1], -q[2], q[3]])


def _osc_string(text: str) -> bytes:
    data = text.encode("utf-8") + b"\0"
    return data + b"\0" * (-len(data) % 4)


def _osc_message(address: str, types: str, *values) -> bytes:
    body = b""
    for kind, value in zip(types, values, strict=True):
        if kind == "s":
            body += _osc_string(value)
        elif kind == "f":
            body += struct.pack(">f", float(value))
        elif kind == "i":
            body += struct.pack(">i", int(value))
    return _osc_string(address) + _osc_string("," + types) + body


@functools.lru_cache(maxsize=256)
def _blend_head(name: str) -> bytes:
    """A ``/VMC/Ext/Blend/Val`` bundle element less its float: the element's size, the
    address, the type tags and the name."""
    message = _osc_string("/VMC/Ext/Blend/Val") + _osc_string(",sf") + _osc_string(name)
    return struct.pack(">i", len(message) + 4) + message


def _element(message: bytes) -> bytes:
    return struct.pack(">i", len(message)) + message


#: The bundle's header (time tag 1: immediately), its ``/VMC/Ext/OK`` and its closing
#: ``/VMC/Ext/Blend/Apply``, the same in every frame.
_BUNDLE_HEAD = (_osc_string("#bundle") + struct.pack(">Q", 1)
                + _element(_osc_message("/VMC/Ext/OK", "i", 1)))
_BUNDLE_TAIL = _element(_osc_message("/VMC/Ext/Blend/Apply", ""))


def vmc_bundle(names: tuple[str, ...], values: np.ndarray, rotation_deg: np.ndarray,
               time: float) -> bytes:
    """One OSC bundle of a frame in the VMC protocol (see the module's documentation).

    Parameters
    ----------
    names : tuple of str
        The channels' names as the receiver knows them (ARKit's, or VRM's presets).
    values : (C,) array_like
        Their weights, 0 to 1.
    rotation_deg : (3,) array_like
        The head's ``[yaw, pitch, roll]``, degrees.
    time : float
        Seconds.
    """
    values = np.asarray(values, dtype=np.float64)
    if len(values) != len(names):
        raise ValueError(f"{len(names)} names and {len(values)} values")
    q = unity_quaternion(rotation_deg)
    floats = struct.pack(f">{len(values)}f", *values.tolist())
    parts = [_BUNDLE_HEAD, _element(_osc_message("/VMC/Ext/T", "f", time)),
             _element(_osc_message("/VMC/Ext/Bone/Pos", "sfffffff", "Head", 0.0, 0.0, 0.0, *q))]
    parts += [_blend_head(n) + floats[4 * i:4 * i + 4] for i, n in enumerate(names)]
    parts.append(_BUNDLE_TAIL)
    return b"".join(parts)


def _wire_string(text: str) -> bytes:
    data = text.encode("utf-8")
    return struct.pack(">I", len(data)) + data


def livelink_packet(values: np.ndarray, *, frame: int, subframe: float, fps: int,
                    subject: str = "facemime", device: str = "facemime") -> bytes:
    """One Live Link Face packet (version 6; see the module's documentation).

    Parameters
    ----------
    values : (61,) array_like
        ARKit's 52 in Apple's order, then the head's and the eyes' angles, radians.
    frame : int
        The frame number at ``fps``.
    subframe : float
        The fraction of a frame.
    fps : int
        Frames a second (the numerator; the denominator is 1).
    """
    values = np.asarray(values, dtype=">f4")
    if values.shape != (61,):
        raise ValueError(f"a Live Link Face packet has 61 values, got {values.shape}")
    return (struct.pack(">B", LIVELINK_VERSION) + _wire_string(device) + _wire_string(subject)
            + struct.pack(">IfII", int(frame), float(subframe), int(fps), 1)
            + struct.pack(">B", 61) + values.tobytes())


_DIRECTIONS = {"jawLeft", "jawRight", "mouthLeft", "mouthRight"}


def ifm_name(name: str) -> str:
    """An ARKit name as iFacialMocap writes it: ``eyeBlinkLeft`` -> ``eyeBlink_L`` (the
    jaw's and the mouth's left and right are directions and keep their names)."""
    if name in _DIRECTIONS:
        return name
    if name.endswith("Left"):
        return name[:-4] + "_L"
    if name.endswith("Right"):
        return name[:-5] + "_R"
    return name


_IFM_NAMES = tuple(ifm_name(n) for n in ARKIT_NAMES)


def ifm_packet(values: np.ndarray, rotation_deg: np.ndarray, gaze_deg: np.ndarray) -> bytes:
    """One iFacialMocap frame (see the module's documentation).

    Parameters
    ----------
    values : (52,) array_like
        ARKit's channels, 0 to 1.
    rotation_deg : (3,) array_like
        The head's ``[yaw, pitch, roll]``, degrees.
    gaze_deg : (2, 2) array_like
        Each eye's ``(yaw, pitch)`` relative to the head, eye 0 the subject's left.
    """
    weights = np.clip(np.rint(np.asarray(values, dtype=np.float64) * 100), 0, 100).astype(int)
    yaw, pitch, roll = (float(a) for a in rotation_deg)
    g = np.asarray(gaze_deg, dtype=np.float64)
    parts = [f"{n}-{w}" for n, w in zip(_IFM_NAMES, weights.tolist(), strict=True)]
    text = "|".join(parts) + (f"|=head#{pitch:.4f},{yaw:.4f},{roll:.4f},0,0,0"
                              f"|rightEye#{g[1, 1]:.4f},{g[1, 0]:.4f},0"
                              f"|leftEye#{g[0, 1]:.4f},{g[0, 0]:.4f},0|")
    return text.encode("ascii")
