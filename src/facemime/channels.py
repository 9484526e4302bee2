"""ARKit's 52 blendshape channels and VRM 1.0's presets from a performance.

Rigs speak ARKit's 52 blendshapes (``eyeBlinkLeft`` .. ``tongueOut``) or VRM
expressions, not CANDIDE-3's units. This module turns a fit into them, frame by frame,
each weight in [0, 1], calibrated to the performance's own neutral:

``fit``
    From the fitted action units, relative to their neutral reference
    (:attr:`~facemime.performance.Performance.reference_actions`), through the mapping
    ``data/arkit.toml`` (a row a channel, saying why: the FACS number in each CANDIDE
    unit's name is the bridge), and from the gaze fit for the ``eyeLook*`` channels.
    Channels nothing fitted moves (``cheekPuff``, ``tongueOut``, ..) are 0.
``mediapipe``
    MediaPipe's own scores of the tracked video, smoothed as the fit's channels are
    (:mod:`facemime.fitting.smoothing`). MediaPipe has no
    ``tongueOut``: 0.
``blend``
    Each channel from the source the mapping says is better: the fit where it has
    terms, MediaPipe where the fit has none.

Both are calibrated to the performance's neutral, as a live tracker calibrates on a
neutral face (:func:`calibrate`): MediaPipe's scores famously never rest at 0, and nor
does a fit; the neutral frames give 0 on every channel. Left and right are the
subject's own, as in ARKit and MediaPipe. Frames without a face
are NaN; :meth:`Channels.filled` holds and eases over them as animation does.

:func:`vrm_expressions` makes VRM 1.0's presets (``aa ih ou ee oh``, the blinks, five
emotions, four gaze directions) from the ARKit channels through ``data/vrm.toml``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache, cached_property, lru_cache
from typing import Any

import numpy as np

from .data import as_number, as_table, as_text, check_keys, load_data
from .errors import DataError, UsageError
from .performance import Performance
from .performance.series import conjugate_gaze, fill_missing, rest_gaze

__all__ = ["ARKIT_NAMES", "VRM_PRESETS", "CHANNEL_SOURCES", "Channels", "ChannelMap",
           "load_channel_map", "arkit_channels", "calibrate", "channel_rests", "apply_rests",
           "raw_fit_channels", "performance_raw_channels", "smoothed_scores",
           "scores_in_arkit_order", "fit_channels", "mediapipe_channels", "vrm_expressions",
           "load_vrm_map", "VrmMap"]

#: Where the channels come from: ``--channels``.
CHANNEL_SOURCES = ("fit", "mediapipe", "blend")


@dataclass(frozen=True)
class GazeRow:
    """One ``eyeLook*`` channel: ``sign * angle / full_deg`` of one eye, clipped."""

    eye: int  # 0: the subject's left, as Performance.gaze
    angle: int  # 0: yaw, 1: pitch
    sign: float
    full_deg: float


@dataclass(frozen=True)
class ChannelMap:
    """The mapping of ``data/arkit.toml``: the fit's units and gaze to ARKit's channels.

    Attributes
    ----------
    names : tuple of str, length 52
        ARKit's names in Apple's order.
    terms : dict
        Channel name to ``{unit id: coefficient}`` (per unit of the CANDIDE coefficient).
    gaze : dict
        Channel name to its :class:`GazeRow`.
    unsupported : dict
        Channel name to why the fit does not move it.
    why : dict
        Channel name to why its row exists.
    """

    names: tuple[str, ...]
    terms: Mapping[str, Mapping[str, float]]
    gaze: Mapping[str, GazeRow]
    unsupported: Mapping[str, str]
    why: Mapping[str, str]

    def weights(self, unit_ids: tuple[str, ...]) -> np.ndarray:
        """(52, K) the coefficients of each channel on the units ``unit_ids`` (0 for the
        units a channel does not use and those the performance lacks)."""
        out = np.zeros((len(self.names), len(unit_ids)))
        index = {u: k for k, u in enumerate(unit_ids)}
        for c, name in enumerate(self.names):
            for unit, coefficient in self.terms.get(name, {}).items():
                if unit in index:
                    out[c, index[unit]] = coefficient
        return out

    @cached_property
    def gaze_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The ``eyeLook*`` rows as arrays: each one's channel index, eye, angle, and
        ``sign / full_deg`` (made once a map: the live loop asks every frame)."""
        rows = list(self.gaze.items())
        return (np.array([self.names.index(n) for n, _ in rows], dtype=np.int64),
                np.array([r.eye for _, r in rows], dtype=np.int64),
                np.array([r.angle for _, r in rows], dtype=np.int64),
                np.array([r.sign / r.full_deg for _, r in rows]))

    def fitted(self) -> np.ndarray:
        """(52,) bool: channels the fit moves (terms or gaze)."""
        return np.array([n in self.terms or n in self.gaze for n in self.names])


_EYES = {"left": 0, "right": 1}
_ANGLES = {"yaw": 0, "pitch": 1}


def _choice(value: Any, options: Mapping[str, int], file: str, key: str) -> int:
    text = as_text(value, file, key)
    if text not in options:
        raise DataError(f"must be one of {', '.join(options)}, got {text!r}", file=file,
                        key=key)
    return options[text]


def channel_map_from_data(data: Mapping[str, Any], file: str = "arkit.toml") -> ChannelMap:
    """A :class:`ChannelMap` from the tables of a file like ``data/arkit.toml``.

    Raises
    ------
    DataError
        Naming the key at fault: a missing or unknown key, a value of the wrong type, a
        channel in two tables or in none, a name not among ``names``.
    """
    check_keys(data, file, "", required=("names", "fit", "gaze", "unsupported"))
    names = data["names"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise DataError("must be an array of strings", file=file, key="names")
    if len(set(names)) != len(names):
        raise DataError("has a name twice", file=file, key="names")
    terms: dict[str, dict[str, float]] = {}
    why: dict[str, str] = {}
    for name, row in as_table(data["fit"], file, "fit").items():
        key = f"fit.{name}"
        check_keys(as_table(row, file, key), file, key, required=("terms", "why"))
        terms[name] = {u: as_number(v, file, f"{key}.terms.{u}")
                       for u, v in as_table(row["terms"], file, f"{key}.terms").items()}
        why[name] = as_text(row["why"], file, f"{key}.why")
    gaze: dict[str, GazeRow] = {}
    for name, row in as_table(data["gaze"], file, "gaze").items():
        key = f"gaze.{name}"
        check_keys(as_table(row, file, key), file, key,
                   required=("eye", "angle", "sign", "full_deg", "why"))
        full = as_number(row["full_deg"], file, f"{key}.full_deg")
        if not full > 0:
            raise DataError(f"must be > 0, got {full}", file=file, key=f"{key}.full_deg")
        gaze[name] = GazeRow(_choice(row["eye"], _EYES, file, f"{key}.eye"),
                             _choice(row["angle"], _ANGLES, file, f"{key}.angle"),
                             float(np.sign(as_number(row["sign"], file, f"{key}.sign"))), full)
        why[name] = as_text(row["why"], file, f"{key}.why")
    unsupported = {name: as_text(text, file, f"unsupported.{name}")
                   for name, text in as_table(data["unsupported"], file, "unsupported").items()}
    why.update(unsupported)
    for table, rows in (("fit", terms), ("gaze", gaze), ("unsupported", unsupported)):
        for name in rows:
            if name not in names:
                raise DataError(f"{name!r} is not one of the names", file=file,
                                key=f"{table}.{name}")
    counts = {n: (n in terms) + (n in gaze) + (n in unsupported) for n in names}
    for name, count in counts.items():
        if count != 1:
            raise DataError(f"channel {name!r} is in {count} of fit, gaze and unsupported "
                            "(each channel must be in one)", file=file, key="names")
    return ChannelMap(names=tuple(names), terms=terms, gaze=gaze, unsupported=unsupported,
                      why=why)


@cache
def load_channel_map() -> ChannelMap:
    """The shipped mapping, ``data/arkit.toml``."""
    return channel_map_from_data(load_data("arkit"))


#: ARKit's 52 blendshape names, in Apple's order.
ARKIT_NAMES: tuple[str, ...] = load_channel_map().names


@dataclass(frozen=True)
class Channels:
    """Named weights per frame: ARKit's channels, or VRM's presets.

    Attributes
    ----------
    names : tuple of str, length C
    values : (n, C) ndarray
        Weights in [0, 1]; NaN on frames without a face.
    time : (n,) ndarray
        Seconds, as the performance's.
    success : (n,) ndarray of bool
        Frames with a face.
    sources : tuple of str, length C
        Where each channel came from: ``fit``, ``mediapipe`` or ``none`` (nothing moves
        it: 0), or ``vrm`` for presets.
    """

    names: tuple[str, ...]
    values: np.ndarray
    time: np.ndarray
    success: np.ndarray
    sources: tuple[str, ...]

    def __post_init__(self) -> None:
        n = len(self.time)
        if self.values.shape != (n, len(self.names)) or len(self.sources) != len(self.names):
            raise ValueError(f"values must be (n, C) = {(n, len(self.names))} with a source a "
                             f"channel, got {self.values.shape} and {len(self.sources)}")

    def channel(self, name: str) -> np.ndarray:
        """(n,) one channel by name."""
        if name not in self.names:
            raise KeyError(f"no channel {name!r}; there are {', '.join(self.names)}")
        return self.values[:, self.names.index(name)]

    def filled(self) -> np.ndarray:
        """(n, C) the values with frames without a face held a second and eased back to 0
        (:func:`~facemime.performance.series.fill_missing`), as animation fills them."""
        ok = self.success & np.isfinite(self.values).all(axis=1)
        if not ok.any():
            return np.zeros_like(self.values)
        return np.clip(fill_missing(self.values, ok, self.time), 0.0, 1.0)


def raw_fit_channels(relative: np.ndarray, unit_ids: tuple[str, ...],
                     gaze: np.ndarray | None, table: ChannelMap | None = None, *,
                     weights: np.ndarray | None = None) -> np.ndarray:
    """(n, 52) the fit's channels before calibration: the map's sums, clipped to [0, 1].

    Parameters
    ----------
    relative : (n, K) array_like
        Action units less their neutral reference (NaN reads as 0).
    unit_ids : tuple of str, length K
    gaze : (n, 2, 2) array_like or None
        Each eye's gaze relative to its rest, degrees (:attr:`Performance.gaze` less
        :func:`~facemime.performance.series.rest_gaze`).
    table : ChannelMap, optional
    weights : (52, K) array_like, optional
        ``table.weights(unit_ids)``, computed once by a caller that calls often.
    """
    table = table or load_channel_map()
    weights = table.weights(tuple(unit_ids)) if weights is None else weights
    values = np.clip(np.nan_to_num(np.asarray(relative, dtype=np.float64)) @ weights.T, 0, 1)
    if gaze is not None:
        column, eye, angle, per_degree = table.gaze_columns
        g = np.asarray(gaze, dtype=np.float64)
        values[:, column] = np.nan_to_num(np.clip(g[:, eye, angle] * per_degree, 0, 1))
    return values



def fit_channels(performance: Performance, table: ChannelMap | None = None) -> np.ndarray:
    """(n, 52) ARKit's channels from the fitted action units and gaze (``data/arkit.toml``).

    Each is ``sum_k c_k (alpha_k - reference_k)`` over its terms, clipped to [0, 1];
    the ``eyeLook*`` channels are the gaze relative to its rest over ``full_deg``; then
    each is calibrated to the neutral (:func:`calibrate`). Units the performance lacks
    (the paper method fits six) add nothing; so does a missing gaze. NaN on frames
    without a face.
    """
    table = table or load_channel_map()
    return calibrate(performance_raw_channels(performance, table), performance, table.names)


def performance_raw_channels(performance: Performance, table: ChannelMap | None = None
                             ) -> np.ndarray:
    """(n, 52) a performance's fit channels before calibration (:func:`raw_fit_channels`
    of its units less their reference and its gaze less its rest, the two eyes turned
    together: :func:`~facemime.performance.series.conjugate_gaze`); NaN on frames
    without a face."""
    gaze = None if performance.gaze is None else conjugate_gaze(
        performance.gaze - rest_gaze(performance), performance.rotation)
    values = raw_fit_channels(performance.actions - performance.reference_actions,
                              performance.action_unit_ids, gaze, table)
    values[~performance.success] = np.nan
    return values


#: Without a neutral frame with a face, a channel's rest is this percentile of its frames.
FALLBACK_PERCENTILE = 10.0
#: The most a channel may show on the neutral frames and still be calibrated away.
MAX_REST = 0.9


def channel_rests(values: np.ndarray, performance: Performance, names: tuple[str, ...]
                  ) -> np.ndarray:
    """(C,) each channel's rest: its most over the performance's neutral frames (its
    neutral frame where it lists none) and the frames where its region of the face rests
    (``Performance.neutrality``; regions as ``data/neutral_regions.toml`` names
    MediaPipe's scores), at most :data:`MAX_REST`; where none of them has a face, the
    :data:`FALLBACK_PERCENTILE` th percentile of its frames.

    Parameters
    ----------
    values : (n, C) array_like
        Raw weights of the performance's frames, NaN on frames without a face.
    performance : Performance
    names : tuple of str, length C
    """
    values = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(values).all(axis=1)
    rests = np.zeros(values.shape[1])
    if not ok.any():
        return rests
    neutral = _usable(performance, performance.neutral_frames or (performance.neutral_frame,))
    for c, region in enumerate(_score_regions(names)):
        found = performance.neutrality.get(region) if region else None
        frames = sorted(set(neutral) | set(_usable(performance, found.frames if found else ())))
        frames = [f for f in frames if ok[f]]
        rest = (np.max(values[frames, c]) if frames  # else the clip's usual low
                else np.percentile(values[ok, c], FALLBACK_PERCENTILE))
        rests[c] = float(np.clip(rest, 0.0, MAX_REST))
    return rests


def apply_rests(values: np.ndarray, rests: np.ndarray) -> np.ndarray:
    """``(v - r) / (1 - r)`` clipped to [0, 1], each channel ``v`` by its rest ``r``; NaN
    stays NaN."""
    rests = np.asarray(rests, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.clip((np.asarray(values, dtype=np.float64) - rests) / (1.0 - rests), 0, 1)


def calibrate(values: np.ndarray, performance: Performance, names: tuple[str, ...]
              ) -> np.ndarray:
    """(n, C) channels whose neutral is 0: :func:`apply_rests` of :func:`channel_rests`.

    So the neutral frames give 0 on every channel and 1 stays 1, as a live tracker's
    calibration on a neutral face does.

    Parameters
    ----------
    values : (n, C) array_like
        Raw weights, NaN on frames without a face.
    performance : Performance
    names : tuple of str, length C
    """
    return apply_rests(values, channel_rests(values, performance, names))


def _usable(performance: Performance, frames) -> list[int]:
    return [int(f) for f in frames if 0 <= f < performance.n_frames and performance.success[f]]


def _score_regions(names: tuple[str, ...]) -> list[str | None]:
    """The face region (``data/neutral_regions.toml``) of each MediaPipe score."""
    from .fitting.neutral import load_region_table

    regions = load_region_table()
    out = []
    for name in names:
        rule = regions.rule(name)
        out.append(None if rule is None else rule[0])
    return out


def mediapipe_channels(performance: Performance, *, smoothing: str = "offline"
                       ) -> np.ndarray:
    """(n, 52) MediaPipe's scores as ARKit's channels, calibrated to the neutral.

    The scores are smoothed with the One-Euro filter of :mod:`~facemime.fitting.smoothing`
    (``smoothing``: ``offline``, ``causal`` or ``none``), then calibrated to the neutral
    (:func:`calibrate`). NaN on frames without a face; 0 for the channels MediaPipe does
    not score (``tongueOut``).

    Raises
    ------
    UsageError
        If the performance has no MediaPipe scores (a fit of points, or a file written
        before facemime kept them: fit the video again).
    """
    return calibrate(smoothed_scores(performance, smoothing=smoothing), performance,
                     ARKIT_NAMES)


def smoothed_scores(performance: Performance, *, smoothing: str = "offline") -> np.ndarray:
    """(n, 52) MediaPipe's scores in ARKit's order, smoothed, before calibration (0 for
    ``tongueOut``, NaN on frames without a face); see :func:`mediapipe_channels`."""
    from .fitting.smoothing import channel_parameters, smooth

    if performance.blendshapes is None:
        raise UsageError("this performance has no MediaPipe scores (fitted from points, or "
                         "written by an older facemime): fit the video again, or use "
                         "--channels fit")
    scores = scores_in_arkit_order(performance.blendshapes, performance.blendshape_names)
    ok = performance.success & np.isfinite(scores).all(axis=1)
    scores[~ok] = np.nan
    if smoothing != "none" and ok.sum() > 1:
        scores[ok] = smooth(scores[ok], performance.time[ok],
                            channel_parameters(["score"] * len(ARKIT_NAMES)), smoothing)
    return np.clip(scores, 0.0, 1.0)


def scores_in_arkit_order(scores: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(n, 52) MediaPipe's scores (n, B) named ``names``, in ARKit's order (0 where a name
    is missing: MediaPipe has no ``tongueOut``).

    Raises
    ------
    UsageError
        If no name is ARKit's.
    """
    index = _arkit_index(tuple(names))
    table = np.asarray(scores, dtype=np.float64).reshape(-1, len(names))
    out = np.zeros((len(table), len(ARKIT_NAMES)))
    found = index >= 0
    out[:, found] = table[:, index[found]]
    return out


@lru_cache(maxsize=8)
def _arkit_index(names: tuple[str, ...]) -> np.ndarray:
    """(52,) where each of ARKit's names is among ``names`` (-1 where it is not).

    Raises
    ------
    UsageError
        If none is.
    """
    if not any(n in names for n in ARKIT_NAMES):
        raise UsageError("the performance's scores are not ARKit's blendshapes")
    index = np.array([names.index(n) if n in names else -1 for n in ARKIT_NAMES], np.int64)
    index.setflags(write=False)
    return index


def arkit_channels(performance: Performance, source: str = "fit", *,
                   table: ChannelMap | None = None) -> Channels:
    """ARKit's 52 channels of a performance from ``source``.

    Parameters
    ----------
    performance : Performance
    source : {'fit', 'mediapipe', 'blend'}
        See the module's documentation.
    table : ChannelMap, optional
        Default ``data/arkit.toml``.

    Returns
    -------
    Channels

    Raises
    ------
    UsageError
        For an unknown source, or ``mediapipe`` without scores (``blend`` then takes the
        fit alone).
    """
    if source not in CHANNEL_SOURCES:
        raise UsageError(f"unknown channel source {source!r}; expected one of "
                         f"{', '.join(CHANNEL_SOURCES)}")
    table = table or load_channel_map()
    fitted = table.fitted()
    sources = np.where(fitted, "fit", "none").astype(object)
    if source == "mediapipe":
        values = mediapipe_channels(performance)
        sources[:] = "mediapipe"
    else:
        values = fit_channels(performance, table)
        if source == "blend" and performance.blendshapes is not None:
            values[:, ~fitted] = mediapipe_channels(performance)[:, ~fitted]
            sources[~fitted] = "mediapipe"
    return Channels(names=table.names, values=values, time=np.asarray(performance.time),
                    success=np.asarray(performance.success), sources=tuple(sources.tolist()))


# -- VRM 1.0 ------------------------------------------------------------------------
@dataclass(frozen=True)
class VrmRow:
    """One preset: a weighted ``sum``, the ``min`` of channels, or a channel less a
    preset (``rest``)."""

    kind: str  # "sum", "min" or "rest"
    weights: Mapping[str, float]  # sum: ARKit name to weight; min, rest: names, 1.0
    preset: str = ""  # rest: the preset subtracted
    why: str = ""


@dataclass(frozen=True)
class VrmMap:
    """The presets of ``data/vrm.toml``, in VRM's order."""

    rows: Mapping[str, VrmRow]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.rows)

    def __len__(self) -> int:
        return len(self.rows)


def vrm_map_from_data(data: Mapping[str, Any], file: str = "vrm.toml") -> VrmMap:
    """A :class:`VrmMap` from a file like ``data/vrm.toml``.

    Raises
    ------
    DataError
        For a malformed row, an ARKit name that is not one, or a ``rest`` of a preset
        not defined before it.
    """
    rows: dict[str, VrmRow] = {}
    for name, row in data.items():
        key = name
        row = as_table(row, file, key)
        why = as_text(row.get("why"), file, f"{key}.why")
        if "sum" in row:
            check_keys(row, file, key, required=("sum", "why"))
            weights = {c: as_number(w, file, f"{key}.sum.{c}")
                       for c, w in as_table(row["sum"], file, f"{key}.sum").items()}
            made = VrmRow("sum", weights, why=why)
        elif "min" in row:
            check_keys(row, file, key, required=("min", "why"))
            listed = row["min"]
            if not isinstance(listed, list) or not listed:
                raise DataError("must be a non-empty array of names", file=file,
                                key=f"{key}.min")
            made = VrmRow("min", {as_text(c, file, f"{key}.min"): 1.0 for c in listed},
                          why=why)
        else:
            check_keys(row, file, key, required=("rest", "of", "why"))
            preset = as_text(row["rest"], file, f"{key}.rest")
            if preset not in rows:
                raise DataError(f"{preset!r} is not a preset defined above", file=file,
                                key=f"{key}.rest")
            made = VrmRow("rest", {as_text(row["of"], file, f"{key}.of"): 1.0},
                          preset=preset, why=why)
        for channel in made.weights:
            if channel not in ARKIT_NAMES:
                raise DataError(f"{channel!r} is not an ARKit channel", file=file, key=key)
        rows[name] = made
    return VrmMap(rows)


@cache
def load_vrm_map() -> VrmMap:
    """The shipped presets, ``data/vrm.toml``."""
    return vrm_map_from_data(load_data("vrm"))


#: VRM 1.0's preset expressions facemime drives, in VRM's order (``neutral``, the face
#: at rest, is 0 always and left out).
VRM_PRESETS: tuple[str, ...] = load_vrm_map().names


def vrm_expressions(arkit: Channels, table: VrmMap | None = None) -> Channels:
    """VRM 1.0's presets from ARKit's channels (``data/vrm.toml``).

    Parameters
    ----------
    arkit : Channels
        ARKit's 52 (:func:`arkit_channels`).
    table : VrmMap, optional

    Returns
    -------
    Channels
        The presets of ``table``, weights in [0, 1], NaN where ``arkit`` is.
    """
    table = table or load_vrm_map()
    out: dict[str, np.ndarray] = {}
    for name, row in table.rows.items():
        columns = np.column_stack([arkit.channel(c) for c in row.weights])
        if row.kind == "sum":
            value = columns @ np.array(list(row.weights.values()))
        elif row.kind == "min":
            value = columns.min(axis=1)
        else:
            value = columns[:, 0] - out[row.preset]
        out[name] = np.clip(value, 0.0, 1.0)
    return dataclasses.replace(arkit, names=tuple(out), values=np.column_stack(list(out.values())),
                               sources=("vrm",) * len(out))
