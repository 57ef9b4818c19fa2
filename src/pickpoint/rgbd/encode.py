"""Network encodings of RGB-D frames and the 4-channel PNG Ultralytics trains on.

Channel order (docs/decisions.md, "4-channel order"):

* ``fuse_rgbd`` returns **R, G, B, D** (the package's RGB convention, depth last).
* ``write_rgbd_png`` stores that as an ordinary **RGBA PNG** (alpha = encoded depth), so any
  viewer shows the colour correctly.
* Ultralytics 8.4 reads images with more than 3 channels via ``cv2.imread(IMREAD_UNCHANGED)``
  and does not reverse them, so the training tensor holds **B, G, R, D**;
  ``to_network_order`` gives exactly that array for inference.

The marker: an RGBA PNG's alpha is usually opacity, not depth. So ``write_rgbd_png`` puts a
``tEXt`` chunk with keyword :data:`RGBD_PNG_KEYWORD` (``pickpoint``) right after ``IHDR``,
holding a small JSON (:func:`rgbd_png_marker`): ``{"rgbd": 1, "channels": "R,G,B,D",
"depth_code": "linear 1..255, 0 = none", "near_mm": ..., "far_mm": ..., "encoding": "bgrd"}``.
``channels`` names what the PNG's R, G, B, A samples hold; ``encoding`` names the network input
encoding of :mod:`pickpoint.rgbd.encodings` the image is written in (this file's B, G, R, D is
``bgrd``; other 4-channel encodings such as ``ctd`` use the same marker with their own name).
A marker without ``encoding`` (written before that field existed) means ``bgrd``. Decoders ignore
ancillary chunks, so OpenCV (and so Ultralytics) decodes the same pixels. ``read_rgbd_png``
reads a marked ``bgrd`` PNG as R, G, B, D and refuses one marked with another encoding; an
unmarked one whose fourth channel is constant (an ordinary RGBA PNG, alpha 255) is refused; an
unmarked one with a varying fourth channel (written before the marker existed) is read, with one
warning per process.
"""

from __future__ import annotations

import json
import struct
import warnings
import zlib
from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import ConfigError, DTypeError, FileFormatError, PickpointError, ShapeError
from pickpoint.rgbd.frame import RGBDFrame
from pickpoint.rgbd.images import PNG_SIGNATURE, PngHeader, read_image, read_png_header

__all__ = [
    "NEAR_MM",
    "FAR_MM",
    "encode_depth",
    "decode_depth",
    "fuse_rgbd",
    "to_network_order",
    "write_rgbd_png",
    "read_rgbd_png",
    "is_rgbd_png",
    "rgbd_png_marker",
    "marker_encoding",
    "write_marked_png",
    "read_marked_png",
    "RGBD_PNG_KEYWORD",
    "UnmarkedRGBDWarning",
]

#: Working range of the eye-in-hand camera, seed 002 §2.2.2 (d_L, d_H = 30-100 cm).
NEAR_MM = 300.0
FAR_MM = 1000.0


def _check_range(near_mm: float, far_mm: float) -> None:
    if not (np.isfinite(near_mm) and np.isfinite(far_mm) and 0 <= near_mm < far_mm):
        raise ConfigError(f"depth range must satisfy 0 <= near < far, got [{near_mm}, {far_mm}]")


def encode_depth(
    depth_mm: np.ndarray, near_mm: float = NEAR_MM, far_mm: float = FAR_MM
) -> np.ndarray:
    """Encode metric depth as 8 bits for a network (seed 000 §2.2.1).

    Depths inside ``[near_mm, far_mm]`` map linearly to 1..255 (near -> 1, far -> 255); no
    reading and depths outside the range ("too close and too far are discarded") map to 0.

    Args:
        depth_mm: (H, W) uint16 millimetres, 0 = no reading.

    Returns:
        (H, W) uint8. Resolution is ``(far - near) / 254`` mm per level (2.76 mm by default).
    """
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2:
        raise ShapeError(f"depth must be (H, W), got shape {depth_mm.shape}")
    if depth_mm.dtype != np.uint16:
        raise DTypeError(f"depth must be uint16 millimetres, got {depth_mm.dtype}")
    _check_range(near_mm, far_mm)
    return _depth_lut(float(near_mm), float(far_mm))[depth_mm]


@lru_cache(maxsize=8)
def _depth_lut(near_mm: float, far_mm: float) -> np.ndarray:
    """(65536,) uint8 code of every uint16 depth: one gather encodes a frame (~1 ms at VGA)."""
    d = np.arange(65536, dtype=np.float64)
    valid = (d > 0) & (d >= near_mm) & (d <= far_mm)
    code = np.rint((d - near_mm) * (254.0 / (far_mm - near_mm))) + 1.0
    lut = np.where(valid, code, 0).astype(np.uint8)
    lut.setflags(write=False)
    return lut


def decode_depth(code: np.ndarray, near_mm: float = NEAR_MM, far_mm: float = FAR_MM) -> np.ndarray:
    """Inverse of :func:`encode_depth`: (H, W) uint8 -> float32 mm, NaN where the code is 0."""
    code = np.asarray(code)
    if code.dtype != np.uint8:
        raise DTypeError(f"encoded depth must be uint8, got {code.dtype}")
    _check_range(near_mm, far_mm)
    mm = near_mm + (code.astype(np.float32) - 1.0) * np.float32((far_mm - near_mm) / 254.0)
    return np.where(code > 0, mm, np.nan).astype(np.float32)


def fuse_rgbd(frame: RGBDFrame, near_mm: float = NEAR_MM, far_mm: float = FAR_MM) -> np.ndarray:
    """Single-stream RGB-D fusion of seed 000 §2.2.1: colour plus encoded depth.

    The frame is registered to the colour camera first when its rig says so.

    Returns:
        (H, W, 4) uint8, channels R, G, B, D with D = :func:`encode_depth`.
    """
    frame = frame.registered()
    depth = encode_depth(frame.depth, near_mm, far_mm)
    return np.concatenate([frame.color, depth[..., None]], axis=2)


def to_network_order(rgbd: np.ndarray) -> np.ndarray:
    """R, G, B, D -> B, G, R, D: the array Ultralytics' dataloader builds from our PNGs."""
    rgbd = _check_rgbd(rgbd)
    return np.ascontiguousarray(rgbd[..., [2, 1, 0, 3]])


def _check_rgbd(rgbd: np.ndarray) -> np.ndarray:
    rgbd = np.asarray(rgbd)
    if rgbd.ndim != 3 or rgbd.shape[2] != 4:
        raise ShapeError(f"RGB-D image must be (H, W, 4), got shape {rgbd.shape}")
    if rgbd.dtype != np.uint8:
        raise DTypeError(f"RGB-D image must be uint8, got {rgbd.dtype}")
    return rgbd


#: ``tEXt`` keyword of the marker chunk ``write_rgbd_png`` puts in every PNG it writes.
RGBD_PNG_KEYWORD = "pickpoint"
_IHDR_END = len(PNG_SIGNATURE) + 4 + 4 + 13 + 4  # signature, length, type, data, CRC


class UnmarkedRGBDWarning(UserWarning):
    """A 4-channel PNG without pickpoint's marker was read as R, G, B, D."""


#: ``encoding`` of the marker :func:`write_rgbd_png` writes (and of a marker without one).
BGRD_ENCODING = "bgrd"
_BGRD_FILE_CHANNELS = "R,G,B,D"
_BGRD_DEPTH_CODE = "linear 1..255, 0 = none"


@lru_cache(maxsize=32)
def _marker_chunk(
    near_mm: float,
    far_mm: float,
    encoding: str = BGRD_ENCODING,
    channels: str = _BGRD_FILE_CHANNELS,
    depth_code: str = _BGRD_DEPTH_CODE,
) -> bytes:
    """The complete ``tEXt`` chunk (length, type, data, CRC) of the RGB-D marker."""
    info = {
        "rgbd": 1,
        "channels": channels,
        "depth_code": depth_code,
        "near_mm": near_mm,
        "far_mm": far_mm,
        "encoding": encoding,
    }
    data = RGBD_PNG_KEYWORD.encode("latin-1") + b"\0" + json.dumps(info).encode("ascii")
    return (
        struct.pack(">I", len(data))
        + b"tEXt"
        + data
        + struct.pack(">I", zlib.crc32(b"tEXt" + data))
    )


def write_marked_png(
    path: str | Path,
    network: np.ndarray,
    near_mm: float = NEAR_MM,
    far_mm: float = FAR_MM,
    encoding: str = BGRD_ENCODING,
    channels: str = _BGRD_FILE_CHANNELS,
    depth_code: str = _BGRD_DEPTH_CODE,
) -> Path:
    """Write an (H, W, 4) uint8 array *in network order* as a marked 4-channel PNG.

    ``cv2.imread(path, IMREAD_UNCHANGED)`` (Ultralytics' reader for more than 3 channels) gives
    ``network`` back exactly. ``encoding``, ``channels`` (what the PNG's R, G, B, A samples hold)
    and ``depth_code`` go into the marker. :func:`write_rgbd_png` and
    :func:`pickpoint.rgbd.encodings.write_encoded_image` are built on this.
    """
    path = Path(path)
    network = _check_rgbd(network)
    if path.suffix.lower() != ".png":
        raise FileFormatError(f"{path}: 4-channel images must be written as .png (lossless)")
    _check_range(near_mm, far_mm)
    # cv2 stores arrays as BGRA, so B, G, R, D in memory gives R, G, B, A in the file.
    ok, buf = cv2.imencode(".png", network)
    if not ok:
        raise FileFormatError(f"{path}: OpenCV could not encode the image")
    png = memoryview(buf).cast("B")
    if bytes(png[:8]) != PNG_SIGNATURE or bytes(png[12:16]) != b"IHDR":
        raise FileFormatError(f"{path}: OpenCV's PNG does not start with IHDR")
    marker = _marker_chunk(float(near_mm), float(far_mm), encoding, channels, depth_code)
    try:
        path.write_bytes(b"".join((png[:_IHDR_END], marker, png[_IHDR_END:])))
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


def write_rgbd_png(
    path: str | Path, rgbd: np.ndarray, near_mm: float = NEAR_MM, far_mm: float = FAR_MM
) -> Path:
    """Write an (H, W, 4) uint8 R, G, B, D image as a marked RGBA PNG (alpha = depth code).

    Args:
        path: ``.png`` file to write.
        rgbd: (H, W, 4) uint8, channels R, G, B, D (:func:`fuse_rgbd`).
        near_mm, far_mm: the depth range of the code (:func:`encode_depth`), stored in the marker.

    The PNG is OpenCV's encoding plus the marker chunk after ``IHDR``; see the module docstring.
    It is the ``bgrd`` encoding's file (:mod:`pickpoint.rgbd.encodings`).
    """
    path = Path(path)
    rgbd = _check_rgbd(rgbd)
    if path.suffix.lower() != ".png":
        raise FileFormatError(f"{path}: 4-channel images must be written as .png (lossless)")
    return write_marked_png(path, to_network_order(rgbd), near_mm, far_mm)


def rgbd_png_marker(path: str | Path) -> dict[str, Any] | None:
    """The marker JSON of a PNG written by :func:`write_rgbd_png`, or ``None`` when unmarked.

    Reads only the chunks before the image data. Raises :class:`FileFormatError` for a
    missing file or a malformed PNG header; a file that is not a PNG gives ``None``.
    """
    return _marker(read_png_header(path, (RGBD_PNG_KEYWORD,)))


def _marker(header: PngHeader | None) -> dict[str, Any] | None:
    text = header.text.get(RGBD_PNG_KEYWORD) if header is not None else None
    if text is None:
        return None
    try:
        info = json.loads(text)
    except ValueError:
        return None
    return info if isinstance(info, dict) and info.get("rgbd") == 1 else None


def is_rgbd_png(path: str | Path) -> bool:
    """True when ``path`` is a PNG carrying pickpoint's RGB-D marker (cheap: header only).

    False for unmarked, non-PNG, missing or unreadable files.
    """
    try:
        return rgbd_png_marker(path) is not None
    except PickpointError:
        return False


_warned_unmarked = False


def marker_encoding(marker: dict[str, Any] | None) -> str | None:
    """The encoding a marker names: its ``encoding`` field, ``bgrd`` for a marker from before
    that field existed, ``None`` for no marker."""
    if marker is None:
        return None
    name = marker.get("encoding", BGRD_ENCODING)
    return name if isinstance(name, str) else repr(name)


def read_marked_png(
    path: str | Path, encoding: str = BGRD_ENCODING, allow_unmarked: bool = True
) -> np.ndarray:
    """Read a 4-channel marked PNG -> (H, W, 4) uint8 *in network order* (as ``cv2.imread``).

    Refuses a PNG whose marker names another encoding than ``encoding`` (both are named). An
    unmarked PNG is read under :func:`read_rgbd_png`'s rules when ``allow_unmarked`` (only for
    ``bgrd``, the one encoding that existed before the marker), refused otherwise.
    """
    global _warned_unmarked
    path = Path(path)
    header = read_png_header(path, (RGBD_PNG_KEYWORD,)) if path.is_file() else None
    if path.is_file() and header is None:
        raise FileFormatError(
            f"{path}: not a PNG; 4-channel network images are PNGs written by pickpoint "
            "(write_rgbd_png, write_encoded_image)"
        )
    marker = _marker(header)
    found = marker_encoding(marker)
    if found is not None and found != encoding:
        raise FileFormatError(
            f"{path}: the image is marked as encoding {found!r} but {encoding!r} was expected; "
            f"read it as {found!r} or write it again with encoding {encoding!r}"
        )
    if marker is None and path.is_file() and not allow_unmarked:
        raise FileFormatError(
            f"{path}: 4-channel PNG without pickpoint's marker; a {encoding!r} image is written "
            "by pickpoint.rgbd.encodings.write_encoded_image (pickpoint synth --encoding "
            f"{encoding})"
        )
    img = read_image(path, cv2.IMREAD_UNCHANGED, "4-channel image")
    if img.ndim != 3 or img.shape[2] != 4 or img.dtype != np.uint8:
        raise ShapeError(
            f"{path}: expected an 8-bit 4-channel PNG ({encoding}), got shape {img.shape} "
            f"{img.dtype}"
        )
    if marker is None:
        lo, hi, _, _ = cv2.minMaxLoc(img[..., 3])
        if lo == hi:
            raise FileFormatError(
                f"{path}: 4-channel PNG without pickpoint's RGB-D marker whose 4th channel is "
                f"constant ({int(lo)}): an ordinary RGBA alpha, not a depth code. Write RGB-D "
                "images with pickpoint.rgbd.write_rgbd_png, or read this one as colour"
            )
        if not _warned_unmarked:
            _warned_unmarked = True
            warnings.warn(
                f"{path}: 4-channel PNG not marked as pickpoint RGB-D (written before the marker "
                "or by another tool); its 4th channel is read as the depth code. Warned once.",
                UnmarkedRGBDWarning,
                stacklevel=3,
            )
    return img


def read_rgbd_png(path: str | Path) -> np.ndarray:
    """Read a 4-channel PNG written by :func:`write_rgbd_png` -> (H, W, 4) uint8 R, G, B, D.

    The declared size is checked before decoding (:mod:`pickpoint.rgbd.images`).

    Raises:
        FileFormatError: missing, not a PNG, too many pixels, undecodable; marked with another
            encoding than ``bgrd`` (e.g. a ``ctd`` image: read it with
            :func:`pickpoint.rgbd.encodings.read_encoded_image`); or unmarked with a constant
            fourth channel (an ordinary RGBA PNG: its alpha is not a depth code).
        ShapeError: not an 8-bit 4-channel PNG.

    Warns:
        UnmarkedRGBDWarning: once per process, for an unmarked PNG whose fourth channel varies.
    """
    img = read_marked_png(path, BGRD_ENCODING, allow_unmarked=True)
    return np.ascontiguousarray(img[..., [2, 1, 0, 3]])
