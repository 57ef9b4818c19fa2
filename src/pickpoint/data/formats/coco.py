"""COCO keypoints JSON, both directions.

``bbox`` is ``[x, y, w, h]`` and ``keypoints`` a flat ``[x1, y1, v1, ...]`` in corner-origin
pixels (see :mod:`pickpoint.data.formats.common`); category ids are 1-based (``class + 1``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.errors import FileFormatError


def to_coco(
    images: Sequence[ImageAnn],
    names: Sequence[str],
    kpt_names: Sequence[str],
    skeleton: Sequence[Sequence[int]] = (),
) -> dict[str, Any]:
    """Build a COCO keypoints dict from annotations."""
    out: dict[str, Any] = {
        "info": {"description": "pickpoint", "version": "1"},
        "images": [],
        "annotations": [],
        "categories": [
            {
                "id": i + 1,
                "name": n,
                "supercategory": "bunch",
                "keypoints": list(kpt_names),
                "skeleton": [list(s) for s in skeleton],
            }
            for i, n in enumerate(names)
        ],
    }
    ann_id = 1
    for img_id, im in enumerate(images, start=1):
        out["images"].append(
            {
                "id": img_id,
                "file_name": im.file_name,
                "width": int(im.width),
                "height": int(im.height),
            }
        )
        for o in im.objects:
            x0, y0, x1, y1 = o.box
            kp = o.keypoints.copy()
            kp[kp[:, 2] <= 0] = 0.0
            out["annotations"].append(
                {
                    "id": ann_id,
                    "image_id": img_id,
                    "category_id": int(o.cls) + 1,
                    "bbox": [x0, y0, x1 - x0, y1 - y0],
                    "area": (x1 - x0) * (y1 - y0),
                    "iscrowd": 0,
                    "keypoints": [
                        float(v) if i % 3 != 2 else int(v) for i, v in enumerate(kp.reshape(-1))
                    ],
                    "num_keypoints": int((kp[:, 2] > 0).sum()),
                }
            )
            ann_id += 1
    return out


def from_coco(
    data: dict[str, Any], where: str = "<coco>"
) -> tuple[list[ImageAnn], list[str], list[str]]:
    """Parse a COCO keypoints dict into ``(images, names, kpt_names)``.

    Category ids are mapped to class indices in ascending id order. Errors name ``where`` and
    the offending annotation.
    """
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a JSON object")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise FileFormatError(f"{where}: field {key!r} missing or not a list")
    cats = sorted(data["categories"], key=lambda c: c["id"])
    cat_index = {c["id"]: i for i, c in enumerate(cats)}
    names = [str(c["name"]) for c in cats]
    kpt_names = [str(k) for k in (cats[0].get("keypoints") or [])] if cats else []
    k = len(kpt_names)
    images: dict[int, ImageAnn] = {}
    order: list[int] = []
    for im in data["images"]:
        try:
            images[im["id"]] = ImageAnn(str(im["file_name"]), int(im["width"]), int(im["height"]))
        except (KeyError, TypeError, ValueError):
            raise FileFormatError(
                f"{where}: image entry {im!r} needs id, file_name, width, height"
            ) from None
        order.append(im["id"])
    for i, a in enumerate(data["annotations"]):
        at = f"{where}: annotations[{i}] (id {a.get('id')})"
        if a.get("image_id") not in images:
            raise FileFormatError(f"{at}: image_id {a.get('image_id')!r} not in images")
        if a.get("category_id") not in cat_index:
            raise FileFormatError(f"{at}: category_id {a.get('category_id')!r} not in categories")
        bbox = a.get("bbox")
        if not (isinstance(bbox, list) and len(bbox) == 4):
            raise FileFormatError(f"{at}: bbox must be [x, y, w, h], got {bbox!r}")
        x, y, w, h = (float(v) for v in bbox)
        kp = np.asarray(a.get("keypoints") or [0.0] * (3 * k), dtype=np.float64)
        if kp.size != 3 * k:
            raise FileFormatError(
                f"{at}: expected {3 * k} keypoint values ({k} x 3), got {kp.size}"
            )
        images[a["image_id"]].objects.append(
            ObjectAnn(cat_index[a["category_id"]], (x, y, x + w, y + h), kp.reshape(k, 3))
        )
    return [images[i] for i in order], names, kpt_names


def load_coco(path: str | Path) -> tuple[list[ImageAnn], list[str], list[str]]:
    import json

    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    return from_coco(data, str(path))
