"""Argument checks and JSON conversion shared across the package (messages name field and value)."""

from __future__ import annotations

import numbers

import numpy as np

from pathlib import Path

from .errors import InputError


def positive_int(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        if isinstance(value, (float, np.floating)) and np.isfinite(value) and float(value).is_integer():
            value = int(value)
        else:
            raise InputError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    value = int(value)
    if value < minimum:
        raise InputError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return value


def _finite(name: str, value, positive: bool) -> float:
    what = "a positive finite number" if positive else "a finite number"
    if isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name}: must be {what}, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be {what}, got {value!r}") from None
    if not np.isfinite(v) or (positive and v <= 0.0):
        raise InputError(f"{name}: must be {what}, got {value!r}")
    return v


def positive_float(name: str, value) -> float:
    return _finite(name, value, positive=True)


def finite_float(name: str, value) -> float:
    return _finite(name, value, positive=False)


def seed_value(name: str, value):
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)) or int(value) < 0:
        raise InputError(f"{name}: must be None or a non-negative integer, got {value!r}")
    return int(value)


def jsonable(x, strict: bool = False):
    """A JSON-serialisable copy of x: numpy scalars/arrays to Python, paths to str, NaN/inf to None.

    strict: raise InputError for values of other types (else they pass through).
    """
    if isinstance(x, dict):
        return {str(k): jsonable(v, strict) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v, strict) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist(), strict)
    if isinstance(x, np.generic):
        return jsonable(x.item(), strict)
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if strict and not (x is None or isinstance(x, (bool, int, float, str))):
        raise InputError(f"meta: value {x!r} of type {type(x).__name__} cannot be stored as JSON")
    return x
