"""Bounded image reading: declared sizes are checked before decoding; bombs are refused."""

import struct
import subprocess
import sys
import zlib

import cv2
import numpy as np
import pytest

from pickpoint.errors import ConfigError, FileFormatError, ShapeError
from pickpoint.rgbd import (
    MAX_PIXELS,
    MAX_PIXELS_ENV,
    RGBDFrame,
    image_size,
    max_pixels,
    read_color,
    read_depth,
    read_rgbd_png,
)
from pickpoint.rgbd.images import npy_shape, read_png_header


def chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_bytes(width, height, color_type=2, bit_depth=8, idat=None):
    """A PNG whose IHDR declares ``width x height``; by default a tiny IDAT of a few rows."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, color_type, 0, 0, 0)
    idat = zlib.compress(b"\0" * 4096) if idat is None else idat
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


@pytest.mark.parametrize(
    "reader, color_type, bit_depth, what",
    [
        (read_color, 2, 8, "colour image"),
        (read_depth, 0, 16, "depth image"),
        (read_rgbd_png, 6, 8, "4-channel image"),
    ],
)
def test_bomb_png_is_refused_from_its_header(tmp_path, reader, color_type, bit_depth, what):
    path = tmp_path / "bomb.png"
    path.write_bytes(png_bytes(50000, 50000, color_type, bit_depth))
    assert path.stat().st_size < 200
    expected = (
        f"{path}: {what} declares 50000x50000 pixels (2500.0 MP), more than the limit of "
        f"{MAX_PIXELS} pixels (64.0 MP); refused before decoding"
    )
    with pytest.raises(FileFormatError) as info:
        reader(path)
    assert str(info.value).startswith(expected), info.value
    assert MAX_PIXELS_ENV in str(info.value)


BOMB_SCRIPT = r"""
import resource, struct, sys, zlib
from pickpoint.errors import FileFormatError
from pickpoint.rgbd import read_color
w = h = 10000  # 100 MP of zeros: 300 MB decoded, ~0.3 MB on disk
co = zlib.compressobj(6)
rows = b"\0" * ((1 + 3 * w) * 1000)
idat = b"".join([co.compress(rows) for _ in range(h // 1000)] + [co.flush()])
def chunk(k, d):
    return struct.pack(">I", len(d)) + k + d + struct.pack(">I", zlib.crc32(k + d))
ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
path = sys.argv[1]
open(path, "wb").write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat)
                       + chunk(b"IEND", b""))
del rows, idat
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    read_color(path)
    print("DECODED")
except FileFormatError as exc:
    print("REFUSED", exc)
print("GROWTH_KB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)
"""


def test_real_bomb_is_refused_without_allocating(tmp_path):
    """A real 100 MP bomb (zeros that deflate 1000:1): peak memory does not grow by its size."""
    path = tmp_path / "bomb.png"
    out = subprocess.run(
        [sys.executable, "-c", BOMB_SCRIPT, str(path)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert path.stat().st_size < 1_000_000
    assert "REFUSED" in out.stdout and "10000x10000" in out.stdout, out.stdout
    growth_kb = int(out.stdout.split("GROWTH_KB")[1])
    assert growth_kb < 50_000, out.stdout  # decoding would need 300 MB


def test_48_megapixel_frame_loads_within_the_limit(tmp_path):
    img = np.zeros((6000, 8000, 3), np.uint8)
    img[::97, ::89] = (10, 200, 30)
    assert cv2.imwrite(str(tmp_path / "big.png"), img)
    rgb = read_color(tmp_path / "big.png")
    assert rgb.shape == (6000, 8000, 3)
    assert rgb[0, 0].tolist() == [30, 200, 10]  # BGR on disk -> RGB


def test_limit_is_overridable_by_environment(tmp_path, monkeypatch):
    path = tmp_path / "c.png"
    cv2.imwrite(str(path), np.zeros((30, 40, 3), np.uint8))
    assert max_pixels() == MAX_PIXELS == 64_000_000
    monkeypatch.setenv(MAX_PIXELS_ENV, "1000")
    with pytest.raises(FileFormatError, match=r"40x30 pixels .* limit of 1000 pixels"):
        read_color(path)
    monkeypatch.setenv(MAX_PIXELS_ENV, "1_200")
    assert read_color(path).shape == (30, 40, 3)
    monkeypatch.setenv(MAX_PIXELS_ENV, "lots")
    with pytest.raises(ConfigError, match=f"{MAX_PIXELS_ENV}='lots' must be a positive integer"):
        read_color(path)


def test_header_sizes_of_every_supported_format(tmp_path):
    img = np.random.default_rng(0).integers(0, 256, (21, 37, 3), dtype=np.uint8)
    for ext, params in [
        (".png", []),
        (".jpg", []),
        (".tif", []),
        (".bmp", []),
        (".webp", [cv2.IMWRITE_WEBP_QUALITY, 80]),  # lossy VP8
        (".webp", [cv2.IMWRITE_WEBP_QUALITY, 101]),  # lossless VP8L
    ]:
        path = tmp_path / f"a{ext}"
        assert cv2.imwrite(str(path), img, params)
        assert image_size(path) == (37, 21), ext
    cv2.imwrite(str(tmp_path / "d.tif"), np.ones((21, 37), np.uint16))
    assert image_size(tmp_path / "d.tif") == (37, 21)
    # Big-endian classic TIFF, hand-made: one IFD with ImageWidth (SHORT) and ImageLength (LONG).
    ifd = struct.pack(">H", 2) + struct.pack(">HHIHH", 256, 3, 1, 37, 0)
    ifd += struct.pack(">HHII", 257, 4, 1, 21) + struct.pack(">I", 0)
    (tmp_path / "be.tif").write_bytes(b"MM\0*" + struct.pack(">I", 8) + ifd)
    assert image_size(tmp_path / "be.tif") == (37, 21)


def test_unknown_or_broken_headers_are_refused(tmp_path):
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    with pytest.raises(FileFormatError, match=r"junk.png: not a readable image \(no PNG, JPEG"):
        read_color(tmp_path / "junk.png")
    (tmp_path / "cut.png").write_bytes(b"\x89PNG\r\n\x1a\n\0\0\0\x0dIH")
    with pytest.raises(FileFormatError, match="cut.png: malformed PNG"):
        read_color(tmp_path / "cut.png")
    (tmp_path / "zero.png").write_bytes(png_bytes(0, 10))
    with pytest.raises(FileFormatError, match=r"zero.png: PNG declares an empty image \(0x10\)"):
        read_color(tmp_path / "zero.png")
    (tmp_path / "cut.jpg").write_bytes(b"\xff\xd8\xff\xe0\0\x10JFIF")
    with pytest.raises(FileFormatError, match="cut.jpg: not a readable image"):
        read_color(tmp_path / "cut.jpg")
    (tmp_path / "dir.png").mkdir()
    with pytest.raises(FileFormatError, match="dir.png: is a directory"):
        read_color(tmp_path / "dir.png")


def test_undecodable_png_with_a_valid_header(tmp_path):
    path = tmp_path / "trunc.png"
    path.write_bytes(png_bytes(64, 48, idat=b"garbage"))
    with pytest.raises(FileFormatError, match="trunc.png"):
        read_color(path)


def test_npy_depth_header_is_checked_before_loading(tmp_path):
    header = "{'descr': '<u2', 'fortran_order': False, 'shape': (50000, 50000), }"
    header = header.ljust(117) + "\n"
    magic = b"\x93NUMPY\x01\x00" + struct.pack("<H", 118)
    (tmp_path / "bomb.npy").write_bytes(magic + header.encode())
    assert npy_shape(tmp_path / "bomb.npy")[0] == (50000, 50000)
    with pytest.raises(FileFormatError, match=r"bomb.npy: depth array declares 50000x50000"):
        read_depth(tmp_path / "bomb.npy")
    np.save(tmp_path / "cube.npy", np.ones((2, 3, 4), np.uint16))
    with pytest.raises(ShapeError, match=r"cube.npy: depth must be single-channel"):
        read_depth(tmp_path / "cube.npy")


def test_png_header_reads_only_requested_text(tmp_path):
    text = chunk(b"tEXt", b"pickpoint\0{}") + chunk(b"tEXt", b"Author\0me")
    data = png_bytes(5, 4)
    (tmp_path / "t.png").write_bytes(data[:33] + text + data[33:])
    header = read_png_header(tmp_path / "t.png", ("pickpoint",))
    assert (header.width, header.height, header.channels) == (5, 4, 3)
    assert header.text == {"pickpoint": "{}"}
    assert read_png_header(tmp_path / "t.png").text == {}
    bad_crc = chunk(b"tEXt", b"pickpoint\0{}")[:-1] + b"\0"
    (tmp_path / "crc.png").write_bytes(data[:33] + bad_crc + data[33:])
    assert read_png_header(tmp_path / "crc.png", ("pickpoint",)).text == {}


def test_zero_size_frames_are_refused():
    with pytest.raises(ShapeError, match=r"color of frame f0 is empty: shape \(0, 0, 3\)"):
        RGBDFrame(np.zeros((0, 0, 3), np.uint8), np.zeros((0, 0), np.uint16), frame_id="f0")
    with pytest.raises(ShapeError, match=r"depth is empty: shape \(0, 5\)"):
        RGBDFrame(np.zeros((4, 5, 3), np.uint8), np.zeros((0, 5), np.float32))
