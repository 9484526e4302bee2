"""The live preview: a page on 127.0.0.1 fed over a WebSocket (``live --preview``).

:class:`PreviewServer` serves ``preview.html`` and its bundled ``preview.js``, the face to
animate (``face.glb``: the calibrated mask, or the user's rig) and ``/ws``, a WebSocket
(RFC 6455, server to page only) on which it sends, for each frame it has time for, a
JSON message (the channels, the face's morph weights by target name, the fitted mesh in
the camera's pixels) and the camera frame as JPEG. Frames are encoded and sent on a
thread of its own from a one-frame slot: the preview never slows the packets to the avatar
apps, and a slow page only sees fewer frames.
"""

from __future__ import annotations

import base64
import hashlib
import http.server
import io
import json
import logging
import socket
import struct
import threading
from importlib import resources
from pathlib import Path

import numpy as np

from ..channels import ARKIT_NAMES
from ..errors import UsageError
from .fitter import LiveFrame

__all__ = ["PreviewServer", "PreviewFace", "websocket_accept", "websocket_frame",
           "PREVIEW_WIDTH"]

log = logging.getLogger(__name__)

#: The camera frame is sent at most this wide (pixels).
PREVIEW_WIDTH = 480
_GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


def websocket_accept(key: str) -> str:
    """The ``Sec-WebSocket-Accept`` answer to a ``Sec-WebSocket-Key`` (RFC 6455, 4.2.2)."""
    return base64.b64encode(hashlib.sha1((key + _GUID).encode()).digest()).decode()


def websocket_frame(payload: bytes, *, text: bool) -> bytes:
    """One unmasked, final WebSocket frame (server to client): text or binary."""
    head = bytes([0x80 | (0x1 if text else 0x2)])
    n = len(payload)
    if n < 126:
        head += bytes([n])
    elif n < 1 << 16:
        head += bytes([126]) + struct.pack(">H", n)
    else:
        head += bytes([127]) + struct.pack(">Q", n)
    return head + payload


class _Handler(http.server.BaseHTTPRequestHandler):
    server: _Server

    def log_message(self, format: str, *args) -> None:
        log.debug("preview %s - %s", self.address_string(), format % args)

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        if path == "/ws":
            self._websocket()
            return
        body = self.server.files.get(path)
        if body is None:
            self.send_error(404)
            return
        kind = {"html": "text/html; charset=utf-8", "js": "text/javascript",
                "glb": "model/gltf-binary"}[path.rsplit(".", 1)[-1] if "." in path else "html"]
        self.send_response(200)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _websocket(self) -> None:
        key = self.headers.get("Sec-WebSocket-Key")
        if not key or "websocket" not in self.headers.get("Upgrade", "").lower():
            self.send_error(400, "a WebSocket handshake is expected here")
            return
        self.send_response(101, "Switching Protocols")
        self.send_header("Upgrade", "websocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", websocket_accept(key))
        self.end_headers()
        self.wfile.flush()
        client = self.connection
        try:
            client.sendall(websocket_frame(self.server.init, text=True))
        except OSError:
            return
        self.server.add(client)
        try:  # read until the page goes: a close frame, or the connection ends
            while client.recv(4096):
                pass
        except OSError:
            pass
        finally:
            self.server.remove(client)
        self.close_connection = True


class _Server(http.server.ThreadingHTTPServer):
    daemon_threads = True
    files: dict[str, bytes]
    init: bytes

    def __init__(self, address, handler) -> None:
        super().__init__(address, handler)
        self.clients: list[socket.socket] = []
        self.lock = threading.Lock()

    def add(self, client: socket.socket) -> None:
        with self.lock:
            self.clients.append(client)

    def remove(self, client: socket.socket) -> None:
        with self.lock:
            if client in self.clients:
                self.clients.remove(client)

    def broadcast(self, data: bytes) -> None:
        with self.lock:
            clients = list(self.clients)
        for client in clients:
            try:
                client.sendall(data)
            except OSError:
                self.remove(client)


def _static(name: str) -> bytes:
    return (resources.files("facemime.viewer") / name).read_bytes()


class PreviewServer:
    """The preview page and its WebSocket on ``127.0.0.1:port`` (0: a free port).

    Parameters
    ----------
    port : int
    glb : bytes or None
        The face to animate.
    triangles : (T, 3) array_like
        CANDIDE-3's triangles, for the mesh drawn over the camera.

    Raises
    ------
    UsageError
        If the port is in use or not allowed.
    ViewerNotBuiltError
        If the page's JavaScript was never built.
    """

    def __init__(self, port: int, glb: bytes | None, triangles: np.ndarray) -> None:
        from ..viewer import ViewerNotBuiltError, viewer_script

        script = viewer_script().with_name("preview.js")
        if not script.is_file():
            raise ViewerNotBuiltError(f"this facemime has no preview JavaScript ({script} is "
                                      "missing): run 'make viewer' in a source folder")
        try:
            self.httpd = _Server(("127.0.0.1", port), _Handler)
        except OSError as exc:
            raise UsageError(f"--preview {port}: {exc.strerror or exc}") from exc
        self.httpd.files = {"/": _static("preview.html"), "/index.html": _static("preview.html"),
                            "/preview.js": Path(script).read_bytes()}
        if glb is not None:
            self.httpd.files["/face.glb"] = glb
        self.httpd.init = json.dumps({
            "type": "init", "names": list(ARKIT_NAMES),
            "triangles": np.asarray(triangles, dtype=int).tolist(),
            "glb": "face.glb" if glb is not None else None}).encode()
        self._slot: tuple | None = None
        self._cond = threading.Condition()
        self._stop = False
        self.sent = 0
        self._threads = [threading.Thread(target=self.httpd.serve_forever, daemon=True,
                                          name="facemime-preview-http"),
                         threading.Thread(target=self._send_loop, daemon=True,
                                          name="facemime-preview-send")]
        for t in self._threads:
            t.start()

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        name = host.decode() if isinstance(host, bytes) else host
        return f"http://{name}:{port}/"

    def offer(self, image: np.ndarray, frame: LiveFrame, mesh: np.ndarray | None,
              morph: dict[str, float], latency_ms: float) -> None:
        """The newest frame for the page (replacing one not sent yet)."""
        with self._cond:
            self._slot = (image, frame, mesh, morph, latency_ms)
            self._cond.notify()

    def _send_loop(self) -> None:
        from PIL import Image

        while True:
            with self._cond:
                while self._slot is None and not self._stop:
                    self._cond.wait(0.5)
                if self._stop or self._slot is None:
                    return
                image, frame, mesh, morph, latency = self._slot
                self._slot = None
            if not self.httpd.clients:
                continue
            height, width = image.shape[:2]
            picture = Image.fromarray(image)
            if width > PREVIEW_WIDTH:
                picture = picture.resize((PREVIEW_WIDTH, round(height * PREVIEW_WIDTH / width)))
            jpeg = io.BytesIO()
            picture.save(jpeg, format="JPEG", quality=75)
            message = {
                "type": "frame", "time": frame.time, "found": frame.found,
                "channels": np.round(frame.channels, 4).tolist(),
                "morph": {k: round(float(v), 4) for k, v in morph.items()},
                "mesh": None if mesh is None else np.round(mesh[:, :2], 1).tolist(),
                "latency_ms": latency, "width": width, "height": height}
            self.httpd.broadcast(websocket_frame(json.dumps(message).encode(), text=True)
                                 + websocket_frame(jpeg.getvalue(), text=False))
            self.sent += 1

    def close(self) -> None:
        """Stop serving (idempotent)."""
        with self._cond:
            self._stop = True
            self._cond.notify()
        self.httpd.shutdown()
        self.httpd.server_close()


class PreviewFace:
    """The face the preview animates, and its morph weights for a frame.

    The calibrated CANDIDE-3 mask (``facemime export``'s glTF of the units at rest: two
    targets a unit, weighted by :func:`~facemime.export.gltf.split_weights` of the units
    less their neutral reference), or the user's rig (its targets found by
    :func:`~facemime.export.rig.bind_rig`, weighted by ARKit's channels).
    """

    def __init__(self, model, calibration, rig: str | None = None,
                 target_map: dict[str, str] | None = None) -> None:
        self.calibration = calibration
        self.model = model
        if rig is None:
            self.glb, self.names, self.scales = _mask_glb(model, calibration)
            self.rig_names: dict[str, str] = {}
        else:
            from ..export.rig import bind_rig, read_rig, rig_bytes, target_names

            found = read_rig(rig)
            binding = bind_rig(found, target_map)
            if binding.by != "arkit":
                raise UsageError("--preview shows a rig by its ARKit-named targets; this "
                                 "one binds VRM expressions only")
            doc = found.document
            self.rig_names = {}
            for node, channels in binding.nodes.items():
                names = target_names(doc["meshes"][doc["nodes"][node]["mesh"]])
                self.rig_names.update({t: c for t, c in zip(names, channels, strict=True)
                                       if c})
            self.glb = rig_bytes(found)
            self.names, self.scales = [], np.zeros(0)

    def weights(self, frame: LiveFrame) -> dict[str, float]:
        """Target name to weight for ``frame``."""
        if self.rig_names:
            return {t: float(frame.channels[ARKIT_NAMES.index(c)])
                    for t, c in self.rig_names.items()}
        from ..export.gltf import split_weights

        relative = np.nan_to_num(frame.actions - self.calibration.reference)
        split = split_weights(relative[None], self.scales)[0]
        return dict(zip(self.names, split.tolist(), strict=True))

    def mesh(self, frame: LiveFrame) -> np.ndarray | None:
        """(V, 3) the fitted mask in the camera's pixels, or None without a fit yet."""
        from ..model.candide import model_to_image

        if not np.isfinite(frame.scale):
            return None
        alpha = np.zeros(self.model.n_action_units)
        for k, unit in enumerate(self.calibration.unit_ids):
            alpha[self.model.action_unit_index(unit)] = frame.actions[k]
        g = self.model.deform(sigma=self.calibration.shape_units, alpha=alpha)
        return model_to_image(g, frame.scale, frame.rotation, frame.translation)


def _mask_glb(model, calibration) -> tuple[bytes, list[str], np.ndarray]:
    """The glTF of the calibrated mask at rest, its target names and the units' scales."""
    from ..export.gltf import build_gltf, glb_bytes
    from ..performance import Performance

    ids = tuple(calibration.unit_ids)
    n = 2
    rest = Performance(
        source={"path": "live", "frames": n, "fps": 30.0, "width": 0, "height": 0},
        model={"name": "CANDIDE-3", "version": model.version, "sha256": model.sha256},
        method="pose", neutral_frame=0, neutral_frame_chosen="live",
        shape_unit_ids=model.shape_unit_ids, shape_unit_names=model.shape_unit_names,
        shape_units=calibration.shape_units, shape_units_fitted=(), action_unit_ids=ids,
        action_unit_names=tuple(model.action_unit_names[model.action_unit_index(u)]
                                for u in ids),
        time=np.arange(n) / 30.0, success=np.ones(n, bool), scale=np.ones(n),
        rotation=np.zeros((n, 3)), translation=np.zeros((n, 2)),
        actions=np.zeros((n, len(ids))), residual=np.zeros(n), eye_distance=np.ones(n))
    scene = build_gltf(rest, model)
    mesh = scene.document["meshes"][0]
    records = mesh["extras"]["facemime"]["morph_targets"]
    names = mesh["extras"]["targetNames"]
    return glb_bytes(scene), names, np.array([r["scale"] for r in records[::2]])
