"""The ROS ``camera_calibration_parsers`` YAML layout of a camera calibration: read and write.

This is the file ROS' ``camera_calibration`` writes (``ost.yaml``) and camera drivers load
through ``camera_info_url``::

    image_width: 640
    image_height: 480
    camera_name: pickpoint
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob
    distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
    rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
    projection_matrix: {rows: 3, cols: 4, data: [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0]}

``Intrinsics.from_dict`` (and so ``CameraRig.load``) dispatches here when a mapping has a
``camera_matrix`` field. Distortion models: ``plumb_bob`` (OpenCV k1, k2, p1, p2, k3) and
``rational_polynomial`` (k1, k2, p1, p2, k3, k4, k5, k6) share OpenCV's coefficient order and
are read as they are; ``equidistant`` (fisheye) is another lens model and is refused. For a
monocular camera the writer uses ``R = I`` and ``P = [K | 0]`` (sensor_msgs/CameraInfo:
"monocular cameras will also have R = the identity and P[1:3,1:3] = K").
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pickpoint.errors import CalibrationError, FileFormatError
from pickpoint.rgbd._parse import as_number, as_numbers, short

__all__ = ["read_ros_camera_info", "ros_camera_info_dict", "write_ros_camera_info"]

_MODELS = {"plumb_bob": 5, "rational_polynomial": 8}


def ros_camera_info_dict(intrinsics: Any, camera_name: str = "pickpoint") -> dict[str, Any]:
    """The ``camera_calibration_parsers`` mapping of ``intrinsics`` (an ``Intrinsics``).

    Distortion with up to 5 coefficients is written as ``plumb_bob`` (zero-padded to 5),
    8 coefficients as ``rational_polynomial``.

    Raises:
        CalibrationError: ``camera_name`` empty or multi-line, or a distortion length that
            neither model holds.
    """
    if not isinstance(camera_name, str) or not camera_name.strip() or "\n" in camera_name:
        raise CalibrationError(f"camera_name must be a one-line name, got {short(camera_name)}")
    d = [float(v) for v in intrinsics.distortion]
    if len(d) <= 5:
        model, d = "plumb_bob", d + [0.0] * (5 - len(d))
    elif len(d) == 8:
        model = "rational_polynomial"
    else:
        raise CalibrationError(
            f"distortion has {len(d)} coefficients; the ROS camera_info YAML holds plumb_bob "
            "(5) or rational_polynomial (8)"
        )
    fx, fy = float(intrinsics.fx), float(intrinsics.fy)
    cx, cy = float(intrinsics.cx), float(intrinsics.cy)
    return {
        "image_width": int(intrinsics.width),
        "image_height": int(intrinsics.height),
        "camera_name": camera_name,
        "camera_matrix": {"rows": 3, "cols": 3, "data": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]},
        "distortion_model": model,
        "distortion_coefficients": {"rows": 1, "cols": len(d), "data": d},
        "rectification_matrix": {
            "rows": 3,
            "cols": 3,
            "data": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        },
        "projection_matrix": {
            "rows": 3,
            "cols": 4,
            "data": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        },
    }


def write_ros_camera_info(
    path: str | Path, intrinsics: Any, camera_name: str = "pickpoint"
) -> Path:
    """Write ``intrinsics`` as a ``camera_calibration_parsers`` YAML file (see module doc).

    Raises:
        CalibrationError: see :func:`ros_camera_info_dict`; FileFormatError: cannot write.
    """
    import yaml

    path = Path(path)
    text = yaml.safe_dump(
        ros_camera_info_dict(intrinsics, camera_name), sort_keys=False, default_flow_style=None
    )
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot write camera info ({exc.strerror})") from None
    return path


def _matrix(data: dict[str, Any], key: str, rows: int, cols: int | None) -> tuple[float, ...]:
    """The ``data`` of ``{rows, cols, data}`` field ``key``, checked against its shape."""
    m = data.get(key)
    if not isinstance(m, dict) or "data" not in m:
        raise CalibrationError(
            f"camera info field {key!r} must be a mapping with rows, cols and data, got {short(m)}"
        )
    r = as_number(m.get("rows", rows), f"camera info field '{key}.rows'")
    c = as_number(m.get("cols", cols if cols is not None else 0), f"camera info field '{key}.cols'")
    values = as_numbers(m["data"], f"camera info field '{key}.data'")
    if r != rows or (cols is not None and c != cols) or len(values) != r * c:
        shape = f"{rows}x{cols}" if cols is not None else f"{rows}xN"
        raise CalibrationError(
            f"camera info field {key!r} must be a {shape} matrix with rows*cols data, got rows="
            f"{m.get('rows')!r}, cols={m.get('cols')!r} and {len(values)} values"
        )
    return values


def read_ros_camera_info(data: dict[str, Any]) -> Any:
    """``Intrinsics`` from a parsed ``camera_calibration_parsers`` YAML mapping.

    Reads ``image_width``, ``image_height``, ``camera_matrix`` (zero skew) and
    ``distortion_model`` / ``distortion_coefficients``; the rectification and projection
    matrices describe the rectified image and are not needed for the raw camera.

    Raises:
        CalibrationError: a missing field, a matrix of the wrong shape, skew, or a distortion
            model other than plumb_bob / rational_polynomial (naming the field and value).
    """
    from pickpoint.rgbd.camera import Intrinsics

    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in data:
            raise CalibrationError(
                f"camera info is missing field {key!r}; expected the camera_calibration_parsers "
                "layout (image_width, image_height, camera_matrix, distortion_model, "
                "distortion_coefficients)"
            )
    k = _matrix(data, "camera_matrix", 3, 3)
    if k[1] != 0.0 or (k[3], k[6], k[7], k[8]) != (0.0, 0.0, 0.0, 1.0):
        raise CalibrationError(
            f"camera info field 'camera_matrix' must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no "
            f"skew), got {list(k)}"
        )
    model = data.get("distortion_model")
    coeffs: tuple[float, ...] = ()
    if "distortion_coefficients" in data and data["distortion_coefficients"] is not None:
        coeffs = _matrix(data, "distortion_coefficients", 1, None)
    if coeffs and model not in _MODELS:
        raise CalibrationError(
            f"camera info field 'distortion_model' is {short(model)}; pickpoint reads OpenCV's "
            f"{' and '.join(_MODELS)} models (equidistant/fisheye is a different lens model)"
        )
    if coeffs and len(coeffs) != _MODELS[model]:
        raise CalibrationError(
            f"camera info distortion_model {model} has {_MODELS[model]} coefficients, "
            f"'distortion_coefficients' has {len(coeffs)}"
        )
    try:
        return Intrinsics(k[0], k[4], k[2], k[5], data["image_width"], data["image_height"], coeffs)
    except CalibrationError as exc:
        raise CalibrationError(f"camera info: {exc}") from None
