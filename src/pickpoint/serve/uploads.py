"""Decoding of uploaded frames: magic bytes, sizes and dimensions checked before any pixel.

An upload is untrusted: a few hundred kilobytes of PNG can declare 30000 x 30000 pixels and
decode to gigabytes. Every file part goes through the same steps (docs/serve.md, "Safety"):

1. its declared content type, when it gives one, must be one the part accepts (else 415);
2. its first bytes must be a PNG, JPEG or ``.npy`` signature the part accepts (else 415);
3. its width and height are read from the header (PNG ``IHDR``, JPEG frame header, ``.npy``
   array header) and refused past ``max_pixels`` (413, with the declared size) - before
   decoding;
4. only then is it decoded (OpenCV ``imdecode``, ``np.load(allow_pickle=False)``), and the
   result checked for shape and dtype (422).

The request body as a whole is bounded by :class:`BodyLimit` (413), which checks
``Content-Length`` and counts the bytes actually received.
"""

from __future__ import annotations

import asyncio
import io
import json
import struct
from typing import Any

import cv2
import numpy as np
from starlette.datastructures import UploadFile

from pickpoint.errors import (
    CalibrationError,
    ConfigError,
    DTypeError,
    FileFormatError,
    PickpointError,
    ShapeError,
)
from pickpoint.pipeline.config import PerceptionConfig
from pickpoint.serve.config import apply_settings

__all__ = [
    "FILE_FIELDS",
    "PERCEIVE_BODY",
    "TEXT_FIELDS",
    "read_perceive_form",
    "BodyLimit",
    "ImageTooLargeError",
    "UnsupportedMediaError",
    "UploadTooLargeError",
    "decode_color",
    "decode_depth",
    "decode_rgbd",
    "parse_hand_eye",
    "parse_rig",
    "sniff",
]

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
JPEG_MAGIC = b"\xff\xd8\xff"
NPY_MAGIC = b"\x93NUMPY"
#: Content types a file part may declare (browsers send ``application/octet-stream`` for .npy).
CONTENT_TYPES = {
    "png": {"image/png"},
    "jpeg": {"image/jpeg", "image/jpg", "image/pjpeg"},
    "npy": {"application/x-npy", "application/npy"},
}
_GENERIC_TYPES = {"", "application/octet-stream"}
#: Form fields of ``POST /v1/perceive``.
FILE_FIELDS = ("color", "depth", "rgbd")
TEXT_FIELDS = ("settings", "rig", "hand_eye")
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


class UploadTooLargeError(PickpointError):
    """The request body is larger than the service accepts (HTTP 413)."""

    status_code = 413


class ImageTooLargeError(PickpointError):
    """An image declares more pixels than the service decodes (HTTP 413)."""

    status_code = 413


class UnsupportedMediaError(PickpointError):
    """Wrong content type or magic bytes (HTTP 415)."""

    status_code = 415


class BodyLimit:
    """ASGI middleware bounding every HTTP request body to ``limit`` bytes.

    A ``Content-Length`` above the limit is answered 413 before the body is read; a body that
    grows past it while streaming (chunked, or a lying ``Content-Length``) raises
    :class:`UploadTooLargeError` from ``receive``, which the service turns into a 413.
    """

    def __init__(self, app: Any, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for key, value in scope.get("headers", ()):
            if key == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > self.limit:
                    await _send_413(send, self._message(declared, "declares"))
                    return
        seen = 0

        async def limited() -> dict:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise UploadTooLargeError(self._message(seen, "sent at least"))
            return message

        await self.app(scope, limited, send)

    def _message(self, size: int, verb: str) -> str:
        return (
            f"request body {verb} {size} bytes, more than the limit of {self.limit} bytes "
            f"({self.limit / 2**20:.1f} MiB; pickpoint serve --max-upload-mb)"
        )


async def _send_413(send: Any, message: str) -> None:
    import json

    body = json.dumps({"error": {"type": "UploadTooLargeError", "message": message}}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": 413, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def sniff(data: bytes) -> str | None:
    """``"png"``, ``"jpeg"``, ``"npy"`` from the first bytes, or ``None``."""
    if data.startswith(PNG_MAGIC):
        return "png"
    if data.startswith(JPEG_MAGIC):
        return "jpeg"
    if data.startswith(NPY_MAGIC):
        return "npy"
    return None


def _check_kind(field: str, data: bytes, content_type: str | None, allowed: tuple[str, ...]) -> str:
    """The part's format, after its content type and magic bytes (415 otherwise)."""
    wanted = " or ".join(k.upper() if k != "npy" else ".npy" for k in allowed)
    ctype = (content_type or "").split(";")[0].strip().lower()
    if ctype not in _GENERIC_TYPES and not any(ctype in CONTENT_TYPES[k] for k in allowed):
        raise UnsupportedMediaError(
            f"form field {field!r}: content type {ctype!r} is not accepted; expected {wanted}"
        )
    kind = sniff(data)
    if kind not in allowed:
        head = data[:8].hex(" ") if data else "nothing"
        raise UnsupportedMediaError(
            f"form field {field!r}: the file does not start like {wanted} (first bytes: {head})"
        )
    return kind


def header_size(field: str, data: bytes, kind: str) -> tuple[int, int]:
    """(width, height) declared by a PNG or JPEG header, without decoding."""
    if kind == "png":
        if len(data) < 24 or data[12:16] != b"IHDR":
            raise FileFormatError(f"form field {field!r}: malformed PNG (no IHDR chunk)")
        return struct.unpack(">II", data[16:24])
    pos, n = 2, len(data)
    while pos + 4 <= n:
        if data[pos] != 0xFF:
            pos += 1
            continue
        marker = data[pos + 1]
        if marker == 0xFF:
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        if marker in (0xD9, 0xDA):
            break
        (length,) = struct.unpack(">H", data[pos + 2 : pos + 4])
        if marker in _JPEG_SOF and pos + 9 <= n:
            h, w = struct.unpack(">HH", data[pos + 5 : pos + 9])
            return w, h
        pos += 2 + length
    raise FileFormatError(f"form field {field!r}: malformed JPEG (no frame header with a size)")


def check_pixels(field: str, width: int, height: int, max_pixels: int) -> None:
    """Refuse an empty image or one of more than ``max_pixels`` pixels (before decoding)."""
    if width <= 0 or height <= 0:
        raise FileFormatError(
            f"form field {field!r}: the header declares an empty image ({width}x{height})"
        )
    if width * height > max_pixels:
        raise ImageTooLargeError(
            f"form field {field!r}: the image declares {width}x{height} pixels "
            f"({width * height / 1e6:.1f} MP), more than the service's limit of {max_pixels} "
            f"pixels ({max_pixels / 1e6:.1f} MP); refused before decoding (pickpoint serve "
            "--max-pixels)"
        )


def _imdecode(field: str, data: bytes, flags: int) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None or img.size == 0:
        raise FileFormatError(f"form field {field!r}: OpenCV cannot decode the image")
    return img


def decode_color(
    data: bytes, content_type: str | None, max_pixels: int, field: str = "color"
) -> np.ndarray:
    """PNG or JPEG bytes -> (H, W, 3) uint8 RGB."""
    kind = _check_kind(field, data, content_type, ("png", "jpeg"))
    check_pixels(field, *header_size(field, data, kind), max_pixels)
    img = _imdecode(field, data, cv2.IMREAD_UNCHANGED)
    if img.dtype != np.uint8:
        raise DTypeError(f"form field {field!r}: colour must be 8-bit, got {img.dtype}")
    if img.ndim != 3 or img.shape[2] != 3:
        raise ShapeError(
            f"form field {field!r}: colour must have 3 channels, got shape {img.shape} "
            "(send a 4-channel RGB-D PNG as the field 'rgbd')"
        )
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def decode_depth(
    data: bytes, content_type: str | None, max_pixels: int, field: str = "depth"
) -> np.ndarray:
    """16-bit PNG or ``.npy`` uint16 millimetres -> (H, W) uint16."""
    kind = _check_kind(field, data, content_type, ("png", "npy"))
    if kind == "npy":
        depth = _load_npy(field, data, max_pixels)
    else:
        check_pixels(field, *header_size(field, data, kind), max_pixels)
        depth = _imdecode(field, data, cv2.IMREAD_UNCHANGED)
    if depth.ndim != 2:
        raise ShapeError(
            f"form field {field!r}: depth must be single-channel (H, W), got shape {depth.shape}"
        )
    if depth.dtype != np.uint16:
        raise DTypeError(
            f"form field {field!r}: depth must be uint16 millimetres, got {depth.dtype} "
            "(8-bit depth has lost its metric values)"
        )
    return depth


def _load_npy(field: str, data: bytes, max_pixels: int) -> np.ndarray:
    buf = io.BytesIO(data)
    fmt = np.lib.format
    try:
        version = fmt.read_magic(buf)
        read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        shape, _, dtype = read(buf)
    except (ValueError, SyntaxError, struct.error) as exc:
        raise FileFormatError(f"form field {field!r}: not a readable .npy array ({exc})") from None
    if len(shape) != 2:
        raise ShapeError(
            f"form field {field!r}: depth must be (H, W), the .npy header says {shape}"
        )
    if dtype != np.uint16:
        raise DTypeError(
            f"form field {field!r}: depth must be uint16 millimetres, the .npy header says {dtype}"
        )
    check_pixels(field, int(shape[1]), int(shape[0]), max_pixels)
    buf.seek(0)
    try:
        return np.load(buf, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise FileFormatError(f"form field {field!r}: not a readable .npy array ({exc})") from None


def decode_rgbd(
    data: bytes, content_type: str | None, max_pixels: int, field: str = "rgbd"
) -> np.ndarray:
    """A 4-channel PNG as :func:`pickpoint.rgbd.write_rgbd_png` writes it -> (H, W, 4) uint8
    R, G, B, D (the file stores B, G, R, D, as OpenCV writes RGBA)."""
    kind = _check_kind(field, data, content_type, ("png",))
    check_pixels(field, *header_size(field, data, kind), max_pixels)
    img = _imdecode(field, data, cv2.IMREAD_UNCHANGED)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 4:
        raise ShapeError(
            f"form field {field!r}: an RGB-D PNG must be 8-bit with 4 channels (R, G, B, depth "
            f"code), got shape {img.shape} {img.dtype}"
        )
    return np.ascontiguousarray(img[..., [2, 1, 0, 3]])


def _structured(field: str, text: str) -> Any:
    import yaml

    try:
        return json.loads(text)  # JSON first: it is YAML too, and parses 20x faster
    except ValueError:
        pass
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        at = f" at line {where.line + 1}" if where is not None else ""
        raise CalibrationError(f"form field {field!r}: not valid JSON or YAML{at}") from None


def parse_rig(text: str, field: str = "rig") -> Any:
    """JSON/YAML text -> :class:`~pickpoint.rgbd.CameraRig` (its own validation)."""
    from pickpoint.rgbd import CameraRig

    data = _structured(field, text)
    try:
        return CameraRig.from_dict(data)
    except CalibrationError as exc:
        raise CalibrationError(f"form field {field!r}: {exc}") from None


def parse_hand_eye(text: str, field: str = "hand_eye") -> np.ndarray:
    """JSON/YAML text (a 4x4 list or ``{T_base_camera: ...}``) -> checked rigid transform."""
    from pickpoint.rgbd import check_rigid_transform

    data = _structured(field, text)
    if isinstance(data, dict):
        if "T_base_camera" not in data:
            raise CalibrationError(
                f"form field {field!r}: no key 'T_base_camera' (found {sorted(map(str, data))})"
            )
        data = data["T_base_camera"]
    return check_rigid_transform(data, f"form field {field!r}: T_base_camera")


async def read_perceive_form(
    form: Any, base: PerceptionConfig, max_pixels: int, method_of: Any = None
) -> tuple:
    """The frame, per-request settings, rig and hand-eye of a ``/v1/perceive`` form
    (``UploadFile`` parts for the files, text for the rest); ``method_of`` as for
    :func:`~pickpoint.serve.config.apply_settings` (``conf`` moves the method's threshold)."""
    from pickpoint.rgbd import RGBDFrame

    unknown = sorted(k for k in form if k not in FILE_FIELDS + TEXT_FIELDS)
    if unknown:
        raise ConfigError(
            f"{unknown[0]}: unknown form field; expected {', '.join(FILE_FIELDS + TEXT_FIELDS)}"
        )
    files: dict[str, tuple[bytes, str | None]] = {}
    for name in FILE_FIELDS:
        part = form.get(name)
        if part is None:
            continue
        if not isinstance(part, UploadFile):
            raise UnsupportedMediaError(f"form field {name!r} must be a file upload")
        files[name] = (await part.read(), part.content_type)
    texts = {}
    for name in TEXT_FIELDS:
        part = form.get(name)
        if part is not None:
            if isinstance(part, UploadFile):
                part = (await part.read()).decode("utf-8", errors="replace")
            texts[name] = part
    if ("rgbd" in files) == ("color" in files):
        raise ConfigError(
            "color: send either 'color' (PNG/JPEG, with optional 'depth') or 'rgbd' (one "
            "4-channel PNG), not " + ("both" if files.get("rgbd") else "neither")
        )
    if "rgbd" in files and "depth" in files:
        raise ConfigError("depth: an 'rgbd' PNG carries its depth; do not send 'depth' with it")
    config = base
    if "settings" in texts:
        try:
            data = json.loads(texts["settings"])
        except ValueError:
            raise ConfigError("settings: the form field is not valid JSON") from None
        config = apply_settings(base, data, method_of)
    rig = parse_rig(texts["rig"]) if "rig" in texts else None
    T = parse_hand_eye(texts["hand_eye"]) if "hand_eye" in texts else None
    if "rgbd" in files:
        return (
            await asyncio.to_thread(decode_rgbd, *files["rgbd"], max_pixels),
            config,
            rig,
            T,
        )
    if "depth" not in files:
        color = await asyncio.to_thread(decode_color, *files["color"], max_pixels)
        return color, config, rig, T
    # OpenCV releases the GIL while decoding: colour and depth decode in parallel
    color, depth = await asyncio.gather(
        asyncio.to_thread(decode_color, *files["color"], max_pixels),
        asyncio.to_thread(decode_depth, *files["depth"], max_pixels),
    )
    return RGBDFrame(color, depth, rig), config, rig, T


_FILE_PART = {"type": "string", "format": "binary"}
#: OpenAPI description of the ``POST /v1/perceive`` form.
PERCEIVE_BODY = {"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
    "type": "object",
    "properties": {
        "color": {**_FILE_PART, "description": "PNG or JPEG colour image"},
        "depth": {**_FILE_PART, "description": "16-bit PNG or .npy uint16, millimetres"},
        "rgbd": {**_FILE_PART, "description": "one 4-channel PNG (R, G, B, depth code)"},
        "settings": {"type": "string", "description": "JSON object, as PUT /v1/settings"},
        "rig": {"type": "string", "description": "camera rig, JSON or YAML text"},
        "hand_eye": {"type": "string", "description": "T_base_camera 4x4 (metres), JSON/YAML"},
    },
}}}}}  # fmt: skip
