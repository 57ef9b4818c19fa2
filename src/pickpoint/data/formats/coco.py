"""COCO keypoints JSON, both directions.

``bbox`` is ``[x, y, w, h]`` and ``keypoints`` a flat ``[x1, y1, v1, ...]`` in corner-origin
pixels (see :mod:`pickpoint.data.formats.common`); category ids are 1-based (``class + 1``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.data.formats.common import (
    ImageAnn,
    ObjectAnn,
    image_size,
    number,
    read_json,
    safe_file_name,
    validate_image,
    validate_object,
)
from pickpoint.errors import FileFormatError, ShapeError


def to_coco(
    images: Sequence[ImageAnn],
    names: Sequence[str],
    kpt_names: Sequence[str],
    skeleton: Sequence[Sequence[int]] = (),
) -> dict[str, Any]:
    """Build a COCO keypoints dict from annotations (each validated first; ids from 1)."""
    images = [validate_image(im) for im in images]
    for im in images:
        for i, o in enumerate(im.objects):
            if len(o.keypoints) != len(kpt_names):
                raise ShapeError(
                    f"{im.file_name}: objects[{i}] has {len(o.keypoints)} "
                    f"keypoints, kpt_names {list(kpt_names)}"
                )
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


def _int_id(value: Any, at: str, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise FileFormatError(f"{at}: {name} must be an integer, got {value!r}")
    return value


def _categories(cats: list[Any], where: str) -> tuple[dict[int, int], list[str], list[str]]:
    """``({category_id: class index}, names, kpt_names)``, classes in ascending id order."""
    seen: dict[int, dict[str, Any]] = {}
    for i, c in enumerate(cats):
        at = f"{where}: categories[{i}]"
        if not isinstance(c, dict):
            raise FileFormatError(f"{at}: expected an object with id and name, got {c!r}")
        cid = _int_id(c.get("id"), at, "id")
        if not isinstance(c.get("name"), str) or not c["name"]:
            raise FileFormatError(f"{at}: name must be a non-empty string, got {c.get('name')!r}")
        kn = c.get("keypoints")
        if kn is not None and not (isinstance(kn, list) and all(isinstance(k, str) for k in kn)):
            raise FileFormatError(f"{at}: keypoints must be a list of names, got {kn!r}")
        if cid in seen:
            raise FileFormatError(f"{at}: id {cid} used twice")
        seen[cid] = {"name": c["name"], "keypoints": kn or [], "at": at}
    ordered = [seen[cid] for cid in sorted(seen)]
    names = [c["name"] for c in ordered]
    if len(set(names)) != len(names):
        raise FileFormatError(f"{where}: categories: names {names} are not unique")
    kpt_names = ordered[0]["keypoints"] if ordered else []
    for c in ordered[1:]:
        if c["keypoints"] and c["keypoints"] != kpt_names:
            raise FileFormatError(
                f"{c['at']}: keypoints {c['keypoints']} differ from {kpt_names} of the first "
                "category (YOLO-pose needs one keypoint list for all classes)"
            )
    return {cid: i for i, cid in enumerate(sorted(seen))}, names, list(kpt_names)


def from_coco(
    data: dict[str, Any], where: str = "<coco>", clip: bool = False
) -> tuple[list[ImageAnn], list[str], list[str]]:
    """Parse a COCO keypoints dict into ``(images, names, kpt_names)``.

    Category ids are mapped to class indices in ascending id order. Every field is type-checked
    (ids integers, ``bbox`` four numbers, ``keypoints`` ``3 K`` numbers with v in 0/1/2) and the
    geometry validated (see :mod:`pickpoint.data.formats.common`); errors are
    :class:`FileFormatError` naming ``where``, the entry (``annotations[3]``) and the field.
    ``file_name`` is reduced to its file name. With ``clip``, out-of-image geometry is clipped
    and counted in each ``ImageAnn.clipped``.
    """
    if not isinstance(data, dict):
        raise FileFormatError(f"{where}: expected a JSON object, got {type(data).__name__}")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise FileFormatError(f"{where}: field {key!r} missing or not a list")
    cat_index, names, kpt_names = _categories(data["categories"], where)
    k = len(kpt_names)
    images: dict[int, ImageAnn] = {}
    for i, im in enumerate(data["images"]):
        at = f"{where}: images[{i}]"
        if not isinstance(im, dict):
            raise FileFormatError(f"{at}: expected an object, got {im!r}")
        iid = _int_id(im.get("id"), at, "id")
        if iid in images:
            raise FileFormatError(f"{at}: id {iid} used twice")
        images[iid] = ImageAnn(
            safe_file_name(im.get("file_name"), at, "file_name"),
            image_size(im.get("width"), at, "width"),
            image_size(im.get("height"), at, "height"),
        )
    for i, a in enumerate(data["annotations"]):
        at = f"{where}: annotations[{i}]"
        if not isinstance(a, dict):
            raise FileFormatError(f"{at}: expected an object, got {a!r}")
        iid = _int_id(a.get("image_id"), at, "image_id")
        if iid not in images:
            raise FileFormatError(f"{at}: image_id {iid} not in images")
        cid = _int_id(a.get("category_id"), at, "category_id")
        if cid not in cat_index:
            raise FileFormatError(f"{at}: category_id {cid} not in categories")
        bbox = a.get("bbox")
        if not (isinstance(bbox, list) and len(bbox) == 4):
            raise FileFormatError(f"{at}: bbox must be [x, y, w, h], got {bbox!r}")
        x, y, w, h = (number(v, at, f"bbox[{j}]") for j, v in enumerate(bbox))
        kp = a.get("keypoints") or [0.0] * (3 * k)
        if not isinstance(kp, list):
            raise FileFormatError(f"{at}: keypoints must be a list, got {kp!r}")
        if len(kp) != 3 * k:
            raise FileFormatError(
                f"{at}: expected {3 * k} keypoint values ({k} x 3), got {len(kp)}"
            )
        kpa = np.array([number(v, at, f"keypoints[{j}]") for j, v in enumerate(kp)])
        img = images[iid]
        obj = validate_object(
            ObjectAnn(cat_index[cid], (x, y, x + w, y + h), kpa.reshape(k, 3)),
            img.width,
            img.height,
            at,
            clip,
            img.clipped,
        )
        if obj is not None:
            img.objects.append(obj)
    return list(images.values()), names, kpt_names


def load_coco(path: str | Path, clip: bool = False) -> tuple[list[ImageAnn], list[str], list[str]]:
    """Read and validate a COCO keypoints JSON file (see :func:`from_coco`)."""
    path = Path(path)
    return from_coco(read_json(path), str(path), clip)
