"""The circle board (seed 002 §2.3): OpenCV geometry, validation, files and printable artwork."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.robot.calibration.board import (
    DEFAULT_BOARD,
    CircleBoard,
    artwork_layout,
    board_coverage,
    board_image,
    save_printable,
)


def test_default_board_is_opencv_4x11_asymmetric():
    b = DEFAULT_BOARD
    assert (b.rows, b.cols, b.asymmetric) == (11, 4, True)
    assert b.pattern_size == (4, 11)
    pts = b.object_points()
    assert pts.shape == (44, 3) and pts.dtype == np.float32
    assert np.all(pts[:, 2] == 0)
    s = b.spacing_m
    # row 0: x = 0, 2s, 4s, 6s; row 1 shifted by s, one row pitch s down
    np.testing.assert_allclose(pts[:4, 0], [0, 2 * s, 4 * s, 6 * s], atol=1e-7)
    np.testing.assert_allclose(
        pts[4:8, :2], [[s, s], [3 * s, s], [5 * s, s], [7 * s, s]], atol=1e-7
    )
    # nearest neighbours are the diagonal ones, sqrt(2) s apart
    d = np.linalg.norm(pts[:, None, :2] - pts[None, :, :2], axis=-1)
    d[np.eye(44, dtype=bool)] = np.inf
    np.testing.assert_allclose(d.min(), math.sqrt(2) * s, rtol=1e-6)


def test_default_board_size_fits_a4():
    w, h = DEFAULT_BOARD.size_m
    assert (w, h) == pytest.approx((7 * 0.015 + 0.0075 + 0.02, 10 * 0.015 + 0.0075 + 0.02))
    assert w < 0.210 - 0.01 and h < 0.297 - 0.01  # with 5 mm printer margins


def test_symmetric_grid_points_and_size():
    b = CircleBoard(rows=3, cols=5, spacing_m=0.02, diameter_m=0.01, asymmetric=False, margin_m=0)
    assert b.pattern_size == (5, 3)
    pts = b.object_points()
    np.testing.assert_allclose(pts[7], [0.04, 0.02, 0.0], atol=1e-7)  # row 1, column 2
    assert b.size_m == pytest.approx((0.08 + 0.01, 0.04 + 0.01))


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"rows": 10}, "'rows'"),  # asymmetric needs odd rows
        ({"rows": 2.0}, "'rows'"),
        ({"rows": True}, "'rows'"),
        ({"cols": 1}, "'cols'"),
        ({"spacing_m": 15.0}, "millimetres"),
        ({"spacing_m": -0.01}, "'spacing_m'"),
        ({"diameter_m": 0.0213}, "must not touch"),  # >= sqrt(2) * 0.015
        ({"diameter_m": float("nan")}, "'diameter_m'"),
        ({"margin_m": -0.001}, "'margin_m'"),
        ({"asymmetric": "yes"}, "'asymmetric'"),
    ],
)
def test_bad_fields_are_refused_by_name(kw, field):
    args = {"rows": 11, "cols": 4, "spacing_m": 0.015, "diameter_m": 0.0075, **kw}
    with pytest.raises(ConfigError, match=field):
        CircleBoard(**args)


def test_symmetric_diameter_limit_is_the_spacing():
    CircleBoard(4, 5, 0.02, 0.019, asymmetric=False)
    with pytest.raises(ConfigError, match="diameter < 0.02 m"):
        CircleBoard(4, 5, 0.02, 0.02, asymmetric=False)


def test_yaml_round_trip_and_errors(tmp_path):
    path = DEFAULT_BOARD.save(tmp_path / "board.yaml")
    assert path.read_text().startswith("# pickpoint circle board")
    assert CircleBoard.load(path) == DEFAULT_BOARD
    assert CircleBoard.from_dict(DEFAULT_BOARD.to_dict()) == DEFAULT_BOARD
    assert CircleBoard.load(DEFAULT_BOARD.save(tmp_path / "b.json")) == DEFAULT_BOARD
    minimal = {"rows": 5, "cols": 3, "spacing_m": 0.02, "diameter_m": 0.01}
    assert CircleBoard.from_dict(minimal).asymmetric is True
    (tmp_path / "exp.yaml").write_text("rows: 5\ncols: 3\nspacing_m: 2e-2\ndiameter_m: 1e-2\n")
    assert CircleBoard.load(tmp_path / "exp.yaml") == CircleBoard(**minimal)  # YAML 1.1 text
    (tmp_path / "bad.yaml").write_text("rows: 11\ncols: 4\nspacing_mm: 15\ndiameter_m: 0.0075\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: board has unknown field 'spacing_mm'"):
        CircleBoard.load(tmp_path / "bad.yaml")
    (tmp_path / "empty.yaml").write_text("")
    with pytest.raises(ConfigError, match="empty"):
        CircleBoard.load(tmp_path / "empty.yaml")
    with pytest.raises(ConfigError, match="missing field 'diameter_m'"):
        CircleBoard.from_dict({"rows": 5, "cols": 3, "spacing_m": 0.02})
    with pytest.raises(FileFormatError, match="not found"):
        CircleBoard.load(tmp_path / "nope.yaml")


def test_artwork_centres_and_areas_are_exact():
    ppm = 4000.0
    img = board_image(DEFAULT_BOARD, ppm)
    w, h, u0, v0 = artwork_layout(DEFAULT_BOARD, ppm)
    assert img.shape == (h, w) == (round(0.1775 * ppm), round(0.1325 * ppm))
    assert img.dtype == np.uint8 and img.max() == 255 and img.min() == 0
    ink = board_coverage(DEFAULT_BOARD, ppm).astype(np.float64)
    r = 0.5 * DEFAULT_BOARD.diameter_m * ppm
    step = DEFAULT_BOARD.spacing_m * ppm
    vv, uu = np.mgrid[0:h, 0:w]
    for x, y, _ in DEFAULT_BOARD.object_points()[[0, 5, 43]]:
        cu, cv = u0 + x * ppm, v0 + y * ppm
        win = (np.abs(uu - cu) < 0.7 * step) & (np.abs(vv - cv) < 0.7 * step)
        m = ink * win
        assert m.sum() == pytest.approx(math.pi * r * r, rel=2e-3)
        assert (m * uu).sum() / m.sum() == pytest.approx(cu, abs=1e-3)
        assert (m * vv).sum() / m.sum() == pytest.approx(cv, abs=1e-3)
    # the white margin: first ink pixel from the left edge is margin_m in
    first = np.argmax(ink.max(axis=0) > 0.5)
    assert first / ppm == pytest.approx(DEFAULT_BOARD.margin_m, abs=2 / ppm)


def test_printable_png_and_pdf_have_the_physical_size(tmp_path):
    from PIL import Image

    want = np.array(DEFAULT_BOARD.size_m) * 1000.0  # mm
    png = save_printable(DEFAULT_BOARD, tmp_path / "board.png", dpi=300)
    with Image.open(png) as im:
        dpi = im.info["dpi"]
        got = np.array(im.size) / np.array(dpi) * 25.4
    np.testing.assert_allclose(got, want, atol=0.5)
    pdf = save_printable(DEFAULT_BOARD, tmp_path / "board.pdf", dpi=300)
    box = re.search(rb"/MediaBox\s*\[\s*0\s+0\s+([\d.]+)\s+([\d.]+)\s*\]", pdf.read_bytes())
    assert box is not None
    got_pdf = np.array([float(box.group(1)), float(box.group(2))]) / 72.0 * 25.4
    np.testing.assert_allclose(got_pdf, want, atol=0.5)
    with pytest.raises(FileFormatError, match=r"\.png or \.pdf"):
        save_printable(DEFAULT_BOARD, tmp_path / "board.svg")
    with pytest.raises(ConfigError, match="dpi"):
        save_printable(DEFAULT_BOARD, tmp_path / "board.png", dpi=0)
