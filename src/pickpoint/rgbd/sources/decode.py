"""Pixels of ROS image messages: ``sensor_msgs/Image`` and ``CompressedImage`` -> arrays.

* colour: ``Image`` rgb8, bgr8, rgba8, bgra8, mono8 and ``CompressedImage`` jpeg/png (decoded by
  OpenCV) -> (H, W, 3) uint8 RGB;
* depth: ``Image`` 16UC1/mono16 (raw units, millimetres unless the rig's ``depth_scale`` says
  otherwise) and 32FC1 (metres, NaN = no reading), and ``CompressedImage``
  ``16UC1; compressedDepth`` / ``32FC1; compressedDepth`` (PNG payload);
* row padding (``step``) and ``is_bigendian`` are honoured; pixel counts are bounded before
  decoding (:func:`~pickpoint.rgbd.images.check_pixels`).

:func:`image_role` tells colour from depth by the encoding. docs/robot-io.md has the full table.
"""

from __future__ import annotations

import struct
from io import BytesIO
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import FileFormatError
from pickpoint.rgbd.images import PNG_SIGNATURE, check_pixels

__all__ = [
    "COLOR_ENCODINGS",
    "COMPRESSED",
    "DEPTH_ENCODINGS",
    "IMAGE",
    "decode_color",
    "decode_depth",
    "image_role",
]

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
#: ``sensor_msgs/Image`` colour encodings -> channels.
COLOR_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
#: ``sensor_msgs/Image`` depth encodings -> numpy dtype.
DEPTH_ENCODINGS = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
_SUPPORTED = (
    "colour: sensor_msgs/Image rgb8, bgr8, rgba8, bgra8, mono8 or CompressedImage jpeg/png; "
    "depth: Image 16UC1, mono16, 32FC1 or CompressedImage '16UC1; compressedDepth' / "
    "'32FC1; compressedDepth' (png)"
)


def _pixels(msg: Any, channels: int, dtype: str, what: str) -> np.ndarray:
    """The (H, W[, C]) pixels of a ``sensor_msgs/Image``, honouring ``step`` and endianness."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise FileFormatError(f"{what} is empty ({w}x{h})")
    check_pixels(f"{what} message", w, h, what)
    item = np.dtype(dtype).itemsize
    row = w * channels * item
    if step < row:
        raise FileFormatError(
            f"{what}: step {step} is less than width x bytes per pixel ({w} x "
            f"{channels * item} = {row})"
        )
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if data.size < step * h:
        raise FileFormatError(
            f"{what}: {data.size} bytes of pixel data, expected height x step = {h} x {step} "
            f"= {h * step}"
        )
    rows = np.ascontiguousarray(data[: step * h].reshape(h, step)[:, :row])
    order = ">" if msg.is_bigendian else "<"
    arr = rows.view(np.dtype(dtype).newbyteorder(order))
    arr = arr.reshape((h, w, channels) if channels > 1 else (h, w))
    return arr.astype(np.dtype(dtype), copy=False)  # native byte order; a copy when swapped


def _payload(msg: Any) -> bytes:
    return np.asarray(msg.data, dtype=np.uint8).tobytes()


def _payload_size(data: bytes, what: str) -> tuple[int, int]:
    """(width, height) from a PNG or JPEG header, before decoding."""
    from pickpoint.rgbd.images import _header_size

    if data[:8] == PNG_SIGNATURE and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return int(w), int(h)
    try:
        size = _header_size(BytesIO(data)) if data[:2] == b"\xff\xd8" else None
    except (struct.error, ValueError, IndexError):
        size = None
    if size is None:
        raise FileFormatError(f"{what}: the payload is neither a PNG nor a JPEG image")
    return size


def _imdecode(data: bytes, what: str) -> np.ndarray:
    w, h = _payload_size(data, what)
    check_pixels(f"{what} message", w, h, what)
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise FileFormatError(f"{what}: OpenCV cannot decode it ({exc})") from None
    if img is None or img.size == 0:
        raise FileFormatError(f"{what}: OpenCV cannot decode the compressed image")
    return img


def decode_color(msg: Any, msgtype: str = IMAGE) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a ``sensor_msgs/Image`` or ``CompressedImage`` message.

    Raises:
        FileFormatError: an encoding that is not colour or not supported, a bad ``step``,
            too little data, a payload OpenCV cannot decode, too many pixels.
    """
    what = "colour image"
    if msgtype == COMPRESSED:
        img = _imdecode(_payload(msg), what)
        if img.dtype != np.uint8:
            raise FileFormatError(
                f"{what}: compressed image is {img.dtype}, expected 8-bit colour (format "
                f"{msg.format!r})"
            )
        if img.ndim == 2:
            return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
        code = {3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGB}.get(img.shape[2])
        if code is None:
            raise FileFormatError(f"{what}: compressed image has {img.shape[2]} channels")
        return cv2.cvtColor(img, code)
    enc = str(msg.encoding)
    if enc not in COLOR_ENCODINGS:
        raise FileFormatError(f"{what}: unsupported encoding {enc!r}; supported: {_SUPPORTED}")
    px = _pixels(msg, COLOR_ENCODINGS[enc], "u1", what)
    if enc == "rgb8":
        return px
    code = {
        "bgr8": cv2.COLOR_BGR2RGB,
        "rgba8": cv2.COLOR_RGBA2RGB,
        "bgra8": cv2.COLOR_BGRA2RGB,
        "mono8": cv2.COLOR_GRAY2RGB,
    }[enc]
    return cv2.cvtColor(px, code)


def _scale_raw(depth: np.ndarray, depth_scale: float, what: str) -> np.ndarray:
    """uint16 raw units -> uint16 millimetres (``depth_scale`` metres per unit)."""
    if depth_scale == 0.001:
        return depth
    mm = depth.astype(np.float64) * (depth_scale / 0.001)
    if mm.max(initial=0) > np.iinfo(np.uint16).max:
        raise FileFormatError(f"{what}: exceeds 65.535 m after scaling by {depth_scale}")
    return np.rint(mm).astype(np.uint16)


def _compressed_depth(msg: Any, what: str) -> np.ndarray:
    fmt = str(msg.format)
    data = _payload(msg)
    if data[:8] == PNG_SIGNATURE:
        header, png = None, data
    elif data[12:20] == PNG_SIGNATURE:
        header, png = data[:12], data[12:]
    else:
        raise FileFormatError(
            f"{what}: format {fmt!r} without a PNG payload; only the png variant of "
            "compressedDepth is supported (not rvl)"
        )
    img = _imdecode(png, what)
    if img.dtype != np.uint16 or img.ndim != 2:
        raise FileFormatError(f"{what}: compressedDepth PNG is {img.dtype} {img.shape}, not 16-bit")
    enc = fmt.split(";")[0].strip()
    if enc in ("16UC1", "mono16"):
        return img
    if enc == "32FC1":
        if header is None:
            raise FileFormatError(f"{what}: 32FC1 compressedDepth without its 12-byte header")
        _, quant_a, quant_b = struct.unpack("<iff", header)
        inv = img.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.float32(quant_a) / (inv - np.float32(quant_b))
        return np.where(img > 0, depth, np.float32(np.nan)).astype(np.float32)
    raise FileFormatError(f"{what}: compressedDepth of {enc!r}; supported: 16UC1, 32FC1")


def decode_depth(msg: Any, msgtype: str = IMAGE, depth_scale: float = 0.001) -> np.ndarray:
    """Depth of a ``sensor_msgs/Image`` or ``CompressedImage``: (H, W) uint16 millimetres
    (16-bit input, scaled by ``depth_scale`` metres per unit) or float32 metres (32FC1, NaN =
    no reading; :class:`~pickpoint.rgbd.RGBDFrame` converts it).

    Raises:
        FileFormatError: an encoding that is not depth or not supported, bad ``step``, too
            little data, an undecodable payload.
    """
    what = "depth image"
    if msgtype == COMPRESSED:
        fmt = str(msg.format)
        if "compresseddepth" in fmt.lower():
            depth = _compressed_depth(msg, what)
        else:
            depth = _imdecode(_payload(msg), what)
            if depth.dtype != np.uint16 or depth.ndim != 2:
                raise FileFormatError(
                    f"{what}: compressed image (format {fmt!r}) is {depth.dtype} "
                    f"{depth.shape}, expected 16-bit single-channel depth"
                )
    else:
        enc = str(msg.encoding)
        if enc not in DEPTH_ENCODINGS:
            raise FileFormatError(f"{what}: unsupported encoding {enc!r}; supported: {_SUPPORTED}")
        depth = _pixels(msg, 1, DEPTH_ENCODINGS[enc], what)
    if depth.dtype == np.uint16:
        return _scale_raw(depth, depth_scale, what)
    return depth


def image_role(msg: Any, msgtype: str) -> tuple[str, str]:
    """``(role, encoding)`` of an image message: role ``"color"``, ``"depth"`` or
    ``"unsupported"``; encoding the ``Image.encoding`` or ``CompressedImage.format``."""
    if msgtype == COMPRESSED:
        fmt = str(msg.format)
        low = fmt.lower()
        head = low.split(";")[0].strip()
        if "compresseddepth" in low or head in ("16uc1", "mono16", "32fc1"):
            return "depth", fmt
        if not low or any(k in low for k in ("jpeg", "jpg", "png")):
            return "color", fmt
        return "unsupported", fmt
    enc = str(msg.encoding)
    if enc in COLOR_ENCODINGS:
        return "color", enc
    if enc in DEPTH_ENCODINGS:
        return "depth", enc
    return "unsupported", enc


def _role(msg: Any, msgtype: str) -> tuple[str, str]:
    try:
        return image_role(msg, msgtype)
    except AttributeError:  # a message of a damaged type definition
        return "unsupported", "?"
