"""The annotation model every converter goes through, and the checks every reader shares.

Coordinates are continuous pixels with the origin at the top-left corner of the image (the
convention of Ultralytics, COCO and LabelMe): pixel column ``c`` spans ``[c, c + 1)`` and a point
at pixel centre ``u`` (as returned by :func:`pickpoint.rgbd.project`) has ``x = u + 0.5``.
Keypoint visibility follows COCO / seed 001 §2.2: 0 not labelled (x = y = 0), 1 labelled but
occluded, 2 labelled and visible.

Validation rules (docs/data.md, "Validation and clipping"): image sizes are integers in
``1..MAX_SIDE``; box edges and labelled keypoints (v > 0) are finite and inside
``[0, width] x [0, height]``; boxes have positive width and height. Values outside the image by
at most :func:`tolerance` (1e-6 of the image size, at least 1e-6 px: the precision of YOLO
labels' 6 decimals) are float round-off and are accepted unchanged, so that conversions
round-trip exactly. Anything further out is refused with a :class:`FileFormatError` naming the
file and object, unless the caller passes ``clip=True``: then it is clipped to the image and
counted in :attr:`ImageAnn.clipped`, and an object whose box lies wholly outside is dropped (and
counted)."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path, PureWindowsPath
from typing import Any

import numpy as np

from pickpoint.errors import FileFormatError, ShapeError

#: Round-off tolerance for coordinates just outside the image: at least this many pixels ...
TOL_PX = 1e-6
#: ... or this fraction of the image size (YOLO labels keep 6 decimals), whichever is larger.
REL_TOL = 1e-6
#: Largest accepted image side in pixels (the JPEG limit; also far beyond any robot camera).
MAX_SIDE = 65535
#: Hint appended to out-of-image errors.
CLIP_HINT = "(pass clip=True, or --clip to pickpoint convert, to clip it to the image)"


@dataclass
class ObjectAnn:
    """One object: class id, box ``(x0, y0, x1, y1)`` and keypoints ``(K, 3)`` = x, y, v."""

    cls: int
    box: tuple[float, float, float, float]
    keypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self) -> None:
        kp = np.asarray(self.keypoints, dtype=np.float64)
        if kp.ndim != 2 or kp.shape[1] != 3:
            raise ShapeError(f"ObjectAnn.keypoints: expected (K, 3) x, y, v, got {kp.shape}")
        self.keypoints = kp
        self.box = tuple(float(v) for v in self.box)
        if len(self.box) != 4:
            raise ShapeError(f"ObjectAnn.box: expected 4 values x0 y0 x1 y1, got {self.box}")


@dataclass
class ClipCounts:
    """What ``clip=True`` changed: boxes with an edge moved onto the image, labelled keypoints
    moved onto the image, and objects dropped because their box lay wholly outside."""

    boxes: int = 0
    keypoints: int = 0
    dropped: int = 0

    @property
    def total(self) -> int:
        return self.boxes + self.keypoints + self.dropped

    def add(self, other: ClipCounts) -> ClipCounts:
        """Add ``other`` in place; returns ``self``."""
        self.boxes += other.boxes
        self.keypoints += other.keypoints
        self.dropped += other.dropped
        return self

    def __str__(self) -> str:
        return (
            f"clipped {self.boxes} box(es) and {self.keypoints} keypoint(s) to the image, "
            f"dropped {self.dropped} object(s) wholly outside"
        )


@dataclass
class ImageAnn:
    """All objects of one image; ``clipped`` counts what a reader's ``clip=True`` changed."""

    file_name: str
    width: int
    height: int
    objects: list[ObjectAnn] = field(default_factory=list)
    clipped: ClipCounts = field(default_factory=ClipCounts)


def pixel_to_label(u: np.ndarray | float) -> np.ndarray | float:
    """Pixel-centre coordinate (``rgbd.project``) -> corner-origin label coordinate."""
    return np.asarray(u) + 0.5 if isinstance(u, np.ndarray) else float(u) + 0.5


def label_to_pixel(x: np.ndarray | float) -> np.ndarray | float:
    """Corner-origin label coordinate -> pixel-centre coordinate (for ``rgbd.back_project``)."""
    return np.asarray(x) - 0.5 if isinstance(x, np.ndarray) else float(x) - 0.5


def read_json(path: Path) -> Any:
    """Parse a JSON file; unreadable or invalid JSON raises :class:`FileFormatError`."""
    import json

    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{path}: cannot read ({exc})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise FileFormatError(f"{path}: JSON nested too deeply") from None


# --------------------------------------------------------------------------------------------
# field checks shared by the readers (each raises FileFormatError naming ``where`` and the field)


def number(value: Any, where: str, name: str) -> float:
    """A finite real number (int or float, not bool) -> float."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise FileFormatError(f"{where}: {name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise FileFormatError(f"{where}: {name}={value!r} is not finite")
    return v


def image_size(value: Any, where: str, name: str, text: bool = False) -> int:
    """An image side in pixels: an integer (or integral float; with ``text``, XML text such as
    ``"640"``) in ``1..MAX_SIDE``."""
    v = math.nan
    if text and isinstance(value, str):
        try:
            v = float(value.strip())
        except ValueError:
            pass
    elif isinstance(value, numbers.Real) and not isinstance(value, bool):
        v = float(value)
    if not (math.isfinite(v) and v == int(v) and 1 <= v <= MAX_SIDE):
        raise FileFormatError(
            f"{where}: {name} must be a positive integer <= {MAX_SIDE}, got {value!r}"
        )
    return int(v)


def safe_file_name(value: Any, where: str, name: str) -> str:
    """The bare file name of an image reference (LabelMe ``imagePath``, COCO ``file_name``, VOC
    ``<filename>``): folders, ``..`` and drive letters are dropped (``/`` and ``\\`` both count
    as separators), so a label file can never point outside the image folder it is read with."""
    if not isinstance(value, str):
        raise FileFormatError(f"{where}: {name} must be a string, got {value!r}")
    base = PureWindowsPath(value.strip()).name
    if base in ("", ".", "..") or "\x00" in base:
        raise FileFormatError(f"{where}: {name} {value!r} does not name a file")
    return base


def tolerance(*sizes: int) -> float:
    """Round-off accepted outside an image of these sides: ``max(TOL_PX, REL_TOL * side)``."""
    return max(TOL_PX, REL_TOL * max(sizes))


def fit_coord(
    value: float,
    size: int,
    name: str,
    where: str,
    clip: bool,
    tol: float | None = None,
    dim: str = "",
    hint: bool = True,
) -> tuple[float, bool]:
    """Check ``0 <= value <= size`` (``dim``: ``"width"`` or ``"height"``): returns
    ``(value, False)`` when within ``tol`` (default :func:`tolerance` of ``size``); further out
    it is clamped and ``(clamped, True)`` returned when ``clip``, else a :class:`FileFormatError`
    is raised.
    ``name`` reads like ``"box x1"``; ``dim`` defaults to width for names ending in x, x0, x1."""
    tol = tolerance(size) if tol is None else tol
    if -tol <= value <= size + tol:
        return value, False
    if clip:
        return min(max(value, 0.0), float(size)), True
    dim = dim or ("width" if name.rstrip("01").endswith("x") else "height")
    extra = f" {CLIP_HINT}" if hint else ""
    shown = round(value, 6)  # messages show at most 6 decimals (the labels' precision)
    raise FileFormatError(f"{where}: {name}={shown!r} outside image {dim} {size}{extra}")


def validate_object(
    obj: ObjectAnn,
    width: int,
    height: int,
    where: str,
    clip: bool = False,
    counts: ClipCounts | None = None,
    tol: float | None = None,
    hint: bool = True,
) -> ObjectAnn | None:
    """A checked copy of ``obj`` for a ``width`` x ``height`` image, or ``None`` when ``clip``
    dropped it (box wholly outside). See the module docstring for the rules; unlabelled
    keypoints (v = 0) become ``0 0 0``. ``counts`` is incremented with what was clipped;
    ``hint`` adds the clip option to out-of-image messages (readers; writers leave it out)."""
    counts = counts if counts is not None else ClipCounts()
    tol = tolerance(width, height) if tol is None else tol
    cls = obj.cls
    if isinstance(cls, bool) or not isinstance(cls, numbers.Integral) or int(cls) < 0:
        raise FileFormatError(f"{where}: class id {cls!r} is not a non-negative integer")
    names = ("x0", "y0", "x1", "y1")
    box = [number(v, where, f"box {n}") for v, n in zip(obj.box, names, strict=True)]
    if not (box[2] > box[0] and box[3] > box[1]):
        raise FileFormatError(
            f"{where}: box has non-positive size w={box[2] - box[0]!r}, h={box[3] - box[1]!r}"
        )
    moved = False
    for i, n in enumerate(names):
        box[i], m = fit_coord(
            box[i], width if i % 2 == 0 else height, f"box {n}", where, clip, tol, hint=hint
        )
        moved |= m
    if box[2] <= box[0] or box[3] <= box[1]:  # only reachable with clip: wholly outside
        counts.dropped += 1
        return None
    counts.boxes += moved
    kp = obj.keypoints.copy()
    for j, (x, y, v) in enumerate(kp):
        at = f"keypoint {j}"
        x, y, v = number(x, where, f"{at} x"), number(y, where, f"{at} y"), float(v)
        if v not in (0.0, 1.0, 2.0):
            raise FileFormatError(f"{where}: {at} visibility {v!r} not in 0/1/2")
        if v == 0:
            kp[j] = 0.0
            continue
        x, mx = fit_coord(x, width, f"{at} x", where, clip, tol, "width", hint)
        y, my = fit_coord(y, height, f"{at} y", where, clip, tol, "height", hint)
        counts.keypoints += mx or my
        kp[j, :2] = x, y
    return ObjectAnn(int(cls), (box[0], box[1], box[2], box[3]), kp)


def validate_image(ann: ImageAnn, where: str | None = None, clip: bool = False) -> ImageAnn:
    """A checked copy of ``ann`` (size and every object, named ``where: objects[i]``)."""
    where = where or ann.file_name or "<image>"
    w = image_size(ann.width, where, "width")
    h = image_size(ann.height, where, "height")
    counts = ClipCounts()
    objs = [
        validate_object(o, w, h, f"{where}: objects[{i}]", clip, counts, hint=False)
        for i, o in enumerate(ann.objects)
    ]
    return ImageAnn(ann.file_name, w, h, [o for o in objs if o is not None], counts)
