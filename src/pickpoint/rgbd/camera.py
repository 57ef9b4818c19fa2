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
from pickpoint.files import read_structured_file
from pickpoint.rgbd._parse import as_number, as_numbers, short
from pickpoint.rgbd.transforms import check_rigid_transform, realsense_extrinsics

__all__ = ["Intrinsics", "CameraRig"]


def _number(name: str, value: Any) -> float:
    return as_number(value, f"intrinsics field {name!r}")


def _distortion(value: Any, field: str = "intrinsics field 'distortion'") -> tuple[float, ...]:
    coeffs = as_numbers(value, field)
    if not all(np.isfinite(coeffs)):
        raise CalibrationError(f"{field} must be finite, got {list(coeffs)}")
    return coeffs


def _require(data: dict[str, Any], key: str, where: str) -> Any:
    if key not in data:
        raise CalibrationError(f"{where} is missing field {key!r}")
    return data[key]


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
        object.__setattr__(self, "distortion", _distortion(self.distortion))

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
            * RealSense ``rs2_intrinsics``: ``fx, fy, ppx, ppy, width, height[, coeffs]``;
            * ROS ``camera_calibration_parsers`` YAML (:mod:`pickpoint.rgbd.camera_info_yaml`).
        """
        if not isinstance(data, dict):
            raise CalibrationError(f"intrinsics must be a mapping, got {type(data).__name__}")
        try:
            if "camera_matrix" in data:  # ROS camera_calibration_parsers YAML (ost.yaml)
                from pickpoint.rgbd.camera_info_yaml import read_ros_camera_info

                return read_ros_camera_info(data)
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
                data.get("distortion", ()),
            )
        except KeyError as exc:
            raise CalibrationError(
                f"intrinsics are missing field {exc.args[0]!r}; expected fx, fy, cx, cy, width, "
                "height (or a ROS CameraInfo / RealSense intrinsics dict)"
            ) from None

    @classmethod
    def from_ros_camera_info(cls, msg: dict[str, Any]) -> Intrinsics:
        """Intrinsics from the dict form of a ROS ``sensor_msgs/CameraInfo`` (ROS 1 or 2).

        ``K``/``k`` is the row-major 3x3 camera matrix ``[fx 0 cx; 0 fy cy; 0 0 1]`` (zero skew
        required), ``D``/``d`` the distortion (may be empty or null).
        """
        if not isinstance(msg, dict):
            raise CalibrationError(f"CameraInfo must be a mapping, got {type(msg).__name__}")
        kname = "K" if "K" in msg else "k"
        k = as_numbers(_require(msg, kname, "CameraInfo"), f"CameraInfo field {kname!r}", 9)
        if k[1] != 0.0:
            raise CalibrationError(
                f"CameraInfo {kname!r} has skew {k[1]}; pickpoint expects zero skew"
            )
        if (k[3], k[6], k[7], k[8]) != (0.0, 0.0, 0.0, 1.0):
            raise CalibrationError(
                f"CameraInfo {kname!r} must be [fx, 0, cx, 0, fy, cy, 0, 0, 1], got {list(k)}"
            )
        dname = "D" if "D" in msg else "d"
        return cls(
            k[0],
            k[4],
            k[2],
            k[5],
            _require(msg, "width", "CameraInfo"),
            _require(msg, "height", "CameraInfo"),
            _distortion(msg.get(dname), f"CameraInfo field {dname!r}"),
        )

    @classmethod
    def from_realsense(cls, data: dict[str, Any]) -> Intrinsics:
        """Intrinsics from a RealSense ``rs2_intrinsics`` dump (``ppx``/``ppy`` principal point)."""
        if not isinstance(data, dict):
            raise CalibrationError(
                f"RealSense intrinsics must be a mapping, got {type(data).__name__}"
            )
        where = "RealSense intrinsics"
        return cls(
            *(_require(data, key, where) for key in ("fx", "fy", "ppx", "ppy", "width", "height")),
            _distortion(data.get("coeffs"), "RealSense intrinsics field 'coeffs'"),
        )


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
        T = check_rigid_transform(self.T_color_depth, "CameraRig.T_color_depth")
        T.setflags(write=False)
        object.__setattr__(self, "T_color_depth", T)
        object.__setattr__(self, "depth_scale", _depth_scale(self.depth_scale, "CameraRig"))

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
        Fields: ``color`` (intrinsics), ``depth`` (intrinsics or null), ``T_color_depth`` (4x4,
        metres, checked by :func:`~pickpoint.rgbd.transforms.check_rigid_transform`) or
        RealSense ``depth_to_color``, ``depth_scale`` (metres per raw unit, default 0.001).

        Raises:
            CalibrationError: naming the field (``color: intrinsics field 'fx' ...``).
        """
        if not isinstance(data, dict):
            raise CalibrationError(f"rig must be a mapping, got {type(data).__name__}")
        if "color" not in data:
            return cls.from_intrinsics(Intrinsics.from_dict(data))
        unknown = [k for k in data if isinstance(k, str) and k.startswith("T_") and k != _T_KEY]
        if unknown:
            raise CalibrationError(
                f"unknown field {unknown[0]!r}; the rig's extrinsic is {_T_KEY!r} (depth optical "
                "frame -> colour optical frame, metres)"
            )
        color = _within("color", Intrinsics.from_dict, data["color"])
        depth = None
        if data.get("depth") is not None:
            depth = _within("depth", Intrinsics.from_dict, data["depth"])
        if _T_KEY in data and "depth_to_color" in data:
            raise CalibrationError(
                f"rig has both {_T_KEY!r} and 'depth_to_color'; give one extrinsic"
            )
        if _T_KEY in data:
            T = check_rigid_transform(data[_T_KEY], _T_KEY)
        elif "depth_to_color" in data:
            T = realsense_extrinsics(data["depth_to_color"])
        else:
            T = np.eye(4)
        return cls(color, depth, T, _depth_scale(data.get("depth_scale", 0.001)))

    def save(self, path: str | Path) -> Path:
        """Write the rig as YAML (``.yaml``/``.yml``) or JSON (``.json``)."""
        path = Path(path)
        data = self.to_dict()
        if path.suffix.lower() in (".yaml", ".yml"):
            text = yaml.safe_dump(data, sort_keys=False)
        elif path.suffix.lower() == ".json":
            text = json.dumps(data, indent=2)
        else:
            raise FileFormatError(f"{path}: rig files must end in .yaml, .yml or .json")
        try:
            path.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise FileFormatError(
                f"{path}: cannot write rig file ({exc.strerror or exc})"
            ) from None
        return path

    @classmethod
    def load(cls, path: str | Path) -> CameraRig:
        """Read a rig (or a bare intrinsics / CameraInfo / RealSense file) from YAML or JSON.

        ``.json`` files are read as JSON, everything else as YAML.

        Raises:
            FileFormatError: missing file, a directory, not UTF-8, not valid YAML/JSON.
            CalibrationError: empty file or a bad value, naming the file and the field.
        """
        path = Path(path)
        data = read_structured_file(path, "rig file")
        if data is None:
            raise CalibrationError(
                f"{path}: rig file is empty; expected a mapping with 'color' intrinsics (and "
                f"optionally 'depth', {_T_KEY!r}, 'depth_scale') or bare intrinsics"
            )
        try:
            return cls.from_dict(data)
        except CalibrationError as exc:
            raise CalibrationError(f"{path}: {exc}") from None


_T_KEY = "T_color_depth"


def _within(where: str, parse: Any, value: Any) -> Any:
    """``parse(value)``, with ``where`` prefixed to a :class:`CalibrationError`."""
    try:
        return parse(value)
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {exc}") from None


def _depth_scale(value: Any, owner: str = "") -> float:
    name = f"{owner}.depth_scale" if owner else "depth_scale"
    scale = as_number(value, name)
    if not np.isfinite(scale) or scale <= 0:
        raise CalibrationError(f"{name} must be > 0 (metres/unit), got {short(value)}")
    return scale
