"""What a fitting method returns, and the one place it becomes a :class:`Performance`.

Both methods (:mod:`.paper`, :mod:`.pose_method`) fit the frames that have a face and
return a :class:`FrameFits`: the identity, and per frame the pose, the action units, the
residual and the eye distance, NaN on frames without a face. :func:`to_performance`
adds what the method does not know (the source, the neutral frames and reference, the
mesh in the image) and builds the record. The small checks both methods make on their
input live here too, so that they make them the same way.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .._arrays import readonly
from ..errors import UsageError
from ..model.candide import CandideModel, model_to_image
from ..model.vertices import OUTER_EYE_CORNERS
from ..performance import Camera, Performance, RegionNeutrality, SmoothingReport
from .correspondence import Correspondences

__all__ = ["FrameFits", "to_performance", "image_vertices", "action_indices", "face_frames",
           "check_neutral_frames", "outer_eye_distance", "scatter", "blank_source"]

_PER_FRAME = ("time", "scale", "translation", "rotation", "actions", "residual",
              "eye_distance")


@dataclass(frozen=True, eq=False)
class FrameFits:
    """One method's fit of every frame: what :func:`to_performance` turns into a record.

    Attributes
    ----------
    method : str
        ``paper`` or ``pose``.
    shape_units : (L,) ndarray
        The identity (0 for units not fitted).
    shape_units_fitted : tuple of str
        The shape unit ids the method could fit.
    action_unit_ids : tuple of str, length K
    time : (n,) ndarray
        Seconds.
    success : (n,) ndarray of bool
        Frames with a fit.
    scale : (n,) ndarray
        Pixels per model unit.
    rotation : (n, 3) ndarray
        ``[yaw, pitch, roll]``, degrees.
    translation : (n, 2) ndarray
        Image position of the model origin, pixels.
    actions : (n, K) ndarray
    residual : (n,) ndarray
        Pixels.
    eye_distance : (n,) ndarray
        Tracked outer eye corners' distance, pixels.
    confidence : (n,) ndarray or None
        In [0, 1] (the pose method's); None: 1 on every fitted frame.
    depth_mm : (n,) ndarray or None
        The head's distance from the camera (the pose method's estimate).
    smoothing : SmoothingReport or None
    camera : Camera or None
    low_confidence_threshold : float
        0 where the method has no confidence.

    Frames without a face are NaN in every per-frame array.
    """

    method: str
    shape_units: np.ndarray
    shape_units_fitted: tuple[str, ...]
    action_unit_ids: tuple[str, ...]
    time: np.ndarray
    success: np.ndarray
    scale: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    actions: np.ndarray
    residual: np.ndarray
    eye_distance: np.ndarray
    confidence: np.ndarray | None = None
    depth_mm: np.ndarray | None = None
    smoothing: SmoothingReport | None = None
    camera: Camera | None = None
    low_confidence_threshold: float = 0.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "shape_units_fitted", tuple(self.shape_units_fitted))
        set_(self, "action_unit_ids", tuple(self.action_unit_ids))
        set_(self, "shape_units", readonly(self.shape_units, np.float64))
        set_(self, "success", readonly(self.success, bool))
        n = len(self.success)
        for name in (*_PER_FRAME, "confidence", "depth_mm"):
            value = getattr(self, name)
            if value is None:
                continue
            set_(self, name, readonly(value, np.float64))
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} must have one row per frame ({n}), "
                                 f"got {getattr(self, name).shape}")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return len(self.success)


def blank_source(n: int, width: int = 0, height: int = 0) -> dict:
    """The source record of points fitted without a file behind them."""
    return {"path": "", "frames": int(n), "fps": 0.0, "width": int(width),
            "height": int(height)}


def to_performance(
    fits: FrameFits,
    model: CandideModel,
    *,
    neutral_frame: int,
    neutral_frames: Sequence[int] | None = None,
    neutral_frame_chosen: str = "given",
    source: dict | None = None,
    neutral_actions: np.ndarray | None = None,
    neutrality: Mapping[str, RegionNeutrality] | None = None,
    vertices: bool = False,
) -> Performance:
    """The :class:`Performance` of a method's fits.

    Parameters
    ----------
    fits : FrameFits
    model : CandideModel
        The model fitted (recorded by name, version and sha256).
    neutral_frame : int
        The most neutral frame: the rest of the head pose in animation.
    neutral_frames : sequence of int, optional
        The frames the shape units were fitted on (default: ``neutral_frame`` alone;
        empty where they came from another recording).
    neutral_frame_chosen : str
        ``auto``, ``given`` or ``from:<file>``.
    source : dict, optional
        The driving input (default: :func:`blank_source`).
    neutral_actions : (K,) array_like, optional
        The neutral reference of the action units (default: the neutral frame's).
    neutrality : mapping, optional
        Region name to :class:`~facemime.performance.RegionNeutrality`.
    vertices : bool, default False
        Keep every fitted vertex in the image (:func:`image_vertices`).

    Returns
    -------
    Performance
    """
    return Performance(
        source=dict(source) if source is not None else blank_source(fits.n_frames),
        model={"name": "CANDIDE-3", "version": model.version, "sha256": model.sha256},
        method=fits.method,
        neutral_frame=int(neutral_frame),
        neutral_frame_chosen=neutral_frame_chosen,
        shape_unit_ids=model.shape_unit_ids,
        shape_unit_names=model.shape_unit_names,
        shape_units=fits.shape_units,
        shape_units_fitted=fits.shape_units_fitted,
        action_unit_ids=fits.action_unit_ids,
        action_unit_names=tuple(model.action_unit_names[model.action_unit_index(u)]
                                for u in fits.action_unit_ids),
        time=fits.time,
        success=fits.success,
        scale=fits.scale,
        rotation=fits.rotation,
        translation=fits.translation,
        actions=fits.actions,
        residual=fits.residual,
        eye_distance=fits.eye_distance,
        vertices_2d=image_vertices(fits, model) if vertices else None,
        confidence=fits.confidence,
        neutral_actions=neutral_actions,
        neutrality=dict(neutrality or {}),
        depth_mm=fits.depth_mm,
        neutral_frames=None if neutral_frames is None else tuple(neutral_frames),
        low_confidence_threshold=fits.low_confidence_threshold,
        smoothing=fits.smoothing,
        camera=fits.camera,
    )


def image_vertices(fits: FrameFits | Performance, model: CandideModel,
                   frames: slice | None = None) -> np.ndarray:
    """(n, V, 2) every vertex of the fitted mask in the image, pixels; NaN without a face.

    The one posing path (:func:`~facemime.model.candide.model_to_image`) for both
    methods, for the fits and for a performance read back from a file; ``frames``: only
    those. Made :data:`VERTEX_CHUNK` frames at a time, so that a long video's masks in
    3D never all exist at once.
    """
    every = np.arange(len(fits.success))[frames if frames is not None else slice(None)]
    out = np.full((len(every), model.n_vertices, 2), np.nan)
    for start in range(0, len(every), VERTEX_CHUNK):
        rows = every[start:start + VERTEX_CHUNK]
        ok = rows[np.asarray(fits.success, dtype=bool)[rows]]
        g = model.deform(sigma=fits.shape_units,
                         alpha=model.full_alpha(fits.action_unit_ids, fits.actions[ok]))
        out[np.searchsorted(every, ok)] = \
            model_to_image(g, fits.scale[ok], fits.rotation[ok], fits.translation[ok])[..., :2]
    return out


#: Frames of masks posed at a time (:func:`image_vertices`).
VERTEX_CHUNK = 256


def action_indices(model: CandideModel, units: Sequence[str]) -> list[int]:
    """Indices of the action units ``units`` in the model.

    Raises
    ------
    UsageError
        For a unit the model lacks, or one listed twice.
    """
    indices = []
    for unit in units:
        try:
            indices.append(model.action_unit_index(unit))
        except KeyError as exc:
            raise UsageError(exc.args[0]) from None
    if len(set(indices)) != len(indices):
        raise UsageError(f"action units listed twice: {', '.join(units)}")
    return indices


def face_frames(points: np.ndarray, success: np.ndarray | None) -> np.ndarray:
    """(n,) bool: frames given as having a face (default all) whose points are finite."""
    finite = np.isfinite(points).all(axis=(1, 2))
    return finite if success is None else np.asarray(success, dtype=bool) & finite


def check_neutral_frames(frames: Sequence[int], ok: np.ndarray) -> list[int]:
    """The neutral frames as ints, checked: at least one, in range, each with a face.

    Raises
    ------
    UsageError
        Naming the first frame that is out of range or has no face.
    """
    chosen = [int(f) for f in frames]
    if not chosen:
        raise UsageError("no neutral frame to fit the shape units on")
    for f in chosen:
        if not 0 <= f < len(ok):
            raise UsageError(f"neutral frame {f} is out of range: there are {len(ok)} frames")
        if not ok[f]:
            raise UsageError(f"neutral frame {f} has no face")
    return chosen


def outer_eye_distance(points: np.ndarray, table: Correspondences, ok: np.ndarray
                       ) -> np.ndarray:
    """(n,) distance in pixels between the tracked outer eye corners
    (:data:`~facemime.model.vertices.OUTER_EYE_CORNERS`); NaN without a face.

    Raises
    ------
    UsageError
        If the table has no row for an outer eye corner.
    """
    try:
        left, right = table.rows_of(OUTER_EYE_CORNERS)
    except KeyError as exc:
        raise UsageError(f"fitting needs the outer eye corners: {exc.args[0]}") from None
    a = np.asarray(points[:, left, :2], dtype=np.float64)
    distance = np.linalg.norm(a - np.asarray(points[:, right, :2], dtype=np.float64), axis=-1)
    return np.where(ok, distance, np.nan)


def scatter(ok: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per-frame values of the fitted frames ``ok`` spread over every frame, NaN between.

    Parameters
    ----------
    ok : (n,) array_like of bool
    values : (m, ...) array_like
        One row per true entry of ``ok``.

    Returns
    -------
    (n, ...) ndarray
    """
    ok = np.asarray(ok, dtype=bool)
    v = np.asarray(values, dtype=np.float64)
    out = np.full((len(ok), *v.shape[1:]), np.nan)
    out[ok] = v
    return out
