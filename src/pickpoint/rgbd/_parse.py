"""Strict readers of calibration files (rig, CameraInfo, RealSense, hand-eye) and their numbers.

One policy for every numeric field a user writes:

* ints and floats (Python or NumPy) are numbers; ``bool`` is not (YAML reads ``yes`` as True);
* text is a number only when it is a plain numeric literal: PyYAML (YAML 1.1) reads ``1e-3``
  and ``5e2`` as text, so ``"1e-3"`` is taken as 0.001; ``"abc"`` is refused;
* anything else (``None``, mappings, dates, lists where a number belongs) is refused.

Every refusal is a :class:`~pickpoint.errors.CalibrationError` naming the field and the value.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

from pickpoint.errors import CalibrationError

__all__ = ["as_number", "as_numbers", "short"]


def short(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to ``limit`` characters, for error messages."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def as_number(value: Any, field: str) -> float:
    """``value`` as a float (may be NaN/inf: range checks are the caller's), else raise.

    Args:
        value: int, float, NumPy number, or numeric text (see the module docstring).
        field: the field's name in the error, e.g. ``"color.fx"``.
    """
    if isinstance(value, bool | np.bool_):
        raise CalibrationError(f"{field} must be a number, got the boolean {value!r}")
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            raise CalibrationError(
                f"{field} must be a number, got the text {short(value)}"
            ) from None
    if isinstance(value, numbers.Real):
        try:
            return float(value)
        except (OverflowError, ValueError, TypeError):
            raise CalibrationError(f"{field} is too large for a float: {short(value)}") from None
    raise CalibrationError(f"{field} must be a number, got {type(value).__name__} {short(value)}")


def as_numbers(value: Any, field: str, length: int | None = None) -> tuple[float, ...]:
    """A flat list of numbers (``None`` = empty) as a tuple of floats, else raise.

    Args:
        value: list/tuple/1-D array of numbers, or ``None``.
        field: the field's name in the error.
        length: required number of entries, or ``None`` for any.
    """
    if value is None:
        value = ()
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise CalibrationError(
            f"{field} must be a list of numbers, got {type(value).__name__} {short(value)}"
        )
    if length is not None and len(value) != length:
        raise CalibrationError(f"{field} must hold {length} numbers, got {len(value)}")
    return tuple(as_number(v, f"{field}[{i}]") for i, v in enumerate(value))
