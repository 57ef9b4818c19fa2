"""Validation of user-supplied rigid transforms and the hand-eye file (docs/trust.md).

Every 4x4 transform that enters pickpoint from a user - the hand-eye result ``T_base_camera``,
a rig's ``T_color_depth``, an API argument - goes through :func:`check_rigid_transform`. A
transform that is not a rigid motion in metres does not fail loudly later: a scaled or
mirrored rotation doubles or mirrors every target in the base frame, a NaN turns it into
``null``, and millimetres given where metres are expected put the robot's target 500 m away.
So all of that is refused up front, with the field name and what was expected.

Tolerances (documented in docs/trust.md):

* rotation block orthonormal: ``max |R R^T - I| <= ORTHONORMAL_ATOL`` (1e-4, which accepts
  rotations written with 5-6 significant digits, as calibration tools print them);
* proper: ``det R`` within ``ORTHONORMAL_ATOL`` of +1 (a mirror has ``det R = -1``);
* last row exactly-ish ``[0, 0, 0, 1]`` (``atol`` 1e-9);
* translation norm <= ``MAX_TRANSLATION_M`` (5 m): a harvesting robot's camera is within reach
  of its base, and a hand-eye translation in millimetres is typically 50-1000, far beyond it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import CalibrationError

__all__ = [
    "MAX_TRANSLATION_M",
    "ORTHONORMAL_ATOL",
    "check_rigid_transform",
    "load_hand_eye",
]

#: Largest accepted translation of a user transform, metres.
MAX_TRANSLATION_M = 5.0
#: Tolerance on ``R R^T = I`` and ``det R = 1`` (absolute, per element).
ORTHONORMAL_ATOL = 1e-4


def check_rigid_transform(
    value: Any,
    name: str = "transform",
    max_translation_m: float | None = MAX_TRANSLATION_M,
    atol: float = ORTHONORMAL_ATOL,
) -> np.ndarray:
    """Return ``value`` as a validated (4, 4) float64 rigid transform in metres.

    Args:
        value: anything ``np.asarray`` turns into a 4x4 array of numbers.
        name: what the transform is called in the error (e.g. ``"rig.yaml: T_color_depth"``).
        max_translation_m: largest accepted ``|t|``; ``None`` disables the bound.
        atol: tolerance of the orthonormality and determinant checks.

    Raises:
        CalibrationError: not numeric, not 4x4, non-finite, last row not ``[0, 0, 0, 1]``,
            rotation not orthonormal (scaled, sheared), determinant -1 (mirrored), or
            translation beyond ``max_translation_m`` ("millimetres given where metres are
            expected?").

    Example:
        >>> T = check_rigid_transform([[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        >>> T.shape, float(T[0, 3])
        ((4, 4), 0.1)
    """
    if isinstance(value, str | bytes):
        raise CalibrationError(f"{name} must be a 4x4 matrix of numbers, got the text {value!r}")
    try:
        T = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(
            f"{name} must be a 4x4 matrix of numbers (rows of equal length), got {value!r:.200}"
        ) from None
    if T.shape != (4, 4):
        raise CalibrationError(f"{name} must be a 4x4 homogeneous transform, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise CalibrationError(f"{name} contains NaN or inf: {T.tolist()}")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=1e-9):
        raise CalibrationError(f"{name} last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    dev = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if dev > atol:
        raise CalibrationError(
            f"{name} rotation block is not orthonormal (max |R R^T - I| = {dev:.3g} > {atol:g}): "
            "a rigid transform has no scale or shear"
        )
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > atol:
        raise CalibrationError(
            f"{name} rotation block has determinant {det:.4f}, expected +1 "
            "(a determinant of -1 is a mirror, not a rotation)"
        )
    t = float(np.linalg.norm(T[:3, 3]))
    if max_translation_m is not None and t > max_translation_m:
        raise CalibrationError(
            f"{name} translation is {t:.3f} m, more than {max_translation_m:g} m: millimetres "
            "given where metres are expected?"
        )
    return T


def load_hand_eye(path: str | Path, key: str = "T_base_camera") -> np.ndarray:
    """Read and validate a hand-eye result (4x4, metres) from YAML/JSON.

    The file holds a bare 4x4 list, or a mapping with ``key`` (default ``T_base_camera``).

    Raises:
        FileFormatError: missing or unparsable file. CalibrationError: no such key, or the
        matrix fails :func:`check_rigid_transform` (the message names the file).
    """
    from pickpoint.files import read_yaml

    data = read_yaml(path, "hand-eye file")
    if isinstance(data, dict):
        if key not in data:
            raise CalibrationError(
                f"{path}: no field {key!r}; expected a 4x4 list or a mapping with {key!r}"
            )
        data = data[key]
    if data is None:
        raise CalibrationError(f"{path}: empty; expected the 4x4 {key} in metres")
    return check_rigid_transform(data, f"{path}: {key}")
