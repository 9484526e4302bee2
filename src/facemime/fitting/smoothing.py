"""Temporal smoothing of fitted channels: a One-Euro filter, causal or zero-lag.

Fitted pose and action units jitter from frame to frame with the landmarks. The
One-Euro filter (Casiez, Roussel and Vogel, CHI 2012) is a first-order low-pass whose
cutoff rises with the signal's speed: still stretches are smoothed hard, fast motion
(a blink, a lip closure) passes with little lag. Per step ``dt``::

    a(fc)   = 1 / (1 + 1 / (2 pi fc dt))
    dx_hat  = dx_hat + a(d_cutoff) (dx - dx_hat),       dx = (x - x_hat) / dt
    fc      = min_cutoff + beta |dx_hat|
    x_hat   = x_hat + a(fc) (x - x_hat)

:func:`one_euro` runs it forward, as live use must (causal: it lags a little).
:func:`zero_lag` is the offline smoother: the forward pass, then a backward pass over
its output (forward-backward filtering, as ``filtfilt``): the second pass's lag undoes
the first's, so where the cutoff is steady the result is zero-phase, smoothed twice,
with the speed-adaptive cutoff kept in each pass.

Every channel is filtered independently; a NaN (a frame with no face) ends a stretch
and the filter starts afresh after it. Parameters may differ per channel
(:func:`channel_parameters`, from ``data/smoothing.toml``): the values a channel is
filtered in are made comparable first (see :mod:`facemime.fitting` for the scaling).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from .._arrays import readonly
from ..data import DataError, as_number, as_table, as_text, check_keys, load_data

__all__ = ["MODES", "SmoothingParameters", "channel_parameters", "groups_from_data", "jitter",
           "one_euro", "smooth", "zero_lag"]

MODES = ("offline", "causal", "none")
_PARAMETERS = ("min_cutoff", "beta", "d_cutoff")


@dataclass(frozen=True, eq=False)
class SmoothingParameters:
    """One-Euro parameters of each channel.

    Attributes
    ----------
    min_cutoff : (C,) ndarray
        Cutoff frequency of a still signal, Hz.
    beta : (C,) ndarray
        Rise of the cutoff with speed, Hz per (channel unit per second).
    d_cutoff : (C,) ndarray
        Cutoff for the speed estimate, Hz.
    """

    min_cutoff: np.ndarray
    beta: np.ndarray
    d_cutoff: np.ndarray

    def __post_init__(self) -> None:
        for name in ("min_cutoff", "beta", "d_cutoff"):
            object.__setattr__(self, name, readonly(np.atleast_1d(getattr(self, name)),
                                                    np.float64))
        if np.any(self.min_cutoff <= 0) or np.any(self.d_cutoff <= 0) or np.any(self.beta < 0):
            raise ValueError("cutoffs must be > 0 and beta >= 0")


def groups_from_data(data: Mapping[str, Any], file: str = "smoothing.toml"
                     ) -> dict[str, tuple[float, float, float, tuple[str, ...]]]:
    """The smoothing groups of a file like ``data/smoothing.toml``.

    Returns
    -------
    dict
        Group name to ``(min_cutoff, beta, d_cutoff, channels)``, in the file's order.

    Raises
    ------
    DataError
        On a missing or unknown key, a value of the wrong type, no ``default`` group, or
        a channel in two groups.
    """
    check_keys(data, file, "", required=("groups",))
    groups: dict[str, tuple[float, float, float, tuple[str, ...]]] = {}
    seen: dict[str, str] = {}
    for name, group in as_table(data["groups"], file, "groups").items():
        key = f"groups.{name}"
        check_keys(as_table(group, file, key), file, key, required=_PARAMETERS,
                   optional=("channels",))
        channels = group.get("channels", [])
        if not isinstance(channels, list):
            raise DataError("must be an array of channel names", file=file,
                            key=f"{key}.channels")
        for i, channel in enumerate(channels):
            as_text(channel, file, f"{key}.channels[{i}]")
            if channel in seen:
                raise DataError(f"{channel} is in group {seen[channel]} too", file=file,
                                key=f"{key}.channels")
            seen[channel] = name
        fc, beta, dc = (as_number(group[k], file, f"{key}.{k}") for k in _PARAMETERS)
        groups[name] = (fc, beta, dc, tuple(channels))
    if "default" not in groups:
        raise DataError("lacks the default group", file=file, key="groups")
    return groups


@cache
def _groups() -> dict[str, tuple[float, float, float, tuple[str, ...]]]:
    return groups_from_data(load_data("smoothing"))


def channel_parameters(channels: tuple[str, ...] | list[str], *,
                       min_cutoff: float | None = None, beta: float | None = None
                       ) -> SmoothingParameters:
    """Parameters for named channels (``yaw``, ``tx``, ``AUV11``, ...) from the data file.

    A channel no group lists takes the ``default`` group's values; ``min_cutoff`` and
    ``beta`` given here override every channel's.
    """
    groups = _groups()
    by_channel = {c: g for g, (*_, members) in groups.items() for c in members}
    rows = [groups[by_channel.get(c, "default")][:3] for c in channels]
    fc, b, dc = (np.array(col, dtype=np.float64) for col in zip(*rows, strict=True))
    if min_cutoff is not None:
        fc[:] = min_cutoff
    if beta is not None:
        b[:] = beta
    return SmoothingParameters(fc, b, dc)


def _alpha(cutoff: np.ndarray, dt: np.ndarray | float) -> np.ndarray:
    return 1.0 / (1.0 + 1.0 / (2.0 * np.pi * cutoff * dt))


class OneEuro:
    """The causal One-Euro filter, one sample of every channel at a time (live use).

    Parameters
    ----------
    params : SmoothingParameters
        One value per channel (or one for all).
    channels : int
        C, the samples' length.

    ``step(x, t)`` gives what :func:`one_euro` gives for the same sequence: a NaN channel
    gives NaN and starts afresh at its next sample.
    """

    def __init__(self, params: SmoothingParameters, channels: int) -> None:
        self.fc0, self.beta, self.dcut = (np.broadcast_to(a, (channels,)).astype(np.float64)
                                          for a in (params.min_cutoff, params.beta,
                                                    params.d_cutoff))
        self.hat = np.full(channels, np.nan)
        self.dhat = np.zeros(channels)
        self.last: float | None = None

    def step(self, values: np.ndarray, time: float) -> np.ndarray:
        """(C,) the filtered sample at ``time`` (seconds, increasing)."""
        x = np.asarray(values, dtype=np.float64)
        ok = np.isfinite(x)
        if self.last is None:
            self.hat = np.where(ok, x, np.nan)
            self.last = float(time)
            return self.hat.copy()
        dt = max(float(time) - self.last, 1e-9)
        self.last = float(time)
        fresh = ok & ~np.isfinite(self.hat)  # first sample after a gap: start afresh
        run = ok & ~fresh
        dx = np.where(run, (x - np.where(run, self.hat, 0.0)) / dt, 0.0)
        self.dhat = np.where(run, self.dhat + _alpha(self.dcut, dt) * (dx - self.dhat), 0.0)
        a = _alpha(self.fc0 + self.beta * np.abs(self.dhat), dt)
        self.hat = np.where(run, self.hat + a * (x - self.hat), np.where(fresh, x, np.nan))
        return self.hat.copy()


def one_euro(values: np.ndarray, time: np.ndarray, params: SmoothingParameters
             ) -> np.ndarray:
    """Causal One-Euro filter of every channel.

    Parameters
    ----------
    values : (n, C) array_like
        Samples; NaN where a frame has none.
    time : (n,) array_like
        Seconds, increasing.
    params : SmoothingParameters
        One value per channel (or one for all).

    Returns
    -------
    (n, C) ndarray
        Filtered values, NaN where ``values`` is.
    """
    x = np.asarray(values, dtype=np.float64)
    t = np.asarray(time, dtype=np.float64)
    if x.ndim != 2 or t.shape != (len(x),):
        raise ValueError(f"values must be (n, C) and time (n,), got {x.shape} and {t.shape}")
    out = np.full_like(x, np.nan)
    f = OneEuro(params, x.shape[1])
    for i in range(len(x)):
        out[i] = f.step(x[i], t[i])
    return out


def zero_lag(values: np.ndarray, time: np.ndarray, params: SmoothingParameters
             ) -> np.ndarray:
    """Offline smoother: a One-Euro pass forward, then one backward over its output.

    Same parameters and result shape as :func:`one_euro`.
    """
    t = np.asarray(time, dtype=np.float64)
    forward = one_euro(values, t, params)
    if not len(t):
        return forward
    return one_euro(forward[::-1], t[-1] - t[::-1], params)[::-1]


def smooth(values: np.ndarray, time: np.ndarray, params: SmoothingParameters,
           mode: str = "offline") -> np.ndarray:
    """Smooth by ``mode``: ``offline`` (:func:`zero_lag`), ``causal`` (:func:`one_euro`)
    or ``none`` (a copy)."""
    if mode == "offline":
        return zero_lag(values, time, params)
    if mode == "causal":
        return one_euro(values, time, params)
    if mode == "none":
        return np.array(values, dtype=np.float64)
    raise ValueError(f"unknown smoothing mode {mode!r}; expected one of {', '.join(MODES)}")


def jitter(values: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """(C,) RMS frame-to-frame change of each channel, over consecutive valid frames.

    Parameters
    ----------
    values : (n, C) array_like
    frames : (n,) array_like of bool, optional
        Frames to count (default all); a change counts when both its frames do.
    """
    x = np.asarray(values, dtype=np.float64)
    keep = np.ones(len(x), bool) if frames is None else np.asarray(frames, bool)
    d = np.diff(x, axis=0)
    pair = keep[1:] & keep[:-1] & np.isfinite(d).all(axis=1)
    if not pair.any():
        return np.full(x.shape[1], np.nan)
    return np.sqrt((d[pair] ** 2).mean(axis=0))
