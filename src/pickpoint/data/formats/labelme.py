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

from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.errors import FileFormatError

OCCLUDED_SUFFIX = "_NO"


def to_labelme(
    ann: ImageAnn, names: Sequence[str], kpt_names: Sequence[str], image_path: str | None = None
) -> dict[str, Any]:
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


def from_labelme(
    data: dict[str, Any], names: Sequence[str], kpt_names: Sequence[str], where: str = "<labelme>"
) -> ImageAnn:
    """Parse a LabelMe dict. Unknown labels and stray points raise :class:`FileFormatError`."""
    try:
        w, h = int(data["imageWidth"]), int(data["imageHeight"])
        shapes = data["shapes"]
    except (KeyError, TypeError, ValueError):
        raise FileFormatError(f"{where}: needs imageWidth, imageHeight and shapes") from None
    file_name = Path(str(data.get("imagePath") or Path(where).with_suffix(".png").name)).name
    kpt_index = {n: (i, 2) for i, n in enumerate(kpt_names)}
    kpt_index.update({n + OCCLUDED_SUFFIX: (i, 1) for i, n in enumerate(kpt_names)})
    objs: list[ObjectAnn] = []
    gids: list[Any] = []
    points: list[tuple[int, Any, int, int, float, float]] = []
    for si, s in enumerate(shapes):
        at = f"{where}: shapes[{si}]"
        label, stype = s.get("label"), s.get("shape_type", "polygon")
        pts = np.asarray(s.get("points", []), dtype=np.float64).reshape(-1, 2)
        if stype == "rectangle":
            if label not in names:
                raise FileFormatError(f"{at}: rectangle label {label!r} not in names {list(names)}")
            if len(pts) != 2:
                raise FileFormatError(f"{at}: rectangle needs 2 points, got {len(pts)}")
            x0, y0 = pts.min(axis=0)
            x1, y1 = pts.max(axis=0)
            objs.append(
                ObjectAnn(list(names).index(label), (x0, y0, x1, y1), np.zeros((len(kpt_names), 3)))
            )
            gids.append(s.get("group_id"))
        elif stype == "point":
            if label not in kpt_index:
                raise FileFormatError(
                    f"{at}: point label {label!r} is not a keypoint name or <name>{OCCLUDED_SUFFIX}"
                    f" (keypoints {list(kpt_names)})"
                )
            if len(pts) != 1:
                raise FileFormatError(f"{at}: point needs 1 point, got {len(pts)}")
            k, v = kpt_index[label]
            points.append((si, s.get("group_id"), k, v, float(pts[0, 0]), float(pts[0, 1])))
        else:
            raise FileFormatError(f"{at}: shape_type {stype!r} not supported (rectangle, point)")
    for si, gid, k, v, x, y in points:
        if gid is not None and gid in gids:
            owner = gids.index(gid)
        else:
            inside = [
                (o.box[2] - o.box[0]) * (o.box[3] - o.box[1])
                if (o.box[0] <= x <= o.box[2] and o.box[1] <= y <= o.box[3])
                else np.inf
                for o in objs
            ]
            if not inside or not np.isfinite(min(inside)):
                raise FileFormatError(
                    f"{where}: shapes[{si}]: point ({x}, {y}) has no group_id "
                    "and lies in no rectangle"
                )
            owner = int(np.argmin(inside))
        if objs[owner].keypoints[k, 2] > 0:
            raise FileFormatError(
                f"{where}: shapes[{si}]: keypoint {kpt_names[k]!r} given twice "
                f"for the object of group {gid}"
            )
        objs[owner].keypoints[k] = (x, y, v)
    return ImageAnn(file_name, w, h, objs)


def load_labelme(path: str | Path, names: Sequence[str], kpt_names: Sequence[str]) -> ImageAnn:
    import json

    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    return from_labelme(data, names, kpt_names, str(path))
