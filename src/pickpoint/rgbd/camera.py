"""Camera intrinsics and the RGB-D camera rig, with YAML/JSON/ROS/RealSense readers.

Conventions (DESIGN.md): pinhole model in pixels, camera optical frame x right / y down /
z forward, 4x4 homogeneous transforms named ``T_<to>_<from>``. Lens distortion coefficients are
carried through (OpenCV order k1, k2, p1, p2, k3, ...) but the geometry of ``pickpoint.rgbd``
assumes rectified images, as RealSense/Azure Kinect drivers deliver when asked.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pickpoint.errors import CalibrationError, FileFormatError

__all__ = ["Intrinsics", "CameraRig"]


def _number(name: str, value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        msg = f"intrinsics field {name!r} must be a number, got {value!r}"
        raise CalibrationError(msg) from exc


def _positive_float(name: str, value: Any) -> float:
    out = _number(name, value)
    if not np.isfinite(out) or out <= 0:
        raise CalibrationError(f"intrinsics field {name!r} must be finite and > 0, got {value!r}")
    return out


def _finite_float(name: str, value: Any) -> float:
    out = _number(name, value)
    if not np.isfinite(out):
        raise CalibrationError(f"intrinsics field {name!r} must be finite, got {value!r}")
    return out


def _positive_int(name: str, value: Any) -> int:
    number = _number(name, value)
    if isinstance(value, bool) or not number.is_integer() or number <= 0:
        msg = f"intrinsics field {name!r} must be a positive integer, got {value!r}"
        raise CalibrationError(msg)
    return int(number)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of one camera, in pixels.

    Attributes:
        fx, fy: focal lengths (px).
        cx, cy: principal point (px), pixel centres at integer coordinates (OpenCV convention).
        width, height: image size the intrinsics belong to (px).
        distortion: OpenCV distortion coefficients (k1, k2, p1, p2, k3, ...); informational.

    Example:
        >>> K = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)
        >>> K.K[0, 2]
        319.5
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        object.__setattr__(self, "fx", _positive_float("fx", self.fx))
        object.__setattr__(self, "fy", _positive_float("fy", self.fy))
        object.__setattr__(self, "cx", _finite_float("cx", self.cx))
        object.__setattr__(self, "cy", _finite_float("cy", self.cy))
        object.__setattr__(self, "width", _positive_int("width", self.width))
        object.__setattr__(self, "height", _positive_int("height", self.height))
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the usual name of the camera matrix
        """(3, 3) float64 camera matrix."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return (self.width, self.height)

    def check_image(self, shape: tuple[int, ...], what: str = "image") -> None:
        """Raise :class:`CalibrationError` unless ``shape[:2] == (height, width)``."""
        h, w = int(shape[0]), int(shape[1])
        if (w, h) != (self.width, self.height):
            raise CalibrationError(
                f"{what} is {w}x{h} (WxH) but the intrinsics are for "
                f"{self.width}x{self.height}; pass intrinsics of the same resolution "
                f"or use Intrinsics.scaled()"
            )

    def scaled(self, width: int, height: int) -> Intrinsics:
        """Intrinsics of the same camera resampled to ``width`` x ``height`` pixels."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            width,
            height,
            self.distortion,
        )

    # ---- dict shapes -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
        }
        if self.distortion:
            out["distortion"] = list(self.distortion)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Intrinsics:
        """Read pickpoint's own dict, a ROS ``CameraInfo`` dict or a RealSense intrinsics dict.

        Recognised shapes:
            * pickpoint: ``fx, fy, cx, cy, width, height[, distortion]``;
            * ROS 1/2 ``sensor_msgs/CameraInfo``: ``K``/``k`` (9, row-major), ``width``,
              ``height``, ``D``/``d``;
            * RealSense ``rs2_intrinsics``: ``fx, fy, ppx, ppy, width, height[, coeffs]``.
        """
        if not isinstance(data, dict):
            raise CalibrationError(f"intrinsics must be a mapping, got {type(data).__name__}")
        try:
            if "K" in data or "k" in data:
                return cls.from_ros_camera_info(data)
            if "ppx" in data:
                return cls.from_realsense(data)
            return cls(
                data["fx"],
                data["fy"],
                data["cx"],
                data["cy"],
                data["width"],
                data["height"],
                tuple(data.get("distortion", ())),
            )
        except KeyError as exc:
            raise CalibrationError(
                f"intrinsics are missing field {exc.args[0]!r}; expected fx, fy, cx, cy, width, "
                "height (or a ROS CameraInfo / RealSense intrinsics dict)"
            ) from None

    @classmethod
    def from_ros_camera_info(cls, msg: dict[str, Any]) -> Intrinsics:
        """Intrinsics from the dict form of a ROS ``sensor_msgs/CameraInfo`` (ROS 1 or 2)."""
        k = msg.get("K", msg.get("k"))
        if k is None or len(k) != 9:
            raise CalibrationError(f"CameraInfo field 'K' must hold 9 numbers, got {k!r}")
        k = [float(v) for v in k]
        if k[1] != 0.0:
            raise CalibrationError(f"CameraInfo 'K' has skew {k[1]}; pickpoint expects zero skew")
        for key in ("width", "height"):
            if key not in msg:
                raise CalibrationError(f"CameraInfo is missing field {key!r}")
        return cls(
            k[0],
            k[4],
            k[2],
            k[5],
            msg["width"],
            msg["height"],
            tuple(msg.get("D", msg.get("d")) or ()),
        )

    @classmethod
    def from_realsense(cls, data: dict[str, Any]) -> Intrinsics:
        """Intrinsics from a RealSense ``rs2_intrinsics`` dump (``ppx``/``ppy`` principal point)."""
        return cls(
            data["fx"],
            data["fy"],
            data["ppx"],
            data["ppy"],
            data["width"],
            data["height"],
            tuple(data.get("coeffs", ())),
        )


def _as_transform(value: Any, name: str) -> np.ndarray:
    T = np.asarray(value, dtype=np.float64)
    if T.shape != (4, 4):
        raise CalibrationError(f"{name} must be a 4x4 homogeneous transform, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise CalibrationError(f"{name} contains NaN or inf")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise CalibrationError(f"{name} last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise CalibrationError(f"{name} rotation block is not a proper rotation matrix")
    return T


def _realsense_extrinsics(data: dict[str, Any]) -> np.ndarray:
    """4x4 from an ``rs2_extrinsics`` dict (rotation is stored column-major by librealsense)."""
    rot = np.asarray(data["rotation"], dtype=np.float64)
    if rot.size != 9:
        raise CalibrationError(f"RealSense extrinsics 'rotation' needs 9 numbers, got {rot.size}")
    T = np.eye(4)
    T[:3, :3] = rot.reshape(3, 3).T
    T[:3, 3] = np.asarray(data["translation"], dtype=np.float64).reshape(3)
    return T


@dataclass(frozen=True)
class CameraRig:
    """An RGB-D sensor: colour intrinsics, optional depth intrinsics and their extrinsic.

    Attributes:
        color: intrinsics of the colour camera; the output frame of registration.
        depth: intrinsics of the depth camera, or ``None`` when depth is already registered to
            colour (then depth images must have the colour image's size).
        T_color_depth: (4, 4) transform taking points from the depth optical frame to the colour
            optical frame, metres.
        depth_scale: metres per raw depth unit of the sensor (0.001 for millimetre PNGs; 0.00025
            for a RealSense L515). Frames are always stored in millimetres; raw files are scaled
            on load by ``depth_scale / 0.001``.
    """

    color: Intrinsics
    depth: Intrinsics | None = None
    T_color_depth: np.ndarray = field(default_factory=lambda: np.eye(4))
    depth_scale: float = 0.001

    def __post_init__(self) -> None:
        if not isinstance(self.color, Intrinsics):
            raise CalibrationError("CameraRig.color must be an Intrinsics")
        if self.depth is not None and not isinstance(self.depth, Intrinsics):
            raise CalibrationError("CameraRig.depth must be an Intrinsics or None")
        T = _as_transform(self.T_color_depth, "CameraRig.T_color_depth")
        T.setflags(write=False)
        object.__setattr__(self, "T_color_depth", T)
        scale = float(self.depth_scale)
        if not np.isfinite(scale) or scale <= 0:
            raise CalibrationError(f"CameraRig.depth_scale must be > 0 (metres/unit), got {scale}")
        object.__setattr__(self, "depth_scale", scale)

    @classmethod
    def from_intrinsics(cls, intrinsics: Intrinsics) -> CameraRig:
        """Rig of a sensor whose depth is already registered to colour (identity extrinsic)."""
        return cls(color=intrinsics)

    @property
    def depth_intrinsics(self) -> Intrinsics:
        """Intrinsics of the depth image (the colour ones when depth is registered)."""
        return self.depth if self.depth is not None else self.color

    @property
    def is_registered(self) -> bool:
        """True when depth pixels already coincide with colour pixels (no registration needed)."""
        return (self.depth is None or self.depth == self.color) and np.array_equal(
            self.T_color_depth, np.eye(4)
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraRig):
            return NotImplemented
        return (
            self.color == other.color
            and self.depth == other.depth
            and np.array_equal(self.T_color_depth, other.T_color_depth)
            and self.depth_scale == other.depth_scale
        )

    __hash__ = None  # type: ignore[assignment]

    # ---- serialisation ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"color": self.color.to_dict(), "depth_scale": self.depth_scale}
        if self.depth is not None:
            out["depth"] = self.depth.to_dict()
        out["T_color_depth"] = self.T_color_depth.tolist()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraRig:
        """Rig from pickpoint's dict, or a RealSense dump with ``depth_to_color`` extrinsics.

        A bare intrinsics dict (pickpoint, ROS CameraInfo or RealSense) gives a registered rig.
        """
        if not isinstance(data, dict):
            raise CalibrationError(f"rig must be a mapping, got {type(data).__name__}")
        if "color" not in data:
            return cls.from_intrinsics(Intrinsics.from_dict(data))
        color = Intrinsics.from_dict(data["color"])
        depth = Intrinsics.from_dict(data["depth"]) if data.get("depth") is not None else None
        if "T_color_depth" in data:
            T = data["T_color_depth"]
        elif "depth_to_color" in data:
            T = _realsense_extrinsics(data["depth_to_color"])
        else:
            T = np.eye(4)
        return cls(color, depth, np.asarray(T, dtype=np.float64), data.get("depth_scale", 0.001))

    def save(self, path: str | Path) -> Path:
        """Write the rig as YAML (``.yaml``/``.yml``) or JSON (``.json``)."""
        path = Path(path)
        data = self.to_dict()
        if path.suffix.lower() in (".yaml", ".yml"):
            path.write_text(yaml.safe_dump(data, sort_keys=False))
        elif path.suffix.lower() == ".json":
            path.write_text(json.dumps(data, indent=2))
        else:
            raise FileFormatError(f"{path}: rig files must end in .yaml, .yml or .json")
        return path

    @classmethod
    def load(cls, path: str | Path) -> CameraRig:
        """Read a rig (or a bare intrinsics / CameraInfo / RealSense file) from YAML or JSON."""
        path = Path(path)
        if not path.is_file():
            raise FileFormatError(f"{path}: rig file not found")
        try:
            text = path.read_text()
            data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
        except (OSError, ValueError, yaml.YAMLError) as exc:
            raise FileFormatError(f"{path}: cannot parse rig file ({exc})") from exc
        try:
            return cls.from_dict(data)
        except CalibrationError as exc:
            raise CalibrationError(f"{path}: {exc}") from exc
