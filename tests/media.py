"""Synthetic media written by the tests themselves (nothing here is third-party)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def stripes(i: int, width: int = 160, height: int = 120) -> np.ndarray:
    """Frame ``i`` of a moving-stripe pattern whose green channel encodes ``i``."""
    image = np.zeros((height, width, 3), np.uint8)
    x = (i * 4) % width
    image[:, x:x + 16, 0] = 255
    image[..., 1] = (i * 3) % 256
    return image


def write_video(path: Path, frames, *, codec: str = "libx264", fps: int = 25,
                pix_fmt: str = "yuv420p") -> Path:
    """Encode RGB ``frames`` with PyAV."""
    import av

    frames = list(frames)
    height, width = frames[0].shape[:2]
    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=fps)
        stream.width, stream.height, stream.pix_fmt = width, height, pix_fmt
        for image in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


def corrupt(path: Path, out: Path, *, start: float = 0.3, stop: float = 0.6,
            step: int = 1500, seed: int = 7) -> Path:
    """Overwrite 40-byte runs of ``path`` with noise between two fractions of its size."""
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(seed)
    for k in range(int(len(data) * start), int(len(data) * stop), step):
        data[k:k + 40] = rng.integers(0, 256, 40, dtype=np.uint8).tobytes()
    out.write_bytes(bytes(data))
    return out


def target_meshes(target, candide, unit: str, amount: float) -> tuple[np.ndarray, np.ndarray]:
    """A target's mask at rest and with one action unit moved by ``amount`` from its rest
    (``(V, 3)`` each), for views rendered the way ``animate`` renders them."""
    rest = candide.deform(sigma=target.shape_units, alpha=target.rest_alpha)
    alpha = target.rest_alpha.copy()
    alpha[candide.action_unit_index(unit)] += amount
    return rest, candide.deform(sigma=target.shape_units, alpha=alpha)
