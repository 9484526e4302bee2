"""Where a live session's frames go: UDP to avatar apps, and a recording.

Each output takes a :class:`~facemime.live.fitter.LiveFrame` at a time. The UDP senders
never stop the loop: a destination that cannot be reached (no route, refused, no such
host) is a warning, once, and the frames keep going (the app may start later).
:class:`Recorder` keeps every frame and writes them as a ``PERF.json`` that every other
command takes.
"""

from __future__ import annotations

import logging
import socket
from dataclasses import dataclass

import numpy as np

from ..channels import ARKIT_NAMES, Channels, vrm_expressions
from ..errors import UsageError
from .fitter import LiveFrame
from .protocols import ifm_packet, livelink_packet, vmc_bundle

__all__ = ["parse_address", "UdpOutput", "VmcOutput", "LiveLinkOutput", "IfmOutput",
           "Recorder", "DEFAULT_PORTS", "vmc_names"]

log = logging.getLogger(__name__)

#: Each protocol's usual port.
DEFAULT_PORTS = {"vmc": 39539, "livelink": 11111, "ifm": 49983}

#: VRM 1.0's presets as VMC receivers (VRM 0.x's clip names) know them.
_VMC_VRM = {"aa": "A", "ih": "I", "ou": "U", "ee": "E", "oh": "O", "blink": "Blink",
            "blinkLeft": "Blink_L", "blinkRight": "Blink_R", "happy": "Joy",
            "angry": "Angry", "sad": "Sorrow", "relaxed": "Fun", "surprised": "Surprised",
            "lookUp": "LookUp", "lookDown": "LookDown", "lookLeft": "LookLeft",
            "lookRight": "LookRight"}


def vmc_names(kind: str) -> tuple[str, ...]:
    """The names VMC receives: ARKit's (``arkit``, "Perfect Sync") or VRM's (``vrm``)."""
    from ..channels import VRM_PRESETS

    if kind == "arkit":
        return ARKIT_NAMES
    if kind == "vrm":
        return tuple(_VMC_VRM[p] for p in VRM_PRESETS)
    raise UsageError(f"--vmc-names is arkit or vrm, got {kind!r}")


def parse_address(text: str, protocol: str) -> tuple[str, int]:
    """``HOST:PORT``, ``HOST`` or ``:PORT`` (default 127.0.0.1 and the protocol's port).

    Raises
    ------
    UsageError
        For a port that is not 1-65535.
    """
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "")
    host = host.strip("[]") or "127.0.0.1"
    try:
        number = int(port) if port else DEFAULT_PORTS[protocol]
    except ValueError:
        raise UsageError(f"--{protocol} {text!r}: the port must be a number") from None
    if not 1 <= number <= 65535:
        raise UsageError(f"--{protocol} {text!r}: the port must be 1-65535")
    return host, number


class UdpOutput:
    """Sends each frame's packet to ``address`` over UDP; failures warn once."""

    protocol = "udp"

    def __init__(self, address: tuple[str, int]) -> None:
        self.address = address
        family = socket.AF_INET6 if ":" in address[0] else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sent = 0
        self.failed = 0
        self._warned = False

    def packet(self, frame: LiveFrame) -> bytes:  # pragma: no cover - each protocol's
        raise NotImplementedError

    def send(self, frame: LiveFrame) -> None:
        try:
            self.sock.sendto(self.packet(frame), self.address)
            self.sent += 1
        except OSError as exc:
            self.failed += 1
            if not self._warned:
                self._warned = True
                log.warning("%s to %s:%d: %s (going on)", self.protocol, *self.address, exc)

    def close(self) -> None:
        self.sock.close()


class VmcOutput(UdpOutput):
    """The VMC protocol: ARKit's names or VRM's presets (``names``: ``arkit``/``vrm``)."""

    protocol = "VMC"

    def __init__(self, address: tuple[str, int], names: str = "arkit") -> None:
        super().__init__(address)
        self.kind = names
        self.names = vmc_names(names)

    def packet(self, frame: LiveFrame) -> bytes:
        values = frame.channels
        if self.kind == "vrm":
            arkit = Channels(ARKIT_NAMES, values[None], np.array([frame.time]),
                             np.ones(1, bool), ("fit",) * 52)
            values = vrm_expressions(arkit).values[0]
        return vmc_bundle(self.names, values, frame.rotation, frame.time)


class LiveLinkOutput(UdpOutput):
    """Unreal's Live Link Face packets at ``fps``."""

    protocol = "Live Link"

    def __init__(self, address: tuple[str, int], fps: float) -> None:
        super().__init__(address)
        self.fps = max(1, int(round(fps)))

    def packet(self, frame: LiveFrame) -> bytes:
        exact = frame.time * self.fps
        angles = np.radians(np.concatenate([frame.rotation, frame.gaze[0], [0.0],
                                            frame.gaze[1], [0.0]]))
        return livelink_packet(np.concatenate([frame.channels, angles]),
                               frame=int(exact), subframe=exact - int(exact), fps=self.fps)


class IfmOutput(UdpOutput):
    """iFacialMocap's text protocol."""

    protocol = "iFacialMocap"

    def packet(self, frame: LiveFrame) -> bytes:
        return ifm_packet(frame.channels, frame.rotation, frame.gaze)


@dataclass
class _Rows:
    time: list
    found: list
    rotation: list
    translation: list
    scale: list
    depth: list
    actions: list
    residual: list
    eye: list
    confidence: list
    gaze: list
    scores: list


class Recorder:
    """Keeps every frame of a session, for :meth:`performance` (about 1 KB a frame)."""

    def __init__(self) -> None:
        self.rows = _Rows(*([] for _ in range(12)))

    def send(self, frame: LiveFrame) -> None:
        r = self.rows
        found = frame.found
        r.time.append(frame.time)
        r.found.append(found)
        nan = np.nan
        r.rotation.append(frame.rotation if found else np.full(3, nan))
        r.translation.append(frame.translation if found else np.full(2, nan))
        r.scale.append(frame.scale if found else nan)
        r.depth.append(frame.depth_mm if found else nan)
        r.actions.append(frame.actions if found else np.full(len(frame.actions), nan))
        r.residual.append(frame.residual if found else nan)
        r.eye.append(frame.eye_distance if found else nan)
        r.confidence.append(frame.confidence if found else 0.0)
        r.gaze.append(frame.gaze if found else np.full((2, 2), nan))
        r.scores.append(frame.scores)

    def __len__(self) -> int:
        return len(self.rows.time)

    def close(self) -> None:
        pass

    def performance(self, fitter, source: dict, blendshape_names: tuple[str, ...]):
        """The session as a :class:`~facemime.performance.Performance` (pose method).

        MediaPipe's scores are kept where every frame with a face has them (not where
        :class:`~facemime.tracking.lite.LiteTracker` tracked it).
        """
        import dataclasses

        from ..fitting.confidence import LOW_CONFIDENCE
        from ..fitting.pose_method import MM_PER_UNIT
        from ..fitting.result import FrameFits, to_performance
        from ..performance import Camera, SmoothingReport

        r = self.rows
        if not r.time:
            raise UsageError("no frame was recorded")
        c = fitter.calibration
        success = np.array(r.found, bool)
        fits = FrameFits(
            method="pose", shape_units=c.shape_units, shape_units_fitted=(),
            action_unit_ids=c.unit_ids, time=np.array(r.time), success=success,
            scale=np.array(r.scale), rotation=np.array(r.rotation),
            translation=np.array(r.translation), actions=np.array(r.actions),
            residual=np.array(r.residual), eye_distance=np.array(r.eye),
            confidence=np.array(r.confidence), depth_mm=np.array(r.depth),
            smoothing=SmoothingReport(mode="causal"),
            camera=Camera(model="weak perspective", focal_px=fitter.focal,
                          mm_per_model_unit=MM_PER_UNIT),
            low_confidence_threshold=LOW_CONFIDENCE)
        first = int(np.flatnonzero(success)[0]) if success.any() else 0
        p = to_performance(fits, fitter.model, neutral_frame=first, neutral_frames=(),
                           neutral_frame_chosen=f"from:{c.label}", source=source,
                           neutral_actions=c.reference)
        scores = np.array(r.scores)
        if not np.isfinite(scores[success]).all():  # tracked without MediaPipe's scores
            blendshape_names = ()
        order = [ARKIT_NAMES.index(n) if n in ARKIT_NAMES else None for n in blendshape_names]
        table = np.column_stack([scores[:, k] if k is not None else np.full(len(scores), 0.0)
                                 for k in order]) if blendshape_names else None
        return dataclasses.replace(p, gaze=np.array(r.gaze), blendshapes=table,
                                   blendshape_names=tuple(blendshape_names) if table is not None
                                   else ())
