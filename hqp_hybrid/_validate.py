"""Argument checks shared by the configuration objects: each error names the argument."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hqp_hybrid import _kernels
from hqp_hybrid.errors import InvalidArgument, InvalidType


def number(value: Any, name: str) -> float:
    """``value`` as a float; :class:`InvalidType` when it is not a real number."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InvalidType(f"{name} must be a number, got {type(value).__name__}")
    return float(value)


def positive(value: Any, name: str, unit: str = "") -> float:
    """A finite number > 0."""
    x = number(value, name)
    if not (math.isfinite(x) and x > 0.0):
        raise InvalidArgument(f"{name} must be finite and > 0{unit and f' ({unit})'}, got {x}")
    return x


def nonnegative(value: Any, name: str, unit: str = "") -> float:
    """A finite number ≥ 0."""
    x = number(value, name)
    if not (math.isfinite(x) and x >= 0.0):
        raise InvalidArgument(f"{name} must be finite and >= 0{unit and f' ({unit})'}, got {x}")
    return x


def count(value: Any, name: str, minimum: int = 1) -> int:
    """An integer ≥ ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InvalidType(f"{name} must be an integer, got {type(value).__name__}")
    if value < minimum:
        raise InvalidArgument(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def finite(a: np.ndarray) -> bool:
    """Whether every entry of the float64 array ``a`` is finite.

    One compiled call (``cpp/kernels.cpp``): on the few entries of a tick's vectors, numpy's
    ``np.isfinite(a).all()`` (two calls and a reduction) or a pass over plain floats cost several
    times more."""
    return _kernels.all_finite(a)


def vector(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A float64 copy of ``value`` with ``shape`` (a caller's buffer reused later cannot change
    it); :class:`InvalidType` when it is not numeric, :class:`InvalidArgument` on a bad shape."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidType(f"{name} must be an array of numbers, got {value!r}") from None
    if arr.shape != shape:
        raise InvalidArgument(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def finite_vector(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """:func:`vector`, finite."""
    arr = vector(value, shape, name)
    if not np.isfinite(arr).all():
        raise InvalidArgument(f"{name} must be finite, got {arr}")
    return arr


def instance(value: Any, cls: type | tuple[type, ...], name: str) -> None:
    """:class:`InvalidType` unless ``value`` is an instance of ``cls``."""
    if not isinstance(value, cls):
        names = " or ".join(c.__name__ for c in (cls if isinstance(cls, tuple) else (cls,)))
        raise InvalidType(f"{name} must be a {names}, got {type(value).__name__}")


def choice(value: Any, valid: Any, name: str) -> None:
    """:class:`InvalidArgument` unless ``value`` is one of ``valid``."""
    if value not in valid:
        raise InvalidArgument(f"{name} must be one of {sorted(valid)}, got {value!r}")
