"""The result of a hand-eye calibration, and transform comparisons (seed 002 §2.3).

:class:`HandEyeResult` is what every solver of :mod:`pickpoint.robot.calibration.hand_eye` (the
five OpenCV methods) and :mod:`pickpoint.robot.calibration.nine_point` (the section's 9-point
method) returns: ``T_gripper_camera`` with its residuals, a JSON/YAML form, and
``T_base_camera = T_base_gripper · T_gripper_camera`` at any arm pose. Units: metres and (4, 4)
``T_<to>_<from>`` transforms; residuals in degrees and millimetres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from pickpoint.errors import CalibrationError, ShapeError
from pickpoint.rgbd.transforms import check_rigid_transform

__all__ = [
    "HandEyeResult",
    "PointResidual",
    "ViewResidual",
    "T_base_camera",
    "compare_transforms",
]


class ViewResidual(NamedTuple):
    """One view's board pose ``G_i X C_i`` against the mean board pose."""

    name: str
    rotation_deg: float
    translation_mm: float


class PointResidual(NamedTuple):
    """One nine-point point's distance between fitted and touched position."""

    name: str
    error_mm: float


@dataclass(frozen=True)
class HandEyeResult:
    """A solved eye-in-hand calibration with its residuals.

    Attributes:
        T_gripper_camera: (4, 4) camera pose in the gripper (flange/TCP) frame, metres.
        method: ``"tsai"``, ``"park"``, ``"horaud"``, ``"andreff"``, ``"daniilidis"`` or
            ``"nine_point"``.
        T_base_board: (4, 4) mean board pose in the base (OpenCV methods), else ``None``.
        T_base_gripper_obs: (4, 4) the nine-point observation pose, else ``None``.
        per_view: per-view board-pose consistency (OpenCV methods).
        per_point: per-point fit residuals (nine-point).
        rotation_rms_deg: RMS of ``per_view`` rotations (NaN for nine-point).
        translation_rms_mm: RMS of ``per_view`` translations, or of ``per_point`` errors.
        motion_rotation_rms_deg, motion_translation_rms_mm: RMS of ``A X`` vs ``X B`` over all
            pairs of views (NaN for nine-point).
        warnings: what looked wrong but did not stop the solve (e.g. fewer than 9 points).
    """

    T_gripper_camera: np.ndarray
    method: str
    T_base_board: np.ndarray | None = None
    T_base_gripper_obs: np.ndarray | None = None
    per_view: list[ViewResidual] = field(default_factory=list)
    per_point: list[PointResidual] = field(default_factory=list)
    rotation_rms_deg: float = math.nan
    translation_rms_mm: float = math.nan
    motion_rotation_rms_deg: float = math.nan
    motion_translation_rms_mm: float = math.nan
    warnings: list[str] = field(default_factory=list)

    def T_base_camera(self, T_base_gripper: np.ndarray | None = None) -> np.ndarray:  # noqa: N802
        """(4, 4) or (n, 4, 4) camera pose(s) in the base at the given robot pose(s); without
        an argument, at the nine-point observation pose."""
        if T_base_gripper is None:
            if self.T_base_gripper_obs is None:
                raise CalibrationError(
                    f"{self.method} result has no observation pose; pass the T_base_gripper at "
                    "which the camera takes its pictures"
                )
            T_base_gripper = self.T_base_gripper_obs
        return T_base_camera(T_base_gripper, self.T_gripper_camera)

    def to_dict(self, T_base_gripper: np.ndarray | None = None) -> dict[str, Any]:
        """JSON-safe dict: matrices as nested lists, NaN as ``None``; ``T_base_camera`` at
        ``T_base_gripper`` (default: the nine-point observation pose) when there is one."""
        G = self.T_base_gripper_obs if T_base_gripper is None else T_base_gripper
        out: dict[str, Any] = {"T_gripper_camera": self.T_gripper_camera.tolist()}
        out.update(method=self.method, units="m")
        if G is not None:
            G = check_rigid_transform(G, "observation pose T_base_gripper")
            out["T_base_camera"] = T_base_camera(G, self.T_gripper_camera).tolist()
            out["T_base_gripper_obs"] = G.tolist()
        if self.T_base_board is not None:
            out["T_base_board"] = self.T_base_board.tolist()
        rms = ("rotation_rms_deg", "translation_rms_mm")
        rms += ("motion_rotation_rms_deg", "motion_translation_rms_mm")
        out["residuals"] = {k: _finite_or_none(getattr(self, k)) for k in rms}
        out["residuals"]["per_view"] = [v._asdict() for v in self.per_view]
        out["residuals"]["per_point"] = [p._asdict() for p in self.per_point]
        out["warnings"] = list(self.warnings)
        return out

    def save(self, path: str | Path, T_base_gripper: np.ndarray | None = None) -> Path:
        """Write :meth:`to_dict` as YAML (JSON for ``.json``) and return the path.

        With ``T_base_gripper`` (the (4, 4) robot pose at which pickpoint will take its
        pictures; nine-point results default to their observation pose) the file also holds
        ``T_base_camera`` at that pose, so ``pickpoint.rgbd.transforms.load_hand_eye(path)``
        reads it for ``--hand-eye``; ``load_hand_eye(path, key="T_gripper_camera")`` reads the
        hand-eye transform itself.
        """
        import json

        import yaml

        data, path = self.to_dict(T_base_gripper), Path(path)
        if path.suffix.lower() == ".json":
            text = json.dumps(data, indent=2)
        else:
            text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
        path.write_text(text, encoding="utf-8")
        return path


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _rms(values: Sequence[float] | np.ndarray) -> float:
    v = np.asarray(values, dtype=np.float64)
    return float(np.sqrt(np.mean(v**2))) if v.size else math.nan


def compare_transforms(T_est: np.ndarray, T_true: np.ndarray) -> tuple[Any, Any]:
    """Rotation (degrees) and translation (mm) between two (4, 4) or (..., 4, 4) transforms.

    Returns floats for single transforms, arrays of shape ``(...)`` for stacks: the angle of
    ``R_est^T R_true`` and ``|t_est - t_true|``.

    Example:
        >>> T = np.eye(4); T[0, 3] = 0.002
        >>> compare_transforms(T, np.eye(4))
        (0.0, 2.0)
    """
    a, b = np.asarray(T_est, dtype=np.float64), np.asarray(T_true, dtype=np.float64)
    R = np.swapaxes(a[..., :3, :3], -1, -2) @ b[..., :3, :3]
    rot = np.degrees(Rotation.from_matrix(R.reshape(-1, 3, 3)).magnitude()).reshape(R.shape[:-2])
    trans = 1e3 * np.linalg.norm(a[..., :3, 3] - b[..., :3, 3], axis=-1)
    if rot.ndim == 0:
        return float(rot), float(trans)
    return rot, trans


def T_base_camera(T_base_gripper: np.ndarray, T_gripper_camera: np.ndarray) -> np.ndarray:  # noqa: N802
    """Camera pose in the base, ``T_base_gripper @ T_gripper_camera``, per frame.

    Args:
        T_base_gripper: (4, 4) or (n, 4, 4) robot poses, metres.
        T_gripper_camera: (4, 4) hand-eye result.

    Returns:
        (4, 4) or (n, 4, 4) ``T_base_camera``, each validated by ``check_rigid_transform``.
    """
    X = check_rigid_transform(T_gripper_camera, "T_gripper_camera")
    G = np.asarray(T_base_gripper, dtype=np.float64)
    if G.shape == (4, 4):
        return check_rigid_transform(
            check_rigid_transform(G, "T_base_gripper") @ X, "T_base_camera"
        )
    stack = _stack(G, "T_base_gripper", None)
    return np.array(
        [check_rigid_transform(g @ X, f"frame {i} T_base_camera") for i, g in enumerate(stack)]
    )


def _stack(value: Any, what: str, names: Sequence[str] | None) -> np.ndarray:
    """(n, 4, 4) of validated rigid transforms; errors name each pose."""
    arr = value if isinstance(value, np.ndarray) else None
    if arr is not None and arr.ndim != 3:
        raise ShapeError(f"{what} must have shape (n, 4, 4), got {arr.shape}")
    items = list(value)
    labels = list(names) if names is not None else [str(i) for i in range(len(items))]
    return np.array(
        [check_rigid_transform(T, f"pose {n!r} {what}") for n, T in zip(labels, items, strict=True)]
    ).reshape(len(items), 4, 4)
