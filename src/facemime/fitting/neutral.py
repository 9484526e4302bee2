"""Choosing a neutral frame: frontal, and with the least expression.

The shape units say who the person is and are fitted on one frame where the face is
at rest and frontal. :func:`choose_neutral_frame` scores every tracked frame by its
expression, the sum of MediaPipe's blendshape scores (``_neutral`` and gaze excluded:
eyes closed, mouth open, smile, raised brows all count), among the frames whose head is
within ``max_angle_deg`` of frontal by MediaPipe's transformation matrix, and returns
the lowest.
"""

from __future__ import annotations

import numpy as np

__all__ = ["head_angles", "expression_scores", "choose_neutral_frame", "frontal_frames"]


def head_angles(transform: np.ndarray) -> np.ndarray:
    """Yaw, pitch and roll in degrees from facial transformation matrices.

    The rotation part is read as ``R = Rz(roll) Ry(yaw) Rx(pitch)``.

    Parameters
    ----------
    transform : (..., 4, 4) array_like

    Returns
    -------
    (..., 3) ndarray
        ``yaw, pitch, roll`` in degrees (NaN where the matrix is NaN).
    """
    r = np.asarray(transform, dtype=np.float64)[..., :3, :3]
    yaw = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    pitch = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    roll = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.degrees(np.stack([yaw, pitch, roll], axis=-1))


#: Weight of the jaw and mouth scores in :func:`expression_scores`.
MOUTH_WEIGHT = 2.0


def expression_scores(blendshapes: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(n,) weighted sum of the expression blendshape scores of each frame.

    ``_neutral`` and the eight gaze scores (``eyeLookDown/In/Out/UpLeft/Right``) are
    left out: where a person looks is no expression, and the gaze scores are large
    enough (3 to 4 together) to outweigh an open mouth. The ``jaw*`` and ``mouth*``
    scores count :data:`MOUTH_WEIGHT` times: a mouth left open in the neutral frame
    biases every frame's mouth units, while the small resting eye scores (squint,
    blink) of most people say little. On the GRID clip ``id2_vcd_swwp2s`` this moves
    the choice from frame 0 (jawOpen 0.30) into the closing silence (jawOpen 0.07).
    """
    b = np.asarray(blendshapes, dtype=np.float64)
    weight = np.array([0.0 if name == "_neutral" or name.startswith("eyeLook") else
                       MOUTH_WEIGHT if name.startswith(("jaw", "mouth")) else 1.0
                       for name in names])
    return b @ weight


def frontal_frames(success: np.ndarray, transform: np.ndarray, max_angle_deg: float,
                   at_least: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Frames frontal enough to be neutral, and every frame's angle from frontal.

    Frames with a face whose |yaw| and |pitch| (by MediaPipe's matrix) are within
    ``max_angle_deg``; if fewer than ``at_least`` are, the most frontal third of the
    frames with a matrix joins them; if none has a matrix, every frame with a face.

    Returns
    -------
    frontal : (n,) ndarray of bool
    angles : (n,) ndarray
        Larger of |yaw| and |pitch| in degrees; inf without a face or matrix.

    Raises
    ------
    ValueError
        If no frame has a face.
    """
    ok = np.asarray(success, dtype=bool)
    if not ok.any():
        raise ValueError("no frame has a face to take as neutral")
    angles = np.abs(head_angles(transform)[:, :2]).max(axis=1)
    angles = np.where(ok & np.isfinite(angles), angles, np.inf)
    known = np.isfinite(angles)  # frames with a face and a transformation matrix
    frontal = angles <= max_angle_deg
    if frontal.sum() < min(at_least, known.sum()) or not frontal.any():
        frontal = frontal | (known & (angles <= np.quantile(angles[known], 1 / 3))
                             if known.any() else ok)
    return frontal, angles


def choose_neutral_frame(
    success: np.ndarray,
    blendshapes: np.ndarray,
    names: tuple[str, ...],
    transform: np.ndarray,
    *,
    max_angle_deg: float = 12.0,
) -> int:
    """The frame to fit the shape units on.

    Parameters
    ----------
    success : (n,) array_like of bool
    blendshapes : (n, 52) array_like
    names : tuple of str
    transform : (n, 4, 4) array_like
    max_angle_deg : float, default 12
        Largest |yaw| and |pitch| of a frame that counts as frontal. If no frame is
        frontal, the most frontal third of the frames is searched instead.

    Returns
    -------
    int
        Index of the chosen frame.

    Raises
    ------
    ValueError
        If no frame has a face.
    """
    ok = np.asarray(success, dtype=bool)
    frontal, angles = frontal_frames(ok, transform, max_angle_deg)
    score = expression_scores(blendshapes, names)
    score = np.where(frontal & np.isfinite(score), score, np.inf)
    if not np.isfinite(score).any():  # no blendshapes: the most frontal frame with a face
        faces = np.flatnonzero(ok)
        return int(faces[np.argmin(angles[faces])])
    return int(np.argmin(score))
