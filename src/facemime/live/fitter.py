"""The pose method one frame at a time, for live use: calibrated once, warm-started.

:class:`Calibration` is what a live session takes from a neutral recording: the identity
(shape units), the action units' neutral reference, the gaze's rest, the channels' rests
(:func:`~facemime.channels.channel_rests`) and the scale and rotation the smoothing
measures in. :class:`LiveFitter` then fits each frame as the offline pose method does
(:func:`~facemime.fitting.pose.solve_pose` on the dense correspondences), starting from
the last frame's fit (``warm``), smooths every channel with the causal One-Euro filter
(:class:`~facemime.fitting.smoothing.OneEuro`, the parameters of
``data/smoothing.toml``), and turns the frame into ARKit's channels
(:mod:`facemime.channels`). A lost face holds its last frame for a second, then eases
back to the neutral over half a second, as animation fills gaps.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..channels import (
    ARKIT_NAMES,
    CHANNEL_SOURCES,
    apply_rests,
    channel_rests,
    load_channel_map,
    performance_raw_channels,
    raw_fit_channels,
    scores_in_arkit_order,
    smoothed_scores,
)
from ..errors import UsageError
from ..fitting.confidence import frame_confidence, inside_fraction
from ..fitting.correspondence import load_correspondences
from ..fitting.dense import row_weights
from ..fitting.gaze import corner_axes, gaze_angles
from ..fitting.pipeline import GAZE_CHANNELS
from ..fitting.pose import PoseFit, PoseProblem, load_unit_set, solve_pose
from ..fitting.pose_method import (
    FOCAL_PER_WIDTH,
    MM_PER_UNIT,
    POSE_CHANNELS,
    mediapipe_rotation,
    pose_observations,
)
from ..fitting.result import outer_eye_distance
from ..fitting.smoothing import OneEuro, channel_parameters
from ..model import candide as rotations
from ..model.candide import CandideModel
from ..performance import Performance
from ..performance.series import conjugate_gaze, rest_gaze

__all__ = ["Calibration", "LiveFrame", "LiveFitter", "HOLD_S", "EASE_S"]

#: A lost face holds its last frame this long (seconds), then eases to the neutral ...
HOLD_S = 1.0
#: ... over this long, as :func:`~facemime.performance.series.fill_missing` fills gaps.
EASE_S = 0.5


@dataclass(frozen=True)
class Calibration:
    """What a live session takes from a neutral recording.

    Attributes
    ----------
    shape_units : (L,) ndarray
        The identity.
    unit_ids : tuple of str, length K
    reference : (K,) ndarray
        The action units' neutral reference.
    gaze_rest : (2, 2) ndarray
        Each eye's gaze at rest, degrees (0 without gaze).
    fit_rests, score_rests : (52,) ndarray
        The channels' rests from the fit and from MediaPipe's scores.
    face_scale : float
        The face's scale (pixels per model unit), the smoothing's unit of length.
    rotation : (3, 3) ndarray
        The head's rotation at rest, about which rotations are smoothed.
    label : str
        Where it came from (a file's name, or ``first N s``).
    """

    shape_units: np.ndarray
    unit_ids: tuple[str, ...]
    reference: np.ndarray
    gaze_rest: np.ndarray
    fit_rests: np.ndarray
    score_rests: np.ndarray
    face_scale: float
    rotation: np.ndarray
    label: str

    @classmethod
    def from_performance(cls, performance: Performance, label: str) -> Calibration:
        """The calibration a neutral recording's fit gives (pose method).

        Raises
        ------
        UsageError
            If the performance is not the pose method's or has no fitted frame.
        """
        p = performance
        if p.method != "pose" or not p.success.any():
            raise UsageError(f"calibration {label!r}: needs a pose-method fit with a face "
                             f"(got method {p.method!r}, {p.n_fitted} fitted frames)")
        fit_rests = channel_rests(performance_raw_channels(p), p, ARKIT_NAMES)
        if p.blendshapes is not None:
            scores = smoothed_scores(p, smoothing="none")
            score_rests = channel_rests(scores, p, ARKIT_NAMES)
        else:
            score_rests = np.zeros(len(ARKIT_NAMES))
        rest = rest_gaze(p)
        frames = [f for f in (p.neutral_frames or (p.neutral_frame,))
                  if 0 <= f < p.n_frames and p.success[f]] or list(np.flatnonzero(p.success))
        return cls(
            shape_units=np.asarray(p.shape_units, dtype=np.float64),
            unit_ids=p.action_unit_ids,
            reference=np.nan_to_num(np.asarray(p.reference_actions, dtype=np.float64)),
            gaze_rest=np.nan_to_num(rest),
            fit_rests=fit_rests,
            score_rests=score_rests,
            face_scale=float(np.median(p.scale[p.success])),
            rotation=rotations.mean_rotation(
                rotations.rotation_matrix_degrees(p.rotation[frames])),
            label=label,
        )


@dataclass(frozen=True)
class LiveFrame:
    """One frame's result.

    Attributes
    ----------
    time : float
        Seconds, the source's.
    found : bool
        A face was fitted in this frame (else held or eased: ``weight`` < 1 eases).
    rotation : (3,) ndarray
        ``[yaw, pitch, roll]``, degrees, smoothed.
    translation : (2,) ndarray
        Image position of the model origin, pixels.
    scale : float
    depth_mm : float
    actions : (K,) ndarray
        Smoothed action units.
    residual, eye_distance, confidence : float
    gaze : (2, 2) ndarray
        Each eye's gaze relative to the head, degrees, smoothed, the two eyes turned
        together from their rests (:func:`~facemime.performance.series.conjugate_gaze`).
    scores : (52,) ndarray
        MediaPipe's raw scores in ARKit's order (NaN without a face).
    channels : (52,) ndarray
        ARKit's channels, calibrated (held and eased over a lost face).
    """

    time: float
    found: bool
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    depth_mm: float
    actions: np.ndarray
    residual: float
    eye_distance: float
    confidence: float
    gaze: np.ndarray
    scores: np.ndarray
    channels: np.ndarray


class LiveFitter:
    """Fits frames one at a time with a fixed identity (see the module's documentation).

    Parameters
    ----------
    model : CandideModel
    calibration : Calibration
    frame_size : (int, int)
        Width and height of the frames, pixels.
    source : {'fit', 'mediapipe', 'blend'}
        Where the channels come from.
    """

    def __init__(self, model: CandideModel, calibration: Calibration,
                 frame_size: tuple[int, int], source: str = "fit") -> None:
        if source not in CHANNEL_SOURCES:
            raise UsageError(f"unknown channel source {source!r}")
        self.model, self.calibration, self.source = model, calibration, source
        self.frame_size = frame_size
        self.table = load_correspondences("mediapipe_candide_dense")
        units = load_unit_set().subset(calibration.unit_ids)
        self.problem = PoseProblem.build(model, self.table.vertices,
                                         calibration.shape_units, units)
        self.weights = row_weights(self.table)
        self.axes = corner_axes(model.deform(sigma=calibration.shape_units))
        channel_map = load_channel_map()
        self.fitted = channel_map.fitted()
        self.channel_weights = channel_map.weights(calibration.unit_ids)
        channels = (*POSE_CHANNELS, *calibration.unit_ids)
        self._pose = OneEuro(channel_parameters(channels), len(channels))
        self._gaze = OneEuro(channel_parameters(GAZE_CHANNELS), 4)
        self._scores = OneEuro(channel_parameters(["score"] * 52), 52)
        #: MediaPipe's score names (``Landmarker.blendshape_names``), set by the session.
        self.blendshape_names: tuple[str, ...] = ()
        self._last_rotation: np.ndarray | None = None
        self._last_fit: PoseFit | None = None
        #: Start each frame's fit from the last frame's (pose, scale, units), not only its
        #: rotation (see :func:`~facemime.fitting.pose.solve_pose`).
        self.warm = True
        self._last: LiveFrame | None = None
        self._lost_at: float | None = None
        width = frame_size[0]
        self.focal = FOCAL_PER_WIDTH * width if width > 0 else np.nan

    # -- one frame ------------------------------------------------------------------
    def step(self, face, time: float) -> LiveFrame:
        """The result of one frame: ``face`` (a :class:`~facemime.tracking.tracker.Face`,
        or None where none was found) at ``time`` seconds."""
        if face is None:
            return self._lost(time)
        self._lost_at = None
        landmarks = np.asarray(face.landmarks, dtype=np.float64)[None]
        obs = pose_observations(landmarks, self.table)
        start = (self._last_rotation[None] if self._last_rotation is not None
                 else mediapipe_rotation(np.asarray(face.transform)[None]))
        fit = solve_pose(obs, self.problem, start, point_weight=self.weights,
                         warm=self._last_fit if self.warm else None)
        self._last_rotation, self._last_fit = fit.rotation[0], fit
        c = self.calibration
        turned = np.degrees(rotations.rotation_vector(c.rotation.T @ fit.rotation[0]))
        row = np.concatenate([turned, fit.translation[0] / c.face_scale,
                              [fit.scale[0] / c.face_scale],
                              fit.actions[0] * self.problem.size])
        out = self._pose.step(row, time)
        matrix = c.rotation @ rotations.rotation_from_vector(np.radians(out[:3]))
        rotation = rotations.euler_degrees(matrix)
        position = out[3:6] * c.face_scale
        scale = float(out[6] * c.face_scale)
        size = np.where(self.problem.size > 0, self.problem.size, 1.0)
        actions = out[7:] / size
        eye = float(outer_eye_distance(obs, self.table, np.ones(1, bool))[0])
        with np.errstate(invalid="ignore", divide="ignore"):
            confidence = float(frame_confidence(
                np.array([fit.residual[0] / eye]),
                inside_fraction(obs[..., :2], *self.frame_size))[0])
        gaze = self._gaze.step(
            gaze_angles(landmarks, matrix[None], self.axes).reshape(4), time).reshape(2, 2)
        gaze = conjugate_gaze(gaze[None], rotation[None], rest=c.gaze_rest)[0]
        names = self.blendshape_names
        scores = (scores_in_arkit_order(np.asarray(face.blendshapes)[None], names)[0]
                  if names else np.full(52, np.nan))
        channels = self._channels(actions, gaze, scores, time)
        frame = LiveFrame(time=time, found=True, rotation=rotation, translation=position[:2],
                          scale=scale, depth_mm=float(self.focal * MM_PER_UNIT / scale),
                          actions=actions, residual=float(fit.residual[0]),
                          eye_distance=eye, confidence=confidence, gaze=gaze,
                          scores=scores, channels=channels)
        self._last = frame
        return frame

    def _channels(self, actions: np.ndarray, gaze: np.ndarray, scores: np.ndarray,
                  time: float) -> np.ndarray:
        c = self.calibration
        raw = raw_fit_channels((actions - c.reference)[None], c.unit_ids,
                               (gaze - c.gaze_rest)[None], weights=self.channel_weights)[0]
        fit = apply_rests(raw, c.fit_rests)
        if self.source == "fit":
            return fit
        smooth = self._scores.step(np.clip(scores, 0, 1), time)
        mediapipe = apply_rests(smooth, c.score_rests)
        if self.source == "mediapipe":
            return mediapipe
        return np.where(self.fitted, fit, mediapipe)

    def _lost(self, time: float) -> LiveFrame:
        """No face: the last frame held, then eased towards the neutral (0)."""
        last = self._last
        self._last_rotation = self._last_fit = None  # afresh from MediaPipe's when it returns
        nan2 = np.full(2, np.nan)
        if last is None:
            return LiveFrame(time=time, found=False, rotation=np.zeros(3), translation=nan2,
                             scale=np.nan, depth_mm=np.nan,
                             actions=np.array(self.calibration.reference),
                             residual=np.nan, eye_distance=np.nan, confidence=0.0,
                             gaze=np.zeros((2, 2)), scores=np.full(52, np.nan),
                             channels=np.zeros(52))
        if self._lost_at is None:
            self._lost_at = time
        gone = time - self._lost_at
        k = 1.0 if gone <= HOLD_S else max(0.0, 1.0 - (gone - HOLD_S) / EASE_S)
        k = k * k * (3 - 2 * k)  # smooth ease
        reference = self.calibration.reference
        return dataclasses.replace(
            last, time=time, found=False, confidence=0.0,
            actions=reference + k * (last.actions - reference), gaze=k * last.gaze,
            channels=k * last.channels, scores=np.full(52, np.nan))
