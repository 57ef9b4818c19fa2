"""The large-tomato task of seed 001 (YOLO-TMPPD): four classes and four keypoints.

``pickpoint synth --task tomato`` renders the scenes of
:mod:`pickpoint.data.synth.tomato_scene` and labels them exactly as seed 001 §2.2 describes:

====  ===============  =========================================  ===========================
 id    name             box (visible pixels of ...)               keypoints
====  ===============  =========================================  ===========================
 0     ``tomato_stem``  a pickable tomato + its calyx + pedicel    p1, p2, p3, p4
 1     ``stem``         the pedicel of a pickable tomato           p1 (p2..p4 = ``0 0 0``)
 2     ``tomato``       a pickable tomato (stage firm or ripe)     p2, p3, p4 (p1 = ``0 0 0``)
 3     ``immature``     an unpickable tomato (green, turning)      none (box only, §2.2)
====  ===============  =========================================  ===========================

Keypoints, in order: p1 pedicel (the picking / cut point on the stem), p2 calyx-fruit union,
p3 fruit centre, p4 fruit bottom (seed 001 §2.2). Seed 001 gives the keypoint order and says
that "p1 is the keypoint on the stem; p2, p3 and p4 are the keypoints on the tomato" and that
"all keypoints were constrained within their corresponding object-bounding boxes"; pickpoint
therefore gives each box the keypoints that lie on its object (docs/decisions.md, "Seed 001
labels"). Visibility is 2 when the point's pixel shows its own object (the pedicel for p1; the
fruit or its calyx for p2-p4; p4, on the silhouette, within one pixel), 1 when it is inside the
image but hidden (``pi_NO``; written only with ``occluded_visibility=1``, else ``0 0 0``), 0
outside the image. A hidden point outside its (visible) box is not labelled (the constraint).

Labelling rules: a tomato is labelled when its centre lies within the working distance
(``SynthParams.working_distance_m``; seed 001 §2.1 photographed from 200-1000 mm), at least
:data:`MIN_VISIBLE_FRACTION` of its disc and :data:`MIN_VISIBLE_PX` pixels are visible. A stem
box (class 1) is written when at least half the pedicel is visible (seed 001 §2.2: "pedicels
visible and with no more than 50 % ... occlusion"). Flipping an image left-right keeps every
keypoint's meaning, so ``flip_idx`` is the identity ``[0, 1, 2, 3]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.data.ground_truth import _r
from pickpoint.data.synth import SynthFrame, SynthParams
from pickpoint.data.synth.labels import _boxes_from_labels as _boxes
from pickpoint.data.synth.labels import rle_encode_box
from pickpoint.data.synth.tomato_scene import TomatoRecord

__all__ = [
    "FLIP_IDX",
    "KPT_NAMES",
    "LABELME_KPT_NAMES",
    "MIN_VISIBLE_FRACTION",
    "MIN_VISIBLE_PX",
    "TOMATO_CLASS_NAMES",
    "TomatoTarget",
    "draw_tomato_labels",
    "tomato_annotation",
    "tomato_gt_entry",
    "tomato_targets",
]

#: Class names, id = index (seed 001 §2.2, Fig. 3b).
TOMATO_CLASS_NAMES = ("tomato_stem", "stem", "tomato", "immature")
TOMATO_STEM, STEM, TOMATO, IMMATURE = range(4)
#: Keypoint names in label order (seed 001 §2.2).
KPT_NAMES = ("pedicel", "calyx", "centre", "bottom")
#: Keypoint names in LabelMe files: seed 001's own ``p1``..``p4`` (hidden: ``p1_NO``.., §2.2).
LABELME_KPT_NAMES = ("p1", "p2", "p3", "p4")
#: Left-right flipping keeps each keypoint's meaning.
FLIP_IDX = (0, 1, 2, 3)
#: The keypoints each class carries (indices into :data:`KPT_NAMES`).
CLASS_KEYPOINTS = {TOMATO_STEM: (0, 1, 2, 3), STEM: (0,), TOMATO: (1, 2, 3), IMMATURE: ()}
#: Smallest visible share of the analytic disc of a labelled tomato.
MIN_VISIBLE_FRACTION = 0.25
#: Smallest number of visible fruit pixels of a labelled tomato.
MIN_VISIBLE_PX = 40
#: Share of the pedicel samples that must be visible for a stem box.
MIN_STEM_VISIBLE = 0.5

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class TomatoTarget:
    """One tomato of a frame as the task sees it.

    ``uv`` (4, 2) are the keypoints projected (pixel centres at integers), ``visibility`` (4,)
    2 / 1 / 0 as in the module docstring (before the per-class selection); boxes are
    corner-origin ``xyxy`` or None. ``labelled`` and ``reason`` say whether (and why not) it is
    a training target.
    """

    record: TomatoRecord
    uv: np.ndarray
    visibility: np.ndarray
    tomato_box: Box | None
    stem_box: Box | None
    combined_box: Box | None
    visible_px: int
    visible_fraction: float
    stem_visible: float
    labelled: bool
    reason: str

    @property
    def pickable(self) -> bool:
        return self.record.pickable


def _union(a: Box | None, b: Box | None) -> Box | None:
    if a is None or b is None:
        return a or b
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


def _owns(inst: np.ndarray, uv: np.ndarray, ids: set[int], radius: int) -> bool:
    h, w = inst.shape
    u, v = int(np.rint(uv[0])), int(np.rint(uv[1]))
    win = inst[max(v - radius, 0) : v + radius + 1, max(u - radius, 0) : u + radius + 1]
    return bool(win.size and np.isin(win, list(ids)).any())


def tomato_targets(frame: SynthFrame, params: SynthParams) -> list[TomatoTarget]:
    """Every tomato of ``frame`` (``frame.scene.tomatoes`` order) with the module's rules."""
    scene, inst = frame.scene, frame.instances
    recs: list[TomatoRecord] = list(scene.tomatoes)
    h, w = inst.shape
    n_inst = len(scene.instances)
    fruit_lut = np.zeros(n_inst, np.int32)  # fruit + calyx -> tomato number + 1
    stem_lut = np.zeros(n_inst, np.int32)  # pedicel -> tomato number + 1
    for i, r in enumerate(recs):
        fruit_lut[[r.fruit_inst, r.calyx_inst]] = i + 1
        stem_lut[r.pedicel_inst] = i + 1
    fruit_img = np.take(fruit_lut, inst)
    stem_img = np.take(stem_lut, inst)
    fruit_boxes = _boxes(fruit_img, len(recs))
    stem_boxes = _boxes(stem_img, len(recs))
    only_fruit = np.take(np.isin(np.arange(n_inst), [r.fruit_inst for r in recs]), inst)
    fruit_px = np.bincount(fruit_img[only_fruit], minlength=len(recs) + 1)
    lo, hi = params.working_distance_m
    out = []
    for i, r in enumerate(recs):
        uv = scene.project(r.keypoints_xyz)
        in_img = (uv >= -0.5).all(axis=1) & (uv[:, 0] < w - 0.5) & (uv[:, 1] < h - 0.5)
        own = ({r.pedicel_inst}, {r.fruit_inst, r.calyx_inst}, {r.fruit_inst, r.calyx_inst},
               {r.fruit_inst})  # fmt: skip
        vis = np.zeros(4, np.int64)
        for k in range(4):
            if in_img[k]:
                vis[k] = 2 if _owns(inst, uv[k], own[k], 1 if k == 3 else 0) else 1
        samples = scene.project(
            np.concatenate(
                [
                    r.pedicel[:1] + (r.pedicel[-1:] - r.pedicel[:1]) * t
                    for t in np.linspace(0.05, 0.95, 7)
                ]
            )  # fmt: skip
        )
        stem_vis = float(np.mean([_owns(inst, s, {r.pedicel_inst}, 0) for s in samples]))
        area = np.pi * (scene.fx * r.radius / r.center[2]) ** 2
        px = int(fruit_px[i + 1])
        frac = float(min(px / area, 1.0))
        reason = ""
        if not lo <= r.center[2] <= hi:
            reason = f"centre depth {r.center[2]:.3f} m outside working distance {lo}-{hi} m"
        elif fruit_boxes[i] is None or px < MIN_VISIBLE_PX:
            reason = f"only {px} visible pixels (< {MIN_VISIBLE_PX})"
        elif frac < MIN_VISIBLE_FRACTION:
            reason = f"visible fraction {frac:.2f} < {MIN_VISIBLE_FRACTION}"
        t_box, s_box = fruit_boxes[i], stem_boxes[i]
        # visible points lie on their object's pixels; make sure at sub-pixel level
        xy = uv + 0.5
        for k in (1, 2, 3):
            if vis[k] == 2 and t_box is not None:
                t_box = _union(t_box, (xy[k, 0], xy[k, 1], xy[k, 0], xy[k, 1]))
        if vis[0] == 2 and s_box is not None:
            s_box = _union(s_box, (xy[0, 0], xy[0, 1], xy[0, 0], xy[0, 1]))
        out.append(
            TomatoTarget(
                record=r, uv=uv, visibility=vis, tomato_box=t_box,
                stem_box=s_box if stem_vis >= MIN_STEM_VISIBLE else None,
                combined_box=_union(t_box, s_box), visible_px=px, visible_fraction=frac,
                stem_visible=stem_vis, labelled=reason == "", reason=reason,
            )
        )  # fmt: skip
    return out


def _keypoints(t: TomatoTarget, cls: int, box: Box, occluded_visibility: int) -> np.ndarray:
    kp = np.zeros((4, 3))
    x0, y0, x1, y1 = box
    for k in CLASS_KEYPOINTS[cls]:
        x, y = t.uv[k] + 0.5
        v = int(t.visibility[k])
        if v == 1 and (occluded_visibility == 0 or not (x0 <= x <= x1 and y0 <= y <= y1)):
            v = 0
        if v == 2 and not (x0 <= x <= x1 and y0 <= y <= y1):
            v = 0  # e.g. p1 of the stem box when the knuckle is just outside its pixels
        if v:
            kp[k] = (x, y, v)
    return kp


def target_objects(t: TomatoTarget, occluded_visibility: int = 0) -> list[ObjectAnn]:
    """The label rows of one labelled tomato (module docstring table)."""
    if not t.labelled:
        return []
    if not t.pickable:
        return [ObjectAnn(IMMATURE, t.tomato_box, np.zeros((4, 3)))]
    rows = []
    for cls, box in ((TOMATO_STEM, t.combined_box), (STEM, t.stem_box), (TOMATO, t.tomato_box)):
        if box is not None:
            rows.append(ObjectAnn(cls, box, _keypoints(t, cls, box, occluded_visibility)))
    return rows


def tomato_annotation(
    frame: SynthFrame, params: SynthParams, occluded_visibility: int = 0
) -> ImageAnn:
    """YOLO-pose annotation (4 classes, 4 keypoints) of the frame's labelled tomatoes."""
    h, w = frame.color.shape[:2]
    targets = tomato_targets(frame, params)
    objs = [o for t in targets for o in target_objects(t, occluded_visibility)]
    return ImageAnn(f"{frame.frame_id}.png", w, h, objs)


def tomato_gt_entry(t: TomatoTarget, inst: np.ndarray) -> dict[str, Any]:
    """The ground-truth JSON entry of one tomato (``raw/<frame>.json``, ``tomatoes[i]``)."""
    r = t.record

    def box(b: Box | None) -> list[float] | None:
        return None if b is None else [_r(v, 3) for v in b]

    entry: dict[str, Any] = {
        "index": r.index,
        "bunch": r.bunch,
        "row": r.row,
        "ripeness": r.stage,
        "pickable": r.pickable,
        "labelled": t.labelled,
        "reason": t.reason,
        "center_xyz_m": [_r(v) for v in r.center],
        "radius_m": _r(r.radius),
        "axis": [_r(v) for v in r.axis],
        "keypoint_names": list(KPT_NAMES),
        "keypoints_xyz_m": [[_r(v) for v in p] for p in r.keypoints_xyz],
        "keypoints_xy": [[_r(u + 0.5), _r(v + 0.5)] for u, v in t.uv],
        "visibility": [int(v) for v in t.visibility],
        "boxes": {
            "tomato_stem": box(t.combined_box) if r.pickable else None,
            "stem": box(t.stem_box) if r.pickable else None,
            "tomato": box(t.tomato_box) if r.pickable else None,
            "immature": None if r.pickable else box(t.tomato_box),
        },
        "visible_px": t.visible_px,
        "visible_fraction": _r(t.visible_fraction, 4),
        "stem_visible": _r(t.stem_visible, 3),
    }
    if t.tomato_box is not None and t.visible_px > 0:
        x0, y0, x1, y1 = (int(v) for v in t.tomato_box)
        crop = np.isin(inst[y0:y1, x0:x1], [r.fruit_inst, r.calyx_inst])
        entry["mask_rle"] = rle_encode_box(crop, x0, y0, *inst.shape)
    return entry


#: Drawing colours (RGB) of the contact sheet, per keypoint p1..p4.
_KP_COLOURS = ((255, 0, 255), (255, 230, 0), (255, 40, 40), (0, 220, 255))


def draw_tomato_labels(frame: SynthFrame, params: SynthParams | None = None) -> np.ndarray:
    """Colour image with the tomato task's labels: combined box white, stem box yellow,
    pickable tomato blue, immature aqua; keypoints p1 magenta cross, p2 yellow, p3 red, p4 cyan
    dots; hidden (``pi_NO``) points as small white x."""
    params = params or SynthParams(width=frame.color.shape[1], height=frame.color.shape[0])
    img = frame.color.copy()

    def rect(b: Box | None, colour: tuple[int, int, int], th: int) -> None:
        if b is not None:
            x0, y0, x1, y1 = (int(round(v)) for v in b)
            cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colour, th)

    for t in tomato_targets(frame, params):
        if not t.labelled:
            continue
        if not t.pickable:
            rect(t.tomato_box, (0, 230, 230), 1)
            continue
        rect(t.combined_box, (255, 255, 255), 1)
        rect(t.stem_box, (255, 230, 0), 1)
        rect(t.tomato_box, (30, 90, 255), 2)
        for k in range(4):
            u, v = (int(round(c)) for c in t.uv[k])
            if t.visibility[k] == 2:
                if k == 0:
                    cv2.drawMarker(img, (u, v), _KP_COLOURS[0], cv2.MARKER_CROSS, 14, 2)
                else:
                    cv2.circle(img, (u, v), 3, _KP_COLOURS[k], -1)
            elif t.visibility[k] == 1:
                cv2.drawMarker(img, (u, v), (255, 255, 255), cv2.MARKER_TILTED_CROSS, 7, 1)
    return img
