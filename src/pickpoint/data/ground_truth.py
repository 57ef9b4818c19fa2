"""The per-frame documents of ``pickpoint synth``: YOLO-pose annotation and raw ground truth.

:func:`frame_annotation` gives the labels of a frame's labelled bunches (``labels/``, COCO,
LabelMe); :func:`ground_truth` the JSON document written as ``raw/<frame>.json`` (3D picking
points, visibility, fruit boxes and masks, lighting). :mod:`pickpoint.data.writer` writes both
and re-exports these names.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.data.synth import CLASS_NAMES, SynthFrame
from pickpoint.data.synth.labels import rle_encode_box
from pickpoint.data.synth.scene import KIND_NAMES

__all__ = ["frame_annotation", "ground_truth"]


def _r(v: float, nd: int = 6) -> float:
    return float(round(float(v), nd))


def frame_annotation(frame: SynthFrame, occluded_visibility: int = 0) -> ImageAnn:
    """YOLO-pose annotation of the labelled bunches of ``frame``.

    Pickable bunches carry their picking point with v = 2. Non-pickable ones get v = 0 (seed 000
    §2.1.3: only the bunch is labelled) unless ``occluded_visibility = 1``, which writes the
    hidden picking point with v = 1 (the seed 001 §2.2 ``pi_NO`` convention).
    """
    h, w = frame.color.shape[:2]
    objs = []
    for b in frame.labels.labelled:
        x, y = b.pick_uv[0] + 0.5, b.pick_uv[1] + 0.5
        if b.visibility == 2:
            kp = [[x, y, 2.0]]
        elif occluded_visibility == 1 and b.visibility == 1:
            x0, y0, x1, y1 = b.box_xyxy
            inside = x0 <= x <= x1 and y0 <= y <= y1
            kp = [[x, y, 1.0]] if inside else [[0.0, 0.0, 0.0]]
        else:
            kp = [[0.0, 0.0, 0.0]]
        objs.append(ObjectAnn(b.cls, b.box_xyxy, np.array(kp)))
    return ImageAnn(f"{frame.frame_id}.png", w, h, objs)


def ground_truth(frame: SynthFrame, split: str, seed: int, index: int) -> dict[str, Any]:
    """The per-frame ground-truth JSON document (floats rounded to 1e-6 for stable bytes)."""
    fid = frame.frame_id
    inst = frame.instances
    lut = frame.scene.lookup_tables()
    bunches = []
    for b in frame.labels.bunches:
        bunches.append(
            {
                "bunch": b.bunch,
                "row": b.row,
                "labelled": b.labelled,
                "reason": b.reason,
                "class": b.cls,
                "class_name": CLASS_NAMES[b.cls],
                "box_xyxy": None if b.box_xyxy is None else [_r(v, 3) for v in b.box_xyxy],
                "pick_point_xyz_m": [_r(v) for v in b.pick_xyz_m],
                "pick_point_uv": [_r(v) for v in b.pick_uv],
                "pick_point_label_xy": [_r(b.pick_uv[0] + 0.5), _r(b.pick_uv[1] + 0.5)],
                "visibility": b.visibility,
                "visible_px": b.visible_px,
                "visible_fraction": _r(b.visible_fraction, 4),
                "covered_by_construction": b.covered_by_construction,
                "fruit_instances": b.fruit_ids,
            }
        )
    fruits = []
    for f in frame.labels.fruits:
        entry: dict[str, Any] = {
            "instance": f.inst,
            "bunch": f.bunch,
            "index": f.index,
            "ripeness": f.ripeness,
            "center_xyz_m": [_r(v) for v in f.center_xyz_m],
            "radius_m": _r(f.radius_m),
            "box_xyxy": None if f.box_xyxy is None else [_r(v, 3) for v in f.box_xyxy],
            "visible_px": f.visible_px,
            "visible_fraction": _r(f.visible_fraction, 4),
        }
        if f.box_xyxy is not None and f.visible_px > 0:
            x0, y0, x1, y1 = (int(v) for v in f.box_xyxy)
            crop = inst[y0:y1, x0:x1] == f.inst
            entry["mask_rle"] = rle_encode_box(crop, x0, y0, *inst.shape)
        fruits.append(entry)
    light = frame.scene.lighting
    return {
        "frame_id": fid,
        "seed": seed,
        "index": index,
        "split": split,
        "width": int(inst.shape[1]),
        "height": int(inst.shape[0]),
        "color": f"{fid}_color.png",
        "depth": f"{fid}_depth.png",
        "instances_png": f"{fid}_instances.png",
        "rig": "rig.yaml",
        "depth_unit": "mm",
        "conventions": {
            "xyz": "camera optical frame, metres (x right, y down, z forward)",
            "uv": "pixel centres at integers (pickpoint.rgbd.project)",
            "box_xyxy/label_xy": "corner-origin pixels, x = u + 0.5",
            "mask_rle": "COCO uncompressed RLE, column-major",
        },
        "classes": list(CLASS_NAMES),
        "row_depths_m": [_r(v) for v in frame.scene.row_depths_m],
        "bunches": bunches,
        "fruits": fruits,
        "instances": {
            "kind": [KIND_NAMES[k] for k in lut["kind"].tolist()],
            "row": lut["row"].tolist(),
            "bunch": lut["bunch"].tolist(),
            "fruit": lut["fruit"].tolist(),
        },
        "lighting": {
            "sun_dir": [_r(v) for v in light.sun_dir],
            "sun": _r(light.sun),
            "ambient": _r(light.ambient),
            "exposure": _r(light.exposure),
            "wb_gains": [_r(v) for v in light.wb_gains],
            "motion_blur_px": light.blur_px,
        },
    }
