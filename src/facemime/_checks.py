"""Checks of option values, shared by the library's option objects.

Each check returns the value (as the type it should be) or raises
:class:`~facemime.errors.OptionError` naming the option, so that the command line can
say its flag instead (``--max-faces must be a positive integer, got 0``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Collection

from .errors import OptionError

__all__ = ["positive_int", "at_most", "frame_rate", "frame_number", "positive_number",
           "finite_number", "one_of", "MIN_FPS", "MAX_FPS"]


def _integer(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def positive_int(value: object, option: str) -> int:
    """``value`` as an int, if it is an integer >= 1."""
    if not _integer(value) or int(value) < 1:  # type: ignore[call-overload]
        raise OptionError("{0} must be a positive integer, got {value!r}", option, value=value)
    return int(value)  # type: ignore[call-overload]


def at_most(value: int | float, limit: int | float, option: str, why: str) -> int | float:
    """``value``, if it is at most ``limit`` (``why``: what the limit protects)."""
    if value > limit:
        raise OptionError("{0} must be at most {limit} ({why}), got {value!r}", option,
                          limit=limit, why=why, value=value)
    return value


def frame_rate(value: object, option: str = "fps") -> float:
    """``value`` as frames per second: a number from :data:`MIN_FPS` to :data:`MAX_FPS`."""
    fps = positive_number(value, option)
    if not MIN_FPS <= fps <= MAX_FPS:
        raise OptionError("{0} must be from {low:g} to {high:g} frames per second, got "
                          "{value!r}", option, low=MIN_FPS, high=MAX_FPS, value=value)
    return fps


#: Frame rates facemime accepts: from a frame every 1000 s (a time-lapse) to 1000 a second.
MIN_FPS, MAX_FPS = 1e-3, 1000.0


def frame_number(value: object, option: str) -> int:
    """``value`` as an int, if it is a frame number (an integer >= 0)."""
    if not _integer(value) or int(value) < 0:  # type: ignore[call-overload]
        raise OptionError("{0} must be a frame number >= 0, got {value!r}", option, value=value)
    return int(value)  # type: ignore[call-overload]


def _real(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    return float(value)


def positive_number(value: object, option: str) -> float:
    """``value`` as a float, if it is a finite number > 0."""
    number = _real(value)
    if number is None or not math.isfinite(number) or number <= 0:
        raise OptionError("{0} must be a positive number, got {value!r}", option, value=value)
    return number


def finite_number(value: object, option: str) -> float:
    """``value`` as a float, if it is a finite number."""
    number = _real(value)
    if number is None or not math.isfinite(number):
        raise OptionError("{0} must be a finite number, got {value!r}", option, value=value)
    return number


def one_of(value: object, choices: Collection[str], option: str) -> str:
    """``value``, if it is one of ``choices``."""
    if value not in choices:
        raise OptionError("{0} must be one of {choices}, got {value!r}", option,
                          choices=", ".join(choices), value=value)
    return value  # type: ignore[return-value]
