"""A performance: who the face is (shape units) and what it does, frame by frame.

:class:`Performance` is what fitting returns and what animation consumes. It is saved
as ``PERF.json`` (format ``facemime.performance/1``) and optionally as a CSV of one row
a frame. The schema is documented in ``docs/performance.md``.

Conventions
-----------
- ``scale``: pixels per CANDIDE model unit (the mask is about 2 units tall).
- ``rotation``: ``[yaw, pitch, roll]`` in degrees, ``R = Rz(roll) Ry(yaw) Rx(pitch)``
  in model axes (x to the subject's left, y up, z towards the camera); roll is
  positive counter-clockwise as the camera sees it. The paper method fits roll only.
- ``translation``: ``[x, y]``, the image position in pixels (from the top-left corner,
  y down) of the model's origin. ``depth_mm``: the pose method's estimate of the head's
  distance from the camera in millimetres (see ``docs/performance.md``); in ``PERF.json``
  it is the third column of ``translation``, as it has always been.
- ``confidence``: in [0, 1] per frame (the pose method's, from its residual and the
  detector's view; 1 on every fitted frame of the paper method, which has none).
- ``actions``: coefficients of the listed action units, in CANDIDE's units (1 is the
  full displacement the unit defines).
- ``residual``: RMS distance in pixels between the fitted mask and the tracked points.
- Failed frames (no face): ``success`` is false and every other per-frame value is
  ``null`` in JSON, NaN in the arrays.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from .._arrays import readonly
from ..errors import InputError
from ..io import atomic_output

__all__ = ["Performance", "PERFORMANCE_FORMAT", "RegionNeutrality", "SmoothingReport",
           "Camera", "portable_source", "find_source", "names_a_video", "SCRIPTED"]

PERFORMANCE_FORMAT = "facemime.performance/1"


#: The source path of a scripted performance (``facemime demo``): no video behind it.
SCRIPTED = "demo script"


def names_a_video(source: dict) -> bool:
    """Whether a source record names a driver video (not a script, not nothing)."""
    path = source.get("path")
    return bool(path) and path != SCRIPTED


def portable_source(source: dict) -> dict:
    """A source record as files store it: the video's file name, not the folders it was
    in (which say things about the user's machine and break when files move)."""
    out = dict(source)
    path = out.get("path")
    if names_a_video(out):
        out["path"] = Path(str(path)).name
    return out


def find_source(source: dict, beside: str | os.PathLike[str] | None = None) -> Path | None:
    """The driver video a source record names, where it is: as written (an older file's
    full path, or relative to the working folder), else beside ``beside`` (the PERF.json
    that holds the record); None where neither has it."""
    path = source.get("path")
    if not names_a_video(source):
        return None
    candidates = [Path(str(path))]
    if beside is not None:
        candidates.append(Path(beside).parent / Path(str(path)).name)
    return next((c for c in candidates if c.is_file()), None)


_FRAME_ARRAYS = ("time", "success", "scale", "rotation", "translation", "actions", "residual",
                 "eye_distance")


#: The largest magnitude of each channel a file may hold on a fitted frame (beyond them
#: the numbers are nonsense, and rendering them overflows).
PLAUSIBLE = {"scale": 1e6, "rotation": 720.0, "translation": 1e7, "actions": 100.0}


def _check_fitted(arrays: dict[str, np.ndarray], where: str) -> None:
    """Every channel of every fitted frame finite and within :data:`PLAUSIBLE`."""
    ok = arrays["success"]
    for name, limit in PLAUSIBLE.items():
        values = arrays[name].reshape(len(ok), -1)[ok]
        bad = ~(np.isfinite(values) & (np.abs(values) <= limit)).all(axis=1)
        if name == "scale":
            bad |= ~(values[:, 0] > 0)
        if bad.any():
            frame = int(np.flatnonzero(ok)[np.flatnonzero(bad)[0]])
            raise InputError(f"{where}: frame {frame} is marked fitted but its {name} is "
                             f"{values[np.flatnonzero(bad)[0]].tolist()} (not finite, or "
                             f"beyond {limit:g})")
    if not np.isfinite(arrays["time"]).all():
        raise InputError(f"{where}: a frame time is not a finite number")


#: Where :meth:`Performance.save` splices in the frames.
_FRAMES_HERE = "\u0000frames\u0000"


def _write_frames(f: TextIO, frames: dict[str, np.ndarray]) -> None:
    """Write ``{"key":[row,...],...}`` as ``json.dump`` writes the rows, row by row."""
    f.write("{")
    for k, (name, array) in enumerate(frames.items()):
        f.write(("," if k else "") + json.dumps(name) + ":[")
        for i in range(len(array)):
            f.write(("," if i else "") + json.dumps(_json_values(array[i:i + 1])[0],
                                                    separators=(",", ":"), allow_nan=False))
        f.write("]")
    f.write("}")


def _json_values(array: np.ndarray) -> list:
    """Nested lists with NaN as None (JSON has no NaN)."""
    if array.dtype == bool:
        return array.tolist()
    out = array.astype(object)
    out[~np.isfinite(array)] = None
    return out.tolist()


def _nan_rows(rows: list, n: int) -> np.ndarray:
    """(n, C) float array of a JSON table's rows, None as NaN."""
    table = np.array(rows, dtype=object).reshape(n, -1)
    table[table == None] = np.nan  # noqa: E711 (elementwise)
    return table.astype(np.float64)


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


@dataclass(frozen=True)
class RegionNeutrality:
    """How neutral the frames are that one region's neutral reference comes from.

    Attributes
    ----------
    frames : tuple of int
        The frames used, most neutral first.
    scores : tuple of float
        Each one's score in the region: the weighted excess of its expression cues over
        the clip's own rest of them, 0 at rest (see :mod:`facemime.fitting.neutral`).
    ok : bool
        Whether every frame used rests in the region (every cue within its limit).
    cue : str
        The region's cue nearest its limit on those frames ("" if none has a limit).
    value : float
        That cue's median over the frames (a blendshape score, or a landmark cue).
    limit : float
        Its limit (inf: none).
    """

    frames: tuple[int, ...]
    scores: tuple[float, ...]
    ok: bool
    cue: str = ""
    value: float = float("nan")
    limit: float = float("inf")

    def __post_init__(self) -> None:
        object.__setattr__(self, "frames", tuple(int(f) for f in self.frames))
        object.__setattr__(self, "scores", tuple(float(s) for s in self.scores))
        if len(self.frames) != len(self.scores):
            raise ValueError("a region's neutrality needs one score per frame")

    def to_dict(self) -> dict:
        """JSON-ready (NaN and inf as None)."""
        return {"frames": list(self.frames),
                "scores": [_finite_or_none(s) for s in self.scores], "ok": bool(self.ok),
                "cue": self.cue, "value": _finite_or_none(self.value),
                "limit": _finite_or_none(self.limit)}

    @classmethod
    def from_dict(cls, doc: dict) -> RegionNeutrality:
        """Read what :meth:`to_dict` wrote."""
        value, limit = doc.get("value"), doc.get("limit")
        return cls(frames=tuple(doc["frames"]),
                   scores=tuple(math.inf if s is None else s for s in doc["scores"]),
                   ok=bool(doc["ok"]), cue=str(doc.get("cue", "")),
                   value=math.nan if value is None else float(value),
                   limit=math.inf if limit is None else float(limit))


@dataclass(frozen=True, eq=False)
class SmoothingReport:
    """How a fit's channels were smoothed, and how much they jittered before and after.

    Attributes
    ----------
    mode : str
        ``offline``, ``causal`` or ``none`` (:mod:`facemime.fitting.smoothing`).
    channels : tuple of str, length C
        The smoothed channels (``yaw, pitch, roll, tx, ty, tz, scale``, then the action
        unit ids); empty where nothing was smoothed.
    raw, smoothed : (C,) ndarray
        Each channel's jitter (:func:`~facemime.fitting.smoothing.jitter`) before and
        after, in the smoother's comparable units; NaN where a clip has no two
        consecutive fitted frames.
    """

    mode: str
    channels: tuple[str, ...] = ()
    raw: np.ndarray = field(default_factory=lambda: np.zeros(0))
    smoothed: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", tuple(self.channels))
        for name in ("raw", "smoothed"):
            object.__setattr__(self, name, readonly(getattr(self, name), np.float64))
            if getattr(self, name).shape != (len(self.channels),):
                raise ValueError(f"smoothing {name} needs one value per channel")

    def jitter_of(self, channels: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """``(raw, smoothed)`` jitter of the named channels, NaN for channels not smoothed."""
        index = {c: k for k, c in enumerate(self.channels)}
        pick = [index.get(c, -1) for c in channels]

        def take(values: np.ndarray) -> np.ndarray:
            return np.array([values[k] if k >= 0 else np.nan for k in pick], dtype=np.float64)

        return take(self.raw), take(self.smoothed)

    def to_dict(self) -> dict:
        """JSON-ready: ``{"mode": ..., "jitter": {"channels", "raw", "smoothed"}}``."""
        if not self.channels:
            return {"mode": self.mode}
        return {"mode": self.mode, "jitter": {
            "channels": list(self.channels), "raw": _json_values(self.raw),
            "smoothed": _json_values(self.smoothed)}}

    @classmethod
    def from_dict(cls, doc: dict) -> SmoothingReport:
        """Read what :meth:`to_dict` wrote."""
        jitter = doc.get("jitter") or {}
        channels = tuple(jitter.get("channels", ()))

        def values(key: str) -> np.ndarray:
            return np.array([np.nan if v is None else v for v in jitter.get(key, ())],
                            dtype=np.float64)

        return cls(mode=str(doc["mode"]), channels=channels, raw=values("raw"),
                   smoothed=values("smoothed"))


@dataclass(frozen=True)
class Camera:
    """The camera a fit assumed.

    Attributes
    ----------
    model : str
        ``weak perspective``: the fits scale the mask, so depth shows only as size.
    focal_px : float
        The assumed focal length in pixels (NaN where the frame size was unknown).
    mm_per_model_unit : float
        Millimetres per CANDIDE-3 model unit, for ``depth_mm``.
    """

    model: str
    focal_px: float
    mm_per_model_unit: float

    def to_dict(self) -> dict:
        """JSON-ready (an unknown focal length as None)."""
        return {"model": self.model, "focal_px": _finite_or_none(self.focal_px),
                "mm_per_model_unit": float(self.mm_per_model_unit)}

    @classmethod
    def from_dict(cls, doc: dict) -> Camera:
        """Read what :meth:`to_dict` wrote."""
        focal = doc.get("focal_px")
        return cls(model=str(doc["model"]), focal_px=math.nan if focal is None else float(focal),
                   mm_per_model_unit=float(doc["mm_per_model_unit"]))


@dataclass(frozen=True, eq=False)
class Performance:
    """Shape units once, pose and action units on every frame.

    Attributes
    ----------
    source : dict
        ``path``, ``frames``, ``fps``, ``width``, ``height`` of the driving input.
    model : dict
        ``name``, ``version``, ``sha256`` of the CANDIDE model used.
    method : str
        ``paper`` (the report's linear 2D method).
    neutral_frame : int
        The frame the shape units were fitted on; for the pose method, the most neutral
        of them (and, with the identity from another recording, the clip's most neutral
        frame): the rest of the head pose in animation.
    neutral_frame_chosen : str
        ``auto``, ``given``, or ``from:<file>`` where the shape units and the neutral
        reference came from another recording (``facemime fit --neutral-from``).
    shape_unit_ids, shape_unit_names : tuple of str, length L
        All the model's shape units.
    shape_units : (L,) ndarray
        Their fitted values (0 for units not fitted).
    shape_units_fitted : tuple of str
        The ids that were fitted; the others cannot be seen by the method.
    action_unit_ids, action_unit_names : tuple of str, length K
        The fitted action units.
    time : (n,) ndarray
        Seconds.
    success : (n,) ndarray of bool
    scale : (n,) ndarray
    rotation : (n, 3) ndarray
        Degrees: yaw, pitch, roll.
    translation : (n, 2) ndarray
        Pixels (x, y): the image position of the model's origin.
    actions : (n, K) ndarray
    residual : (n,) ndarray
        Pixels.
    eye_distance : (n,) ndarray
        Distance between the tracked outer eye corners, pixels (for normalising).
    vertices_2d : (n, V, 2) ndarray or None
        The fitted mask's vertices in the image, pixels, when asked for.
    confidence : (n,) ndarray
        In [0, 1]; 0 on failed frames. Default: 1 on every fitted frame.
    neutral_actions : (K,) ndarray or None
        The neutral reference of each action unit, which animation subtracts
        (:attr:`reference_actions`); the pose method takes each from its region's rest
        frames. None (files written before it, the paper method): the neutral frame's.
    neutrality : dict
        Region name (``mouth``, ``eyes``, ``brows``; ``face`` for the identity frames) to
        :class:`RegionNeutrality`: how neutral the frames are that each came from.
    gaze : (n, 2, 2) ndarray or None
        Each eye's direction relative to the head, degrees: ``[frame, eye, (yaw,
        pitch)]``, eye 0 the subject's left; yaw > 0 towards the subject's left, pitch > 0
        up (:mod:`facemime.fitting.gaze`). NaN on frames without a face; None where the
        track had no iris points (or files written before it).
    extra : dict
        Other top-level keys of the document, unknown to this version, kept as they are.
    depth_mm : (n,) ndarray or None
        The pose method's estimate of the head's distance from the camera, mm (from
        the scale and :attr:`camera`); None for the paper method.
    neutral_frames : tuple of int
        The frames the shape units were fitted on, most neutral first (the pose method
        uses several); empty where they came from another recording. Default: the
        neutral frame alone.
    low_confidence_threshold : float
        Fitted frames with a confidence below it are doubtful (:attr:`low_confidence`);
        0 where the method has no confidence.
    smoothing : SmoothingReport or None
        How the channels were smoothed (the pose method); None where the method does not
        smooth.
    camera : Camera or None
        The camera the fit assumed (the pose method).
    blendshapes : (n, B) ndarray or None
        MediaPipe's blendshape scores of the track the fit came from, in [0, 1], as
        tracked (not calibrated; :mod:`facemime.channels` calibrates them); NaN on frames
        without a face; None for fits of points alone (or files written before them).
    blendshape_names : tuple of str
        Their names, ARKit's (``eyeBlinkLeft`` ..; MediaPipe adds ``_neutral``); empty
        without scores.
    """

    source: dict
    model: dict
    method: str
    neutral_frame: int
    neutral_frame_chosen: str
    shape_unit_ids: tuple[str, ...]
    shape_unit_names: tuple[str, ...]
    shape_units: np.ndarray
    shape_units_fitted: tuple[str, ...]
    action_unit_ids: tuple[str, ...]
    action_unit_names: tuple[str, ...]
    time: np.ndarray
    success: np.ndarray
    scale: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    actions: np.ndarray
    residual: np.ndarray
    eye_distance: np.ndarray
    vertices_2d: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    confidence: np.ndarray | None = None
    neutral_actions: np.ndarray | None = None
    neutrality: dict = field(default_factory=dict)
    gaze: np.ndarray | None = None
    depth_mm: np.ndarray | None = None
    neutral_frames: tuple[int, ...] | None = None
    low_confidence_threshold: float = 0.0
    smoothing: SmoothingReport | None = None
    camera: Camera | None = None
    blendshapes: np.ndarray | None = None
    blendshape_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("shape_unit_ids", "shape_unit_names", "shape_units_fitted",
                     "action_unit_ids", "action_unit_names"):
            set_(self, name, tuple(getattr(self, name)))
        set_(self, "shape_units", readonly(self.shape_units, np.float64))
        for name in _FRAME_ARRAYS:
            set_(self, name, readonly(getattr(self, name), bool if name == "success"
                                      else np.float64))
        if self.vertices_2d is not None:
            set_(self, "vertices_2d", readonly(self.vertices_2d, np.float64))
        n, k = self.n_frames, len(self.action_unit_ids)
        if self.gaze is not None:
            set_(self, "gaze", readonly(np.reshape(self.gaze, (-1, 2, 2)), np.float64))
            if self.gaze.shape != (n, 2, 2):
                raise ValueError(f"gaze must have shape {(n, 2, 2)}, got {self.gaze.shape}")
        set_(self, "confidence", readonly(self.success.astype(np.float64)
                                          if self.confidence is None else self.confidence,
                                          np.float64))
        set_(self, "extra", dict(self.extra))
        set_(self, "neutral_frames", (self.neutral_frame,) if self.neutral_frames is None
             else tuple(int(f) for f in self.neutral_frames))
        set_(self, "low_confidence_threshold", float(self.low_confidence_threshold))
        if self.depth_mm is not None:
            set_(self, "depth_mm", readonly(self.depth_mm, np.float64))
            if self.depth_mm.shape != (n,):
                raise ValueError(f"depth_mm must have shape {(n,)}, got {self.depth_mm.shape}")
        set_(self, "neutrality", dict(self.neutrality))
        set_(self, "blendshape_names", tuple(self.blendshape_names))
        if self.blendshapes is not None:
            scores_shape = (n, len(self.blendshape_names))
            set_(self, "blendshapes", readonly(np.reshape(self.blendshapes, (n, -1)),
                                               np.float64))
            if self.blendshapes.shape != scores_shape:
                raise ValueError(f"blendshapes must have shape {scores_shape} (one column per "
                                 f"name), got {self.blendshapes.shape}")
        if self.neutral_actions is not None:
            set_(self, "neutral_actions", readonly(self.neutral_actions, np.float64))
            if self.neutral_actions.shape != (k,):
                raise ValueError(f"neutral_actions must have shape {(k,)}, "
                                 f"got {self.neutral_actions.shape}")
        expected = {"time": (n,), "scale": (n,), "rotation": (n, 3), "translation": (n, 2),
                    "actions": (n, k), "residual": (n,), "eye_distance": (n,),
                    "confidence": (n,)}
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {getattr(self, name).shape}")
        if self.shape_units.shape != (len(self.shape_unit_ids),):
            raise ValueError("shape_units must have one value per shape unit id")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.success.shape[0])

    @property
    def n_fitted(self) -> int:
        """Number of frames with a fit."""
        return int(self.success.sum())

    @property
    def reference_actions(self) -> np.ndarray:
        """(K,) the neutral reference of the action units, which animation subtracts.

        :attr:`neutral_actions` where the fit gave them; otherwise (files written before
        them, the paper method) the neutral frame's action units, 0 where not finite.
        """
        if self.neutral_actions is not None:
            return self.neutral_actions
        if not 0 <= self.neutral_frame < self.n_frames:
            return np.zeros(len(self.action_unit_ids))
        neutral = self.actions[self.neutral_frame]
        return np.where(np.isfinite(neutral), neutral, 0.0)

    @property
    def low_confidence(self) -> np.ndarray:
        """(n,) bool: fitted frames whose confidence is below the method's threshold."""
        return self.success & (np.asarray(self.confidence) < self.low_confidence_threshold)

    def normalised_residual(self) -> np.ndarray:
        """(n,) residual as a fraction of the outer-eye-corner distance."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.residual / self.eye_distance

    def action(self, unit: str) -> np.ndarray:
        """(n,) coefficients of one action unit by id."""
        key = "".join(unit.split()).upper()
        if key not in self.action_unit_ids:
            raise KeyError(f"no action unit {unit!r} in this performance; it has "
                           f"{', '.join(self.action_unit_ids)}")
        return self.actions[:, self.action_unit_ids.index(key)]

    # -- files -------------------------------------------------------------------------
    def frame_arrays(self, *, vertices: bool = True) -> dict[str, np.ndarray]:
        """The arrays of the document's ``frames``, by key, as the file holds them."""
        frames = {name: getattr(self, name) for name in _FRAME_ARRAYS}
        if self.depth_mm is not None:  # the file's third column of translation
            frames["translation"] = np.column_stack([self.translation, self.depth_mm])
        frames["confidence"] = np.asarray(self.confidence)
        if vertices and self.vertices_2d is not None:
            frames["vertices_2d"] = self.vertices_2d
        if self.gaze is not None:
            frames["gaze_deg"] = self.gaze
        if self.blendshapes is not None:
            frames["blendshapes"] = self.blendshapes
        return frames

    def to_dict(self, *, vertices: bool = True) -> dict:
        """The JSON document as Python objects (NaN as None)."""
        return self._document({k: _json_values(v) for k, v in
                               self.frame_arrays(vertices=vertices).items()})

    def _document(self, frames: object) -> dict:
        doc = {
            "format": PERFORMANCE_FORMAT,
            "source": portable_source(self.source),
            "model": dict(self.model),
            "method": self.method,
            "neutral_frame": int(self.neutral_frame),
            "neutral_frame_chosen": self.neutral_frame_chosen,
            "shape_units": {u: float(v) for u, v in zip(self.shape_unit_ids, self.shape_units,
                                                         strict=True)},
            "shape_unit_names": dict(zip(self.shape_unit_ids, self.shape_unit_names, strict=True)),
            "shape_units_fitted": list(self.shape_units_fitted),
            "action_units": list(self.action_unit_ids),
            "action_unit_names": dict(zip(self.action_unit_ids, self.action_unit_names,
                                          strict=True)),
            "frames": frames,
        }
        if self.neutral_actions is not None:
            doc["neutral_actions"] = dict(zip(self.action_unit_ids,
                                              _json_values(self.neutral_actions), strict=True))
        if self.neutrality:
            doc["neutrality"] = {r: n.to_dict() for r, n in self.neutrality.items()}
        doc["neutral_frames"] = list(self.neutral_frames or ())
        doc["low_confidence_threshold"] = self.low_confidence_threshold
        if self.camera is not None:
            doc["camera"] = self.camera.to_dict()
        if self.smoothing is not None:
            doc["smoothing"] = self.smoothing.to_dict()
        if self.blendshapes is not None:
            doc["blendshape_names"] = list(self.blendshape_names)
        doc.update({k: v for k, v in self.extra.items() if k not in doc})
        return doc

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``PERF.json`` (atomically)."""
        path = Path(path)
        # The frames are written a row at a time (a long video's rows as Python lists
        # would cost several times the arrays); the bytes are json.dump's of to_dict().
        text = json.dumps(self._document(_FRAMES_HERE), separators=(",", ":"),
                          allow_nan=False)
        head, tail = text.split(json.dumps(_FRAMES_HERE), 1)
        with atomic_output(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
            f.write(head)
            _write_frames(f, self.frame_arrays())
            f.write(tail + "\n")
        return path

    @classmethod
    def from_dict(cls, doc: dict, *, where: str = "<performance>") -> Performance:
        """Build a performance from its JSON document; see :meth:`load`."""
        if not isinstance(doc, dict) or doc.get("format") != PERFORMANCE_FORMAT:
            got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
            raise InputError(f"{where} is not a facemime performance (format {got!r}, "
                             f"expected {PERFORMANCE_FORMAT!r})")
        try:
            frames = doc["frames"]
            shape_ids = tuple(doc["shape_units"])
            action_ids = tuple(doc["action_units"])
            n = len(frames["success"])
            arrays = {name: np.array(frames[name], dtype=float if name != "success" else bool)
                      for name in _FRAME_ARRAYS}
            arrays["actions"] = arrays["actions"].reshape(n, len(action_ids))
            position = arrays["translation"].reshape(n, -1) if n else np.zeros((0, 2))
            depth = position[:, 2] if position.shape[1] >= 3 else None
            arrays["translation"] = position[:, :2]
            _check_fitted(arrays, where)
            confidence = frames.get("confidence")
            vertices = frames.get("vertices_2d")
            gaze = frames.get("gaze_deg")
            scores = frames.get("blendshapes")
            known = {"format", "source", "model", "method", "neutral_frame",
                     "neutral_frame_chosen", "shape_units", "shape_unit_names",
                     "shape_units_fitted", "action_units", "action_unit_names", "frames",
                     "neutral_actions", "neutrality", "neutral_frames",
                     "low_confidence_threshold", "camera", "smoothing", "blendshape_names"}
            reference = doc.get("neutral_actions")  # absent before: the neutral frame's
            if reference is not None:
                reference = np.array([np.nan if reference[u] is None else reference[u]
                                      for u in action_ids], dtype=float)
            return cls(
                source=dict(doc["source"]),
                model=dict(doc["model"]),
                method=str(doc["method"]),
                neutral_frame=int(doc["neutral_frame"]),
                neutral_frame_chosen=str(doc.get("neutral_frame_chosen", "given")),
                shape_unit_ids=shape_ids,
                shape_unit_names=tuple(doc["shape_unit_names"][u] for u in shape_ids),
                shape_units=np.array([doc["shape_units"][u] for u in shape_ids], dtype=float),
                shape_units_fitted=tuple(doc.get("shape_units_fitted", shape_ids)),
                action_unit_ids=action_ids,
                action_unit_names=tuple(doc["action_unit_names"][u] for u in action_ids),
                vertices_2d=None if vertices is None else np.array(vertices, dtype=float),
                extra={k: v for k, v in doc.items() if k not in known},
                confidence=None if confidence is None else np.array(
                    [np.nan if c is None else c for c in confidence], dtype=float),
                neutral_actions=reference,
                neutrality={r: RegionNeutrality.from_dict(v)
                            for r, v in doc.get("neutrality", {}).items()},
                gaze=None if gaze is None else np.array(
                    [[[np.nan if a is None else a for a in eye] for eye in row]
                     for row in gaze], dtype=float).reshape(n, 2, 2),
                depth_mm=depth,
                neutral_frames=doc.get("neutral_frames"),
                low_confidence_threshold=float(doc.get("low_confidence_threshold", 0.0)),
                smoothing=None if doc.get("smoothing") is None
                else SmoothingReport.from_dict(doc["smoothing"]),
                camera=None if doc.get("camera") is None else Camera.from_dict(doc["camera"]),
                blendshapes=None if scores is None else _nan_rows(scores, n),
                blendshape_names=tuple(doc.get("blendshape_names", ())) if scores is not None
                else (),
                **arrays,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{where} is not a valid facemime performance: {exc}") from exc

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Performance:
        """Read ``PERF.json``.

        Raises
        ------
        InputError
            If the file is missing, not JSON, or not a facemime performance.
        """
        path = Path(path)
        try:
            with open(path, encoding="utf-8") as f:
                doc = json.load(f)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"cannot read performance {str(path)!r}: {exc}") from exc
        return cls.from_dict(doc, where=repr(str(path)))
