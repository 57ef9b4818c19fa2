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

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import CalibrationError
from pickpoint.files import read_structured_file
from pickpoint.rgbd._parse import as_number, as_numbers, short

__all__ = [
    "MAX_TRANSLATION_M",
    "ORTHONORMAL_ATOL",
    "check_rigid_transform",
    "load_hand_eye",
    "realsense_extrinsics",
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
        value: a (4, 4) numeric array, or 4 rows of 4 numbers (ints, floats or numeric text
            such as PyYAML's ``"1e-3"``; booleans and other text are refused).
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
    T = _as_matrix(value, name)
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


def _as_matrix(value: Any, name: str) -> np.ndarray:
    """(4, 4) float64 from a numeric array or 4 rows of 4 numbers (numbers as in ``_parse``)."""
    expected = f"{name} must be a 4x4 homogeneous transform (4 rows of 4 numbers)"
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        if value.shape != (4, 4):
            raise CalibrationError(f"{expected}, got shape {value.shape}")
        return value.astype(np.float64)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, str | bytes):
        raise CalibrationError(
            f"{name} must be a 4x4 matrix of numbers, got the text {short(value)}"
        )
    expected = f"{name} must be a 4x4 homogeneous transform (4 rows of 4 numbers)"
    if not isinstance(value, Sequence):
        raise CalibrationError(f"{expected}, got {type(value).__name__} {short(value)}")
    rows = [r.tolist() if isinstance(r, np.ndarray) else r for r in value[:5]]
    for i, row in enumerate(rows):
        if isinstance(row, str | bytes) or not isinstance(row, Sequence):
            raise CalibrationError(f"{expected}; row {i} is {type(row).__name__} {short(row)}")
    if len(value) != 4:
        raise CalibrationError(f"{expected}, got {len(value)} rows")
    lengths = [len(r) for r in rows]
    if len(set(lengths)) > 1:
        raise CalibrationError(f"{expected}; its rows are ragged, with {lengths} entries")
    if lengths[0] != 4:
        raise CalibrationError(f"{expected}; its rows have {lengths[0]} entries")
    return np.array(
        [
            [as_number(v, f"{name}[{i}][{j}]") for j, v in enumerate(row)]
            for i, row in enumerate(rows)
        ],
        dtype=np.float64,
    )


def load_hand_eye(path: str | Path, key: str = "T_base_camera") -> np.ndarray:
    """Read and validate a hand-eye result (4x4, metres) from YAML/JSON.

    The file holds a bare 4x4 list, or a mapping with ``key`` (default ``T_base_camera``).
    ``.json`` files are read as JSON, everything else as YAML.

    Raises:
        FileFormatError: missing file, a directory, not UTF-8, not valid YAML/JSON.
        CalibrationError: empty, no such key, or the matrix fails :func:`check_rigid_transform`
            (the message names the file and the key).
    """
    data = read_structured_file(path, "hand-eye file")
    if isinstance(data, dict):
        if key not in data:
            found = ", ".join(repr(k) for k in list(data)[:5])
            raise CalibrationError(
                f"{path}: no field {key!r} (found {found or 'nothing'}); expected a 4x4 list or "
                f"a mapping with {key!r}"
            )
        data = data[key]
    if data is None:
        raise CalibrationError(f"{path}: {key} is empty; expected the 4x4 {key} in metres")
    return check_rigid_transform(data, f"{path}: {key}")


def realsense_extrinsics(data: Any, where: str = "depth_to_color") -> np.ndarray:
    """Validated (4, 4) from an ``rs2_extrinsics`` dict, e.g. a rig file's ``depth_to_color``.

    Args:
        data: ``{"rotation": [9 numbers], "translation": [3 numbers]}``; librealsense stores the
            rotation column-major, the translation in metres.
        where: the field's name in errors.
    """
    expected = "'rotation' (9 numbers, column-major) and 'translation' (3 numbers, metres)"
    if not isinstance(data, dict):
        raise CalibrationError(
            f"{where} must be a mapping with {expected}, got {type(data).__name__} {short(data)}"
        )
    for key in ("rotation", "translation"):
        if key not in data:
            raise CalibrationError(f"{where} is missing field {key!r}; expected {expected}")
    rot = data["rotation"]
    if isinstance(rot, list | tuple) and any(isinstance(r, list | tuple) for r in rot):
        raise CalibrationError(
            f"{where}.rotation must be a flat list of 9 numbers (column-major, as librealsense "
            f"writes it), got nested lists {short(rot)}"
        )
    rot9 = as_numbers(rot, f"{where}.rotation", 9)
    T = np.eye(4)
    T[:3, :3] = np.reshape(rot9, (3, 3)).T
    T[:3, 3] = as_numbers(data["translation"], f"{where}.translation", 3)
    return check_rigid_transform(T, where)
