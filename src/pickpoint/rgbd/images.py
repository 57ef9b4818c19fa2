"""Bounded image reading: an image's declared size is checked before any pixel is decoded.

A PNG of a few hundred kilobytes can declare 15000 x 15000 pixels of zeros and decode to
gigabytes (a "decompression bomb"); a frame from a misconfigured camera can be just as large.
Every image pickpoint reads (:func:`~pickpoint.rgbd.frame.read_color`,
:func:`~pickpoint.rgbd.frame.read_depth`, :func:`~pickpoint.rgbd.encode.read_rgbd_png`) goes
through :func:`read_image`, which reads the width and height from the file header, without
decoding, and refuses more than :func:`max_pixels` pixels:

* PNG: the ``IHDR`` chunk (:func:`read_png_header`, which also returns the ``tEXt`` chunks
  before the image data, where pickpoint's RGB-D marker lives);
* JPEG (frame header), TIFF (first IFD, classic and BigTIFF), BMP, WebP: parsed here too,
  because Pillow's ``Image.open`` is patched by Ultralytics to install a HEIF plugin from the
  network when it cannot identify a file; formats without a known header are refused;
* ``.npy`` depth: the array header (:func:`npy_shape`).

The limit is :data:`MAX_PIXELS` (64 megapixels: an 8000 x 6000 frame, 48 MP, fits), or the
environment variable :data:`MAX_PIXELS_ENV` (``PICKPOINT_MAX_PIXELS``) when set.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pickpoint.errors import ConfigError, FileFormatError

__all__ = [
    "MAX_PIXELS",
    "MAX_PIXELS_ENV",
    "PNG_SIGNATURE",
    "PngHeader",
    "check_pixels",
    "image_size",
    "max_pixels",
    "npy_shape",
    "read_image",
    "read_png_header",
]

#: Largest image (width x height) pickpoint decodes unless ``PICKPOINT_MAX_PIXELS`` says otherwise.
MAX_PIXELS = 64_000_000
#: Environment variable overriding :data:`MAX_PIXELS` (a positive integer).
MAX_PIXELS_ENV = "PICKPOINT_MAX_PIXELS"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: ``tEXt`` chunks longer than this are skipped unread (pickpoint's marker is ~120 bytes).
_MAX_TEXT_CHUNK = 1 << 16
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # PNG colour type -> channels (palette: indices)


def max_pixels() -> int:
    """The pixel limit in force: ``$PICKPOINT_MAX_PIXELS`` if set, else :data:`MAX_PIXELS`."""
    raw = os.environ.get(MAX_PIXELS_ENV, "").strip()
    if not raw:
        return MAX_PIXELS
    try:
        limit = int(raw.replace("_", ""))
    except ValueError:
        limit = 0
    if limit <= 0:
        raise ConfigError(f"{MAX_PIXELS_ENV}={raw!r} must be a positive integer (pixels)")
    return limit


def check_pixels(path: str | Path, width: int, height: int, what: str = "image") -> None:
    """Raise :class:`FileFormatError` when ``width * height`` exceeds :func:`max_pixels`."""
    limit = max_pixels()
    if width * height > limit:
        raise FileFormatError(
            f"{path}: {what} declares {width}x{height} pixels ({width * height / 1e6:.1f} MP), "
            f"more than the limit of {limit} pixels ({limit / 1e6:.1f} MP); refused before "
            f"decoding (a decompression bomb or a wrong file?). Raise the limit with the "
            f"environment variable {MAX_PIXELS_ENV} if the image is genuine"
        )


@dataclass(frozen=True)
class PngHeader:
    """What a PNG says about itself before its first ``IDAT`` chunk.

    Attributes:
        width, height: pixels, from ``IHDR``.
        bit_depth: bits per sample (1, 2, 4, 8, 16).
        color_type: 0 grey, 2 RGB, 3 palette, 4 grey + alpha, 6 RGBA.
        text: ``tEXt`` keyword -> text (Latin-1) of the chunks asked for, with a valid CRC.
    """

    width: int
    height: int
    bit_depth: int
    color_type: int
    text: dict[str, str] = field(default_factory=dict)

    @property
    def channels(self) -> int:
        """Samples per pixel as stored (a palette image stores 1 index)."""
        return _CHANNELS.get(self.color_type, 0)


def read_png_header(path: str | Path, keywords: tuple[str, ...] = ()) -> PngHeader | None:
    """Parse a PNG's chunks up to the first ``IDAT`` without decoding; ``None`` if not a PNG.

    Only ``IHDR`` and the ``tEXt`` chunks whose keyword is in ``keywords`` are read; other
    chunks are skipped with a seek, so the cost is a few small reads whatever the image size.

    Raises:
        FileFormatError: the file starts like a PNG but its header is truncated or malformed.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            if f.read(8) != PNG_SIGNATURE:
                return None
            return _read_chunks(f, path, {k.encode("latin-1") for k in keywords})
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _read_chunks(f, path: Path, keywords: set[bytes]) -> PngHeader:
    head = f.read(8 + 13 + 4)
    if len(head) < 25 or head[4:8] != b"IHDR" or struct.unpack(">I", head[:4])[0] != 13:
        raise FileFormatError(f"{path}: malformed PNG (no 13-byte IHDR chunk after the signature)")
    width, height, bit_depth, color_type = struct.unpack(">IIBB", head[8:18])
    if width == 0 or height == 0:
        raise FileFormatError(f"{path}: PNG declares an empty image ({width}x{height})")
    text: dict[str, str] = {}
    while True:
        hdr = f.read(8)
        if len(hdr) < 8:
            break
        length, ctype = struct.unpack(">I", hdr[:4])[0], hdr[4:]
        if ctype in (b"IDAT", b"IEND") or length > 0x7FFFFFFF:
            break
        if ctype == b"tEXt" and keywords and length <= _MAX_TEXT_CHUNK:
            data, crc = f.read(length), f.read(4)
            key, sep, value = data.partition(b"\0")
            if sep and key in keywords and crc == struct.pack(">I", zlib.crc32(ctype + data)):
                text[key.decode("latin-1")] = value.decode("latin-1")
        else:
            f.seek(length + 4, os.SEEK_CUR)
    return PngHeader(width, height, bit_depth, color_type, text)


def npy_shape(path: str | Path) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) from a ``.npy`` header, without reading the array."""
    path = Path(path)
    fmt = np.lib.format
    try:
        with path.open("rb") as f:
            version = fmt.read_magic(f)
            read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
            shape, _, dtype = read(f)
    except (OSError, ValueError, SyntaxError) as exc:
        raise FileFormatError(f"{path}: not a readable .npy array ({exc})") from None
    return tuple(int(n) for n in shape), dtype


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) declared by an image file's header, without decoding it.

    Reads PNG, JPEG, TIFF (classic and BigTIFF), BMP and WebP headers; a few small reads.

    Raises:
        FileFormatError: another format, or a header too short or malformed to give a size.
    """
    path = Path(path)
    png = read_png_header(path)
    if png is not None:
        return png.width, png.height
    try:
        with path.open("rb") as f:
            size = _header_size(f)
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (struct.error, ValueError, IndexError):
        size = None
    if size is None:
        raise FileFormatError(
            f"{path}: not a readable image (no PNG, JPEG, TIFF, BMP or WebP header giving its "
            "size; pickpoint checks the size before decoding, so other formats are refused)"
        )
    if size[0] <= 0 or size[1] <= 0:
        raise FileFormatError(f"{path}: image header declares an empty image ({size[0]}x{size[1]})")
    return size


def _header_size(f) -> tuple[int, int] | None:
    head = f.read(32)
    if head[:2] == b"\xff\xd8":
        return _jpeg_size(f)
    if head[:4] in (b"II*\0", b"MM\0*", b"II+\0", b"MM\0+"):
        return _tiff_size(f, head)
    if head[:2] == b"BM" and len(head) >= 26:
        dib = struct.unpack("<I", head[14:18])[0]
        if dib == 12:  # BITMAPCOREHEADER
            return struct.unpack("<HH", head[18:22])
        w, h = struct.unpack("<ii", head[18:26])
        return w, abs(h)  # negative height = top-down rows
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return _webp_size(head)
    return None


_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg_size(f) -> tuple[int, int] | None:
    f.seek(2)
    stray = 0
    while True:
        byte = f.read(1)
        if not byte:
            return None
        if byte != b"\xff":
            stray += 1  # stray byte between segments: resynchronise on the next 0xFF
            if stray > _MAX_TEXT_CHUNK:
                return None
            continue
        marker = f.read(1)
        while marker == b"\xff":
            marker = f.read(1)
        if not marker:
            return None
        m = marker[0]
        if m == 0xD8 or m == 0x01 or 0xD0 <= m <= 0xD7:
            continue  # stand-alone markers
        if m in (0xD9, 0xDA):
            return None  # end of image / start of scan before any frame header
        length = struct.unpack(">H", f.read(2))[0]
        if m in _JPEG_SOF:
            _, h, w = struct.unpack(">BHH", f.read(5))
            return (w, h) if h else None  # height 0 = defined later by DNL: not supported
        f.seek(length - 2, os.SEEK_CUR)


def _tiff_size(f, head: bytes) -> tuple[int, int] | None:
    e = "<" if head[:2] == b"II" else ">"
    big = head[2:4] in (b"+\0", b"\0+")
    f.seek(8 if big else 4)
    offset = struct.unpack(e + ("Q" if big else "I"), f.read(8 if big else 4))[0]
    f.seek(offset)
    count = struct.unpack(e + ("Q" if big else "H"), f.read(8 if big else 2))[0]
    entry, fmt = (20, e + "HHQ8s") if big else (12, e + "HHI4s")
    size: dict[int, int] = {}
    for _ in range(min(count, 4096)):
        raw = f.read(entry)
        if len(raw) < entry:
            break
        tag, typ, _, value = struct.unpack(fmt, raw)
        if tag in (256, 257):
            code = {3: "H", 4: "I", 16: "Q"}.get(typ)
            if code is None:
                return None
            size[tag] = struct.unpack_from(e + code, value)[0]
    return (size[256], size[257]) if len(size) == 2 else None


def _webp_size(head: bytes) -> tuple[int, int] | None:
    kind = head[12:16]
    if kind == b"VP8X":
        w = int.from_bytes(head[24:27], "little") + 1
        h = int.from_bytes(head[27:30], "little") + 1
        return w, h
    if kind == b"VP8L" and head[20] == 0x2F:
        bits = int.from_bytes(head[21:25], "little")
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if kind == b"VP8 " and head[23:26] == b"\x9d\x01\x2a":
        w, h = struct.unpack("<HH", head[26:30])
        return w & 0x3FFF, h & 0x3FFF
    return None


def read_image(path: str | Path, flags: int, what: str = "image") -> np.ndarray:
    """``cv2.imread(path, flags)`` after checking the declared size against :func:`max_pixels`.

    Args:
        path: image file.
        flags: OpenCV ``IMREAD_*`` flags.
        what: the image's role in error messages ("colour image", "depth image", ...).

    Returns:
        The array OpenCV decodes (BGR(A) channel order, as ``cv2.imread`` gives it).

    Raises:
        FileFormatError: missing file, a directory, unreadable header, too many pixels, or a
            file OpenCV cannot decode; every message names ``path``.
    """
    path = Path(path)
    if path.is_dir():
        raise FileFormatError(f"{path}: is a directory, expected a {what} file")
    if not path.is_file():
        raise FileFormatError(f"{path}: {what} not found")
    width, height = image_size(path)
    check_pixels(path, width, height, what)
    return _decode(path, flags, what)


def _decode(path: Path, flags: int, what: str) -> np.ndarray:
    try:
        img = cv2.imread(str(path), flags)
    except cv2.error as exc:
        detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise FileFormatError(f"{path}: OpenCV cannot decode the {what} ({detail})") from None
    if img is None or img.size == 0:
        raise FileFormatError(f"{path}: not a readable {what}")
    return img
