"""Encoded network images as files: write, read back and identify them.

:func:`write_encoded_image` writes an :class:`~pickpoint.rgbd.encodings.Encoding`'s output
(network order) so that Ultralytics' dataloader reads back exactly that array;
:func:`read_encoded_image` reads it and refuses an image of another encoding;
:func:`image_encoding` names the encoding a PNG's pickpoint marker carries. 3-channel encodings
are plain PNGs, 4-channel ones marked PNGs (:mod:`pickpoint.rgbd.encode`). The encodings and
their registry are in :mod:`pickpoint.rgbd.encodings`, which re-exports these functions.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pickpoint.errors import DTypeError, FileFormatError, ShapeError
from pickpoint.rgbd.encode import (
    FAR_MM,
    NEAR_MM,
    RGBD_PNG_KEYWORD,
    _check_range,
    _marker,
    marker_encoding,
    read_marked_png,
    write_marked_png,
)
from pickpoint.rgbd.encodings import BGRD, Encoding, get_encoding
from pickpoint.rgbd.images import read_image, read_png_header

__all__ = ["image_encoding", "read_encoded_image", "write_encoded_image"]


def _check_array(array: np.ndarray, enc: Encoding, path: Path) -> np.ndarray:
    array = np.asarray(array)
    if array.dtype != np.uint8:
        raise DTypeError(f"{path}: a {enc.name!r} image must be uint8, got {array.dtype}")
    if array.ndim != 3 or array.shape[2] != enc.channels or 0 in array.shape:
        raise ShapeError(
            f"{path}: a {enc.describe()} image must be (H, W, {enc.channels}), got shape "
            f"{array.shape}"
        )
    return np.ascontiguousarray(array)


def write_encoded_image(
    path: str | Path,
    array: np.ndarray,
    encoding: str | Encoding,
    near_mm: float = NEAR_MM,
    far_mm: float = FAR_MM,
) -> Path:
    """Write ``array`` (network order, ``encoding.encode``'s output) so that Ultralytics reads
    it back unchanged.

    3 channels: a plain PNG (``cv2.imread(IMREAD_COLOR)`` returns the array). 4 channels: a PNG
    with pickpoint's marker, carrying ``"encoding": name``, the file's channel names, the depth
    code and ``[near_mm, far_mm]`` (``cv2.imread(IMREAD_UNCHANGED)`` returns the array). For
    ``bgrd`` the bytes equal :func:`~pickpoint.rgbd.write_rgbd_png` of the R, G, B, D image.
    """
    enc = get_encoding(encoding)
    path = Path(path)
    array = _check_array(array, enc, path)
    if path.suffix.lower() != ".png":
        raise FileFormatError(f"{path}: encoded network images are written as .png (lossless)")
    _check_range(near_mm, far_mm)
    if enc.channels == 4:
        return write_marked_png(
            path,
            array,
            near_mm,
            far_mm,
            encoding=enc.name,
            channels=enc.file_channels,
            depth_code=enc.depth_code,
        )
    ok, buf = cv2.imencode(".png", array)
    if not ok:
        raise FileFormatError(f"{path}: OpenCV could not encode the image")
    try:
        path.write_bytes(buf.tobytes())
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


def image_encoding(path: str | Path) -> str | None:
    """The encoding named by a PNG's pickpoint marker (``bgrd`` for a marker from before the
    ``encoding`` field), ``None`` for an unmarked or non-PNG file. Reads the header only."""
    return marker_encoding(_marker(read_png_header(path, (RGBD_PNG_KEYWORD,))))


def read_encoded_image(path: str | Path, encoding: str | Encoding) -> np.ndarray:
    """Read an image written by :func:`write_encoded_image` -> (H, W, C) uint8, network order.

    The array is what Ultralytics' dataloader gets from the file. A file marked with another
    encoding is refused (the message names both); an unmarked 4-channel PNG is accepted only
    as ``bgrd`` (files from before the marker, :func:`~pickpoint.rgbd.read_rgbd_png`'s rules).

    Raises:
        FileFormatError: missing, not a PNG (4 channels), undecodable, another encoding.
        ShapeError: a channel count other than the encoding's.
    """
    enc = get_encoding(encoding)
    path = Path(path)
    if enc.channels == 4:
        return read_marked_png(path, enc.name, allow_unmarked=enc.name == BGRD.name)
    if path.is_file():
        found = image_encoding(path)
        if found is not None and found != enc.name:
            raise FileFormatError(
                f"{path}: the image is marked as encoding {found!r} but {enc.describe()} was "
                f"expected; read it as {found!r} or write it again with encoding {enc.name!r}"
            )
    return read_image(path, cv2.IMREAD_COLOR, f"{enc.name!r} image")
