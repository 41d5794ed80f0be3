"""The Python API's arguments checked at the door: by type and by range, before any compiled code
runs, each refusal one line naming the argument and what it must be.

Both errors are EplabError (the command line's one-line message and exit code 2) and also the
built-in exception a Python user expects: TypeError for a value of the wrong kind, ValueError for
one out of range.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

from eplab.errors import EplabError

SHOWN = 60  # characters of a bad value quoted in a message


class ArgumentTypeError(EplabError, TypeError):
    """An argument of the wrong kind (a string where a number goes, None, a list of lists ...)."""


class ArgumentValueError(EplabError, ValueError):
    """An argument of the right kind out of its range (negative, NaN, too large, a wrong shape)."""


def shown(value) -> str:
    """repr(value) on one line, shortened to SHOWN characters: a 5 MB value is not echoed whole."""
    text = " ".join(repr(value).split())
    return text if len(text) <= SHOWN else f"{text[: SHOWN - 7]} ...{text[-3:]}"


def real(name: str, value, *, positive: bool = False, at_most: float | None = None,
         below: float | None = None) -> float:
    """A finite real number (not a bool); positive, at most `at_most`, below `below` if asked."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ArgumentTypeError(f"{name} must be a number, got {shown(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise ArgumentValueError(f"{name} must be finite, got {value}")
    if positive and not value > 0:
        raise ArgumentValueError(f"{name} must be positive, got {value:g}")
    if at_most is not None and value > at_most:
        raise ArgumentValueError(f"{name} = {value:g} exceeds its bound {at_most:g}")
    if below is not None and not value < below:
        raise ArgumentValueError(f"{name} must be below {below:g}, got {value:g}")
    return value


def whole(name: str, value, *, at_least: int = 0, at_most: int) -> int:
    """A whole number (not a bool) within [at_least, at_most]."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ArgumentTypeError(f"{name} must be a whole number, got {shown(value)}")
    if not at_least <= value <= at_most:
        raise ArgumentValueError(f"{name} must be between {at_least} and {at_most}, got {value}")
    return int(value)


def rows(name: str, value, width: int, *, at_most: int) -> np.ndarray:
    """An (n, width) array of finite reals, 1 <= n <= at_most, from one row or a list of rows."""
    try:
        raw = np.asarray(value)
        numbers = raw.dtype.kind in "iuf" or (raw.dtype.kind == "O" and all(
            isinstance(v, Real) and not isinstance(v, bool) for v in raw.flat))  # fmt: skip
        array = raw.astype(float) if numbers else None
    except (TypeError, ValueError):  # ragged, or not numbers at all
        numbers = False
    if not numbers:
        raise ArgumentTypeError(f"{name} must be numbers: {width} per row, got {shown(value)}") from None
    if array.ndim == 1:
        array = array.reshape(1, -1)
    if array.ndim != 2 or array.shape[1] != width or not 1 <= array.shape[0] <= at_most:
        raise ArgumentValueError(f"{name} must have shape ({width},) or (n, {width}) with 1 <= n <= {at_most}, "
                                 f"got shape {np.shape(value)}")  # fmt: skip
    if not np.all(np.isfinite(array)):
        raise ArgumentValueError(f"{name} must be finite, got {shown(value)}")
    return array


def values(name: str, value, *, at_most: int) -> np.ndarray:
    """A list of at most `at_most` finite reals, perhaps empty."""
    if isinstance(value, (str, bytes)) or np.ndim(value) != 1:
        raise ArgumentTypeError(f"{name} must be a list of numbers, got {shown(value)}")
    if len(value) > at_most:
        raise ArgumentValueError(f"{name} holds {len(value)} values, more than {at_most}")
    if len(value) == 0:
        return np.empty(0)
    return rows(name, np.reshape(np.asarray(value, dtype=object), (-1, 1)), 1, at_most=max(at_most, 1))[:, 0]


def text(name: str, value) -> str:
    """A non-empty string."""
    if not isinstance(value, str):
        raise ArgumentTypeError(f"{name} must be a string, got {shown(value)}")
    if not value.strip():
        raise ArgumentValueError(f"{name} must not be empty")
    return value


def instance(name: str, value, kind: type | tuple, what: str):
    """value itself, if it is one of kind (`what` says which in the message)."""
    if not isinstance(value, kind):
        raise ArgumentTypeError(f"{name} must be {what}, got {shown(value)}")
    return value
