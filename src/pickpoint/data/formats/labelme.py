"""LabelMe JSON with rectangles and keypoints (seed 001 §2.2 conventions).

Each object is a ``rectangle`` shape labelled with its class name; its keypoints are ``point``
shapes labelled with the keypoint name (``p1``, ``p2``, ...) when visible (v = 2) or
``<name>_NO`` (e.g. ``p1_NO``) when present but occluded (v = 1); keypoints that do not exist are
not drawn (v = 0). Shapes of one object share a ``group_id``; a point without ``group_id`` goes to
the smallest rectangle that contains it (seed 001 constrains keypoints to their boxes).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.data.formats.common import (
    ClipCounts,
    ImageAnn,
    ObjectAnn,
    fit_coord,
    image_size,
    number,
    read_json,
    safe_file_name,
    tolerance,
    validate_image,
    validate_object,
)
from pickpoint.errors import FileFormatError, ShapeError

OCCLUDED_SUFFIX = "_NO"


def to_labelme(
    ann: ImageAnn, names: Sequence[str], kpt_names: Sequence[str], image_path: str | None = None
) -> dict[str, Any]:
    """A LabelMe dict for ``ann`` (validated first; ``image_path`` defaults to its file name)."""
    ann = validate_image(ann)
    for i, o in enumerate(ann.objects):
        if len(o.keypoints) != len(kpt_names):
            raise ShapeError(
                f"{ann.file_name}: objects[{i}] has {len(o.keypoints)} keypoints, "
                f"kpt_names {list(kpt_names)}"
            )
    shapes: list[dict[str, Any]] = []
    for gid, o in enumerate(ann.objects):
        x0, y0, x1, y1 = o.box
        shapes.append(
            {
                "label": names[o.cls],
                "points": [[x0, y0], [x1, y1]],
                "group_id": gid,
                "shape_type": "rectangle",
                "flags": {},
            }
        )
        for (x, y, v), kn in zip(o.keypoints, kpt_names, strict=True):
            if v <= 0:
                continue
            label = kn if v >= 2 else kn + OCCLUDED_SUFFIX
            shapes.append(
                {
                    "label": label,
                    "points": [[float(x), float(y)]],
                    "group_id": gid,
                    "shape_type": "point",
                    "flags": {},
                }
            )
    return {
        "version": "4.5.10",
        "flags": {},
        "shapes": shapes,
        "imagePath": image_path or ann.file_name,
        "imageData": None,
        "imageHeight": int(ann.height),
        "imageWidth": int(ann.width),
    }


def _points(value: Any, at: str) -> list[tuple[float, float]]:
    if not isinstance(value, list):
        raise FileFormatError(f"{at}: points must be a list of [x, y], got {value!r}")
    out = []
    for i, p in enumerate(value):
        if not (isinstance(p, list | tuple) and len(p) == 2):
            raise FileFormatError(f"{at}: points[{i}] must be [x, y], got {p!r}")
        out.append((number(p[0], at, f"points[{i}] x"), number(p[1], at, f"points[{i}] y")))
    return out


def _default_name(where: str) -> str:
    stem = Path(where).stem if where and Path(where).name else "image"
    return f"{stem}.png"


def from_labelme(
    data: dict[str, Any],
    names: Sequence[str],
    kpt_names: Sequence[str],
    where: str = "<labelme>",
    clip: bool = False,
) -> ImageAnn:
    """Parse a LabelMe dict into an :class:`ImageAnn`.

    Every field is type-checked and the geometry validated (finite, inside the image; see
    :mod:`pickpoint.data.formats.common`): errors are :class:`FileFormatError` naming ``where``,
    the shape index and the field. ``group_id`` is an integer or null; ``imagePath`` is reduced
    to its file name. With ``clip``, out-of-image boxes and points are clipped (counted in
    ``ImageAnn.clipped``) and rectangles wholly outside dropped with their points.
    """
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a LabelMe JSON object, got {type(data).__name__}")
    w = image_size(data.get("imageWidth"), where, "imageWidth")
    h = image_size(data.get("imageHeight"), where, "imageHeight")
    shapes = data.get("shapes")
    if not isinstance(shapes, list):
        raise FileFormatError(f"{where}: field 'shapes' missing or not a list, got {shapes!r}")
    image_path = data.get("imagePath")
    file_name = (
        _default_name(where)
        if image_path in (None, "")
        else safe_file_name(image_path, where, "imagePath")
    )
    kpt_index = {n: (i, 2) for i, n in enumerate(kpt_names)}
    kpt_index.update({n + OCCLUDED_SUFFIX: (i, 1) for i, n in enumerate(kpt_names)})
    counts = ClipCounts()
    objs: list[ObjectAnn | None] = []  # None: dropped by clip (wholly outside)
    gids: dict[int, int] = {}  # group_id -> index into objs
    gid_shape: dict[int, int] = {}
    points: list[tuple[int, int | None, int, int, float, float, bool]] = []
    for si, s in enumerate(shapes):
        at = f"{where}: shapes[{si}]"
        if not isinstance(s, dict):
            raise FileFormatError(
                f"{at}: expected an object with label, points, shape_type, got {s!r}"
            )
        label, stype, gid = s.get("label"), s.get("shape_type") or "polygon", s.get("group_id")
        if not isinstance(label, str):
            raise FileFormatError(f"{at}: label must be a string, got {label!r}")
        if not isinstance(stype, str):
            raise FileFormatError(f"{at}: shape_type must be a string, got {stype!r}")
        if gid is not None and (isinstance(gid, bool) or not isinstance(gid, int)):
            raise FileFormatError(f"{at}: group_id must be an integer or null, got {gid!r}")
        pts = _points(s.get("points"), at)
        if stype == "rectangle":
            if label not in names:
                raise FileFormatError(f"{at}: rectangle label {label!r} not in names {list(names)}")
            if len(pts) != 2:
                raise FileFormatError(f"{at}: rectangle needs 2 points, got {len(pts)}")
            if gid is not None and gid in gids:
                raise FileFormatError(
                    f"{at}: group_id {gid} already used by the rectangle shapes[{gid_shape[gid]}]"
                )
            (ax, ay), (bx, by) = pts
            box = (min(ax, bx), min(ay, by), max(ax, bx), max(ay, by))
            obj = ObjectAnn(list(names).index(label), box, np.zeros((len(kpt_names), 3)))
            if gid is not None:
                gids[gid], gid_shape[gid] = len(objs), si
            objs.append(validate_object(obj, w, h, at, clip, counts))
        elif stype == "point":
            if label not in kpt_index:
                raise FileFormatError(
                    f"{at}: point label {label!r} is not a keypoint name or <name>{OCCLUDED_SUFFIX}"
                    f" (keypoints {list(kpt_names)})"
                )
            if len(pts) != 1:
                raise FileFormatError(f"{at}: point needs 1 point, got {len(pts)}")
            x, cx = fit_coord(pts[0][0], w, "point x", at, clip, tolerance(w, h))
            y, cy = fit_coord(pts[0][1], h, "point y", at, clip, tolerance(w, h))
            k, v = kpt_index[label]
            points.append((si, gid, k, v, x, y, cx or cy))
        else:
            raise FileFormatError(f"{at}: shape_type {stype!r} not supported (rectangle, point)")
    for si, gid, k, v, x, y, clipped in points:
        if gid is not None:
            if gid not in gids:
                raise FileFormatError(
                    f"{where}: shapes[{si}]: point group_id {gid} matches no rectangle"
                )
            owner = gids[gid]
        else:
            inside = [
                (o.box[2] - o.box[0]) * (o.box[3] - o.box[1])
                if o is not None and (o.box[0] <= x <= o.box[2] and o.box[1] <= y <= o.box[3])
                else np.inf
                for o in objs
            ]
            if not inside or not np.isfinite(min(inside)):
                raise FileFormatError(
                    f"{where}: shapes[{si}]: point ({x}, {y}) has no group_id "
                    "and lies in no rectangle"
                )
            owner = int(np.argmin(inside))
        obj = objs[owner]
        if obj is None:  # its rectangle lay wholly outside the image and was dropped
            continue
        if obj.keypoints[k, 2] > 0:
            raise FileFormatError(
                f"{where}: shapes[{si}]: keypoint {kpt_names[k]!r} given twice "
                f"for the object of group {gid}"
            )
        obj.keypoints[k] = (x, y, v)
        counts.keypoints += clipped
    return ImageAnn(file_name, w, h, [o for o in objs if o is not None], counts)


def load_labelme(
    path: str | Path, names: Sequence[str], kpt_names: Sequence[str], clip: bool = False
) -> ImageAnn:
    """Read and validate one LabelMe JSON file (see :func:`from_labelme`)."""
    path = Path(path)
    return from_labelme(read_json(path), names, kpt_names, str(path), clip)
