"""The plane calibration board with an array of small circles (seed 002 §2.3), and its artwork.

Seed 002 §2.3 calibrates the eye-in-hand RGB-D camera with "a plane calibration board with an
array of small circles" seen from about 30 arm poses. :class:`CircleBoard` describes such a
board in OpenCV's circle-grid convention, so that :meth:`CircleBoard.pattern_size` and
:meth:`CircleBoard.object_points` go straight into ``cv2.findCirclesGrid``,
``cv2.calibrateCamera`` and ``cv2.solvePnP``; :func:`board_image` and :func:`save_printable`
draw the board to print it at its true physical size (docs/calibration.md, "The circle board").

Geometry (OpenCV's convention, as in its ``calibration.cpp`` sample and ``gen_pattern.py``):

* **symmetric** grid: ``rows`` rows of ``cols`` circles; neighbouring centres in a row or a
  column are ``spacing_m`` apart. Centre ``(i, j)`` (row ``i``, column ``j``) is at
  ``(j * s, i * s, 0)``.
* **asymmetric** grid: ``rows`` rows of ``cols`` circles, odd rows shifted by half a row pitch;
  ``spacing_m`` is the distance between neighbouring *rows* (OpenCV's "square size"), so
  neighbouring centres in one row are ``2 * spacing_m`` apart and diagonal neighbours
  ``sqrt(2) * spacing_m``. Centre ``(i, j)`` is at ``((2 j + i mod 2) * s, i * s, 0)``.

Board frame: origin at the first centre OpenCV returns, x along a row, y from row to row,
z = x × y into the board (away from a camera that sees the printed side); metres.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.files import read_structured_file
from pickpoint.rgbd._parse import short

__all__ = [
    "DEFAULT_BOARD",
    "CircleBoard",
    "artwork_layout",
    "board_image",
    "save_printable",
]

_FIELDS = ("rows", "cols", "spacing_m", "diameter_m", "asymmetric", "margin_m")
#: Largest accepted spacing (m): a larger value is almost surely millimetres.
_MAX_SPACING_M = 0.5
#: Fewest pixels across a printed circle: below this the artwork has grey specks, not circles.
_MIN_PRINT_CIRCLE_PX = 4


def _int_field(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ConfigError(
            f"board field {name!r} must be an integer >= {minimum}, got {short(value)}"
        )
    return int(value)


def _float_field(name: str, value: Any, low: float, high: float, low_inclusive: bool) -> float:
    """``value`` as a float in range; numeric text counts (PyYAML reads ``15e-3`` as text)."""
    try:
        number = math.nan if isinstance(value, bool) else float(value)
    except (TypeError, ValueError):
        number = math.nan
    ok = math.isfinite(number) and (number >= low if low_inclusive else number > low)
    if not ok or number > high:
        low_txt = f">= {low:g}" if low_inclusive else f"> {low:g}"
        raise ConfigError(
            f"board field {name!r} must be a number {low_txt} and <= {high:g} metres, got "
            f"{short(value)}" + ("; millimetres given where metres are expected?" if ok else "")
        )
    return number


@dataclass(frozen=True)
class CircleBoard:
    """A printed plane board of black circles on white, in OpenCV's circle-grid convention.

    Attributes:
        rows: number of rows of circles (OpenCV ``patternSize.height``); for an asymmetric
            grid it must be odd, else the pattern looks the same after a half turn and the
            board pose is ambiguous by 180°.
        cols: circles per row (OpenCV ``patternSize.width``).
        spacing_m: symmetric: distance between neighbouring centres in a row or column;
            asymmetric: distance between neighbouring rows, i.e. half the distance between
            neighbouring centres in one row (OpenCV's "square size"). Metres.
        diameter_m: circle diameter (m); smaller than the nearest-centre distance
            (``spacing_m``, or ``sqrt(2) * spacing_m`` for an asymmetric grid).
        asymmetric: OpenCV ``CALIB_CB_ASYMMETRIC_GRID`` (True) or ``CALIB_CB_SYMMETRIC_GRID``.
        margin_m: white border between the outermost circle edges and the edge of the
            printed board (m); the detector needs white around the circles.

    Raises:
        ConfigError: naming the field and the value when out of range.

    Example:
        >>> b = CircleBoard(rows=11, cols=4, spacing_m=0.015, diameter_m=0.0075)
        >>> b.pattern_size, b.object_points().shape
        ((4, 11), (44, 3))
        >>> [round(float(v), 3) for v in b.object_points()[5]]
        [0.045, 0.015, 0.0]
    """

    rows: int
    cols: int
    spacing_m: float
    diameter_m: float
    asymmetric: bool = True
    margin_m: float = 0.01

    def __post_init__(self) -> None:
        asym = self.asymmetric
        if not isinstance(asym, bool | np.bool_):
            raise ConfigError(f"board field 'asymmetric' must be true or false, got {short(asym)}")
        object.__setattr__(self, "asymmetric", bool(asym))
        object.__setattr__(self, "rows", _int_field("rows", self.rows, 3 if asym else 2))
        object.__setattr__(self, "cols", _int_field("cols", self.cols, 2))
        if self.asymmetric and self.rows % 2 == 0:
            raise ConfigError(
                f"board field 'rows' is {self.rows}: an asymmetric circle grid needs an odd "
                "number of rows, else it is symmetric under a half turn and its pose is ambiguous"
            )
        spacing = _float_field("spacing_m", self.spacing_m, 0.0, _MAX_SPACING_M, False)
        object.__setattr__(self, "spacing_m", spacing)
        nearest = spacing * (math.sqrt(2.0) if self.asymmetric else 1.0)
        diameter = _float_field("diameter_m", self.diameter_m, 0.0, _MAX_SPACING_M, False)
        if diameter >= nearest:
            raise ConfigError(
                f"board field 'diameter_m' is {diameter:g} m but neighbouring centres are "
                f"{nearest:g} m apart; the circles must not touch (diameter < {nearest:g} m)"
            )
        object.__setattr__(self, "diameter_m", diameter)
        margin = _float_field("margin_m", self.margin_m, 0.0, _MAX_SPACING_M, True)
        object.__setattr__(self, "margin_m", margin)

    # ---- OpenCV's view of the board ---------------------------------------------------------
    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(points_per_row, points_per_column)`` = ``(cols, rows)``, OpenCV's ``patternSize``."""
        return (self.cols, self.rows)

    @property
    def n_points(self) -> int:
        """Number of circles, ``rows * cols``."""
        return self.rows * self.cols

    @property
    def find_flags(self) -> int:
        """``cv2.findCirclesGrid`` flags of this grid type."""
        import cv2

        return cv2.CALIB_CB_ASYMMETRIC_GRID if self.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID

    def object_points(self) -> np.ndarray:
        """(N, 3) float32 circle centres in the board frame (m, z = 0), N = rows * cols.

        Row-major, in the order ``cv2.findCirclesGrid`` returns the detected centres: row
        ``i`` = 0..rows-1, and within it column ``j`` = 0..cols-1.
        """
        i, j = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        x = (2 * j + i % 2) if self.asymmetric else j
        pts = np.stack([x * self.spacing_m, i * self.spacing_m, np.zeros_like(i, float)], -1)
        return pts.reshape(-1, 3).astype(np.float32)

    @property
    def pattern_extent_m(self) -> tuple[float, float]:
        """(width, height) spanned by the circle centres, metres."""
        steps_x = 2 * (self.cols - 1) + 1 if self.asymmetric else self.cols - 1
        return (steps_x * self.spacing_m, (self.rows - 1) * self.spacing_m)

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the printed board including circles and margin, metres."""
        w, h = self.pattern_extent_m
        pad = self.diameter_m + 2.0 * self.margin_m
        return (w + pad, h + pad)

    # ---- files ------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """``{rows, cols, spacing_m, diameter_m, asymmetric, margin_m}`` (plain Python types)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Any) -> CircleBoard:
        """Board from :meth:`to_dict`'s mapping; ``asymmetric`` and ``margin_m`` may be left out.

        Raises:
            ConfigError: not a mapping, an unknown or missing field, or a bad value.
        """
        if not isinstance(data, dict):
            raise ConfigError(
                f"board must be a mapping with {', '.join(_FIELDS)}, got {type(data).__name__}"
            )
        unknown = [k for k in data if k not in _FIELDS]
        if unknown:
            raise ConfigError(
                f"board has unknown field {unknown[0]!r}; expected {', '.join(_FIELDS)}"
            )
        missing = [k for k in _FIELDS[:4] if k not in data]
        if missing:
            raise ConfigError(f"board is missing field {missing[0]!r}; expected {_FIELDS[:4]}")
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path) -> CircleBoard:
        """Read a board file (``board.yaml``; JSON for ``.json``).

        Raises:
            FileFormatError: missing, unreadable or not YAML/JSON (naming the file).
            ConfigError: empty or bad fields, prefixed with the file's path.
        """
        data = read_structured_file(path, "board file")
        if data is None:
            raise ConfigError(f"{path}: board file is empty; expected {', '.join(_FIELDS)}")
        try:
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None

    def save(self, path: str | Path) -> Path:
        """Write the board as YAML (with a comment explaining the fields), or ``.json``."""
        import json

        import yaml

        path = Path(path)
        if path.suffix.lower() == ".json":
            text = json.dumps(self.to_dict(), indent=2) + "\n"
        else:
            text = _YAML_HEADER + yaml.safe_dump(self.to_dict(), sort_keys=False)
        try:
            path.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise FileFormatError(f"{path}: cannot write board file ({exc.strerror})") from None
        return path


_YAML_HEADER = """\
# pickpoint circle board (docs/calibration.md, "The circle board"), OpenCV convention.
# rows: rows of circles; cols: circles per row; asymmetric: odd rows shifted half a pitch.
# spacing_m: symmetric: centre distance in a row/column; asymmetric: distance between rows
#   (= half the centre distance within one row). diameter_m: circle diameter.
# margin_m: white border around the outermost circle edges. All lengths in metres.
"""

#: The default board: OpenCV's 4 x 11 asymmetric grid with a 15 mm row pitch (30 mm between
#: centres in a row, 21.2 mm between diagonal neighbours), 7.5 mm circles and a 10 mm white
#: margin: printed 132.5 x 177.5 mm, on A4 with room to spare. A 640 x 480 camera of
#: fx = 615 px sees it whole at any roll from 0.3 m (its 221 mm diagonal in a 234 mm high
#: view), and its circles are still about 7.7 px wide at 0.6 m.
DEFAULT_BOARD = CircleBoard(rows=11, cols=4, spacing_m=0.015, diameter_m=0.0075)


# ---- artwork -------------------------------------------------------------------------------
def artwork_layout(board: CircleBoard, px_per_m: float) -> tuple[int, int, float, float]:
    """Pixel size of the artwork and where the board frame sits in it.

    Returns:
        ``(width_px, height_px, u0, v0)``: board point ``(x, y)`` (m) is at artwork pixel
        coordinates ``(u0 + x * px_per_m, v0 + y * px_per_m)``, with pixel centres at integer
        coordinates (OpenCV's convention). The pattern is centred in the artwork; the
        width and height are ``round(size_m * px_per_m)``, so the margin absorbs the rounding.
    """
    if not (math.isfinite(px_per_m) and px_per_m > 0):
        raise ConfigError(f"px_per_m must be finite and > 0, got {short(px_per_m)}")
    sw, sh = board.size_m
    w, h = max(1, round(sw * px_per_m)), max(1, round(sh * px_per_m))
    ew, eh = board.pattern_extent_m
    u0 = (w - ew * px_per_m) / 2.0 - 0.5
    v0 = (h - eh * px_per_m) / 2.0 - 0.5
    return w, h, u0, v0


def board_image(
    board: CircleBoard, px_per_m: float, paper: float = 255.0, ink: float = 0.0
) -> np.ndarray:
    """(H, W) uint8 artwork of ``board``: ``ink`` circles on ``paper``, anti-aliased.

    Each pixel's ink coverage is ``clip(r - d + 1/2, 0, 1)`` with ``d`` the distance (px) from
    the pixel centre to the exact circle centre and ``r`` the radius (px): a radially symmetric
    edge one pixel wide, so each circle's intensity centroid is its true centre. The size and
    placement are :func:`artwork_layout`'s (margin ``board.margin_m`` around the circles).

    Example:
        >>> img = board_image(DEFAULT_BOARD, 2000.0)
        >>> img.shape, img.dtype.name
        ((355, 265), 'uint8')
    """
    img = board_coverage(board, px_per_m)
    return np.round(paper + (ink - paper) * img).astype(np.uint8)


def board_coverage(board: CircleBoard, px_per_m: float) -> np.ndarray:
    """(H, W) float32 ink coverage in [0, 1] of :func:`board_image` (1 = inside a circle)."""
    w, h, u0, v0 = artwork_layout(board, px_per_m)
    cover = np.zeros((h, w), np.float32)
    r = 0.5 * board.diameter_m * px_per_m
    half = int(math.ceil(r + 1.0))
    for x, y, _ in board.object_points().astype(np.float64):
        cu, cv = u0 + x * px_per_m, v0 + y * px_per_m
        iu0, iv0 = max(0, int(cu) - half), max(0, int(cv) - half)
        iu1, iv1 = min(w, int(cu) + half + 2), min(h, int(cv) + half + 2)
        uu, vv = np.meshgrid(np.arange(iu0, iu1) - cu, np.arange(iv0, iv1) - cv)
        d = np.hypot(uu, vv)
        patch = np.clip(r - d + 0.5, 0.0, 1.0)
        np.maximum(cover[iv0:iv1, iu0:iu1], patch, out=cover[iv0:iv1, iu0:iu1])
    return cover


def save_printable(board: CircleBoard, path: str | Path, dpi: float = 300.0) -> Path:
    """Write the board as a PNG (with its dpi) or a one-page PDF, printed size = physical size.

    Print at 100 % ("actual size", no "fit to page"), then measure the spacing
    (docs/calibration.md). The pixel count is ``round(size_m * dpi / 0.0254)``, so the printed
    size is within half a pixel (0.04 mm at 300 dpi) of :attr:`CircleBoard.size_m`, and the
    circle spacing is exact.

    Raises:
        ConfigError: ``dpi`` not positive; FileFormatError: suffix not ``.png``/``.pdf``, or
        the file cannot be written.
    """
    from PIL import Image

    path = Path(path)
    if not (isinstance(dpi, int | float) and math.isfinite(dpi) and 50 <= dpi <= 2400):
        raise ConfigError(f"dpi must be a number in [50, 2400], got {short(dpi)}")
    suffix = path.suffix.lower()
    if suffix not in (".png", ".pdf"):
        raise FileFormatError(f"{path}: printable board must end in .png or .pdf")
    circle_px = board.diameter_m * dpi / 0.0254
    if circle_px < _MIN_PRINT_CIRCLE_PX:
        raise ConfigError(
            f"board field 'diameter_m' is {board.diameter_m:g} m: {circle_px:.2f} px at {dpi:g} "
            f"dpi, fewer than {_MIN_PRINT_CIRCLE_PX} px, so the circles would not print; check "
            "diameter_m (metres) or raise --dpi"
        )
    img = Image.fromarray(board_image(board, dpi / 0.0254), mode="L")
    b = board
    title = (
        f"pickpoint circle board {b.cols}x{b.rows} {'asymmetric' if b.asymmetric else 'symmetric'}"
        f", spacing {b.spacing_m * 1000:g} mm, diameter {b.diameter_m * 1000:g} mm; print at 100%"
    )
    try:
        if suffix == ".png":
            img.save(path, format="PNG", dpi=(dpi, dpi))
        else:
            img.save(path, format="PDF", resolution=float(dpi), title=title)
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot write printable board ({exc})") from None
    return path
