"""Exact labels from the instance buffer.

Bunch labels follow seed 000 §2.1.3: a bunch (truss) gets a box and one picking point; it is
``pickable`` (class 0) when the picking point on the peduncle (seed 000 Fig. 3) and its
neighbourhood along the peduncle are visible, ``non-pickable`` (class 1) when the stalk there is
hidden (by a leaf, the main stem, another bunch or its own fruit). Only bunches on the nearest row
("the nearest truss", seed 000 §2.1.3) whose picking point lies within the working distance are
labelled; the others are rendered, recorded in the ground truth with ``labelled: false`` and the
reason, and left out of the training labels.

Pixel conventions: ``uv`` are pixel coordinates with pixel centres at integers (as
:func:`pickpoint.rgbd.project`). Boxes and label coordinates are continuous image coordinates with
the origin at the top-left *corner* of the image (as Ultralytics, COCO and LabelMe use them):
``x_label = u + 0.5``. A box covering pixel columns ``c0..c1`` spans ``[c0, c1 + 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

from pickpoint.data.synth.render import RenderOutput
from pickpoint.data.synth.scene import BUNCH_KINDS, FRUIT, KIND_NAMES, Scene, SynthParams

CLASS_NAMES = ("pickable", "non-pickable")
PICKABLE, NON_PICKABLE = 0, 1


@dataclass
class BunchLabel:
    """Ground truth of one bunch. ``box_xyxy`` in corner-origin pixels (None if not visible)."""

    bunch: int
    row: int
    labelled: bool
    reason: str  # "" when labelled, else why not
    cls: int  # PICKABLE / NON_PICKABLE (meaningful for every visible bunch)
    box_xyxy: tuple[float, float, float, float] | None
    pick_xyz_m: tuple[float, float, float]  # camera frame
    pick_uv: tuple[float, float]  # pixel-centre convention (rgbd.project)
    visibility: int  # 2 visible, 1 in image but occluded, 0 outside the image / not labelled
    visible_px: int
    visible_fraction: float
    covered_by_construction: bool
    fruit_ids: list[int] = field(default_factory=list)


@dataclass
class FruitLabel:
    """Per-fruit ground truth (seed 002 single-fruit detection)."""

    inst: int
    bunch: int
    index: int
    ripeness: str
    center_xyz_m: tuple[float, float, float]
    radius_m: float
    box_xyxy: tuple[float, float, float, float] | None
    visible_px: int
    visible_fraction: float


@dataclass
class FrameLabels:
    bunches: list[BunchLabel]
    fruits: list[FruitLabel]

    @property
    def labelled(self) -> list[BunchLabel]:
        return [b for b in self.bunches if b.labelled]


def _boxes_from_labels(lab: np.ndarray, n: int) -> list[tuple[float, float, float, float] | None]:
    """Tight corner-origin boxes of labels 1..n in a label image (None when absent)."""
    out: list[tuple[float, float, float, float] | None] = []
    for sl in ndimage.find_objects(lab, max_label=n):
        if sl is None:
            out.append(None)
        else:
            out.append(
                (float(sl[1].start), float(sl[0].start), float(sl[1].stop), float(sl[0].stop))
            )
    return out


def make_labels(scene: Scene, out: RenderOutput, params: SynthParams) -> FrameLabels:
    """Bunch and fruit labels of a rendered scene (see the module docstring for the rules)."""
    inst = out.instances
    h, w = inst.shape
    lut = scene.lookup_tables()
    n_b = len(scene.bunches)
    n_inst = len(lut["kind"])
    # one pass over the instance buffer: tight box and pixel count of every instance. A bunch's
    # box is the union of its parts' boxes and its pixel count their sum (the same numbers as a
    # bunch label image would give, at a third of the cost)
    inst_boxes = _boxes_from_labels(inst, n_inst - 1)  # [j] is instance j + 1
    inst_px = np.bincount(inst.reshape(-1), minlength=n_inst)
    # bunch label of each instance: bunch index + 1 for the bunch's parts, else 0
    in_bunch = np.isin(lut["kind"], BUNCH_KINDS) & (lut["bunch"] >= 0)
    bunch_lut = np.where(in_bunch, lut["bunch"] + 1, 0).astype(np.int32)
    bunch_boxes: list[tuple[float, float, float, float] | None] = [None] * n_b
    for i in np.flatnonzero(bunch_lut[1:]).tolist():
        box = inst_boxes[i]
        if box is None:
            continue
        b = int(bunch_lut[i + 1]) - 1
        old = bunch_boxes[b]
        bunch_boxes[b] = box if old is None else (
            min(old[0], box[0]), min(old[1], box[1]), max(old[2], box[2]), max(old[3], box[3])
        )  # fmt: skip
    bunch_px = np.bincount(bunch_lut, weights=inst_px, minlength=n_b + 1).astype(np.int64)
    fruit_insts = np.flatnonzero(lut["kind"] == FRUIT)
    fruit_bunch_px = np.zeros(n_b, dtype=np.int64)
    fruit_bunch_area = np.zeros(n_b, dtype=np.float64)
    fruits: list[FruitLabel] = []
    rec_by_inst = {f.inst: f for b in scene.bunches for f in b.fruits}
    for fi in fruit_insts.tolist():
        f = rec_by_inst[fi]
        b = int(lut["bunch"][fi])
        # analytic unoccluded disc area (approximate for spheres off-axis)
        area = np.pi * (scene.fx * f.radius / f.center[2]) ** 2
        px = int(inst_px[fi])
        fruit_bunch_px[b] += px
        fruit_bunch_area[b] += area
        fruits.append(
            FruitLabel(
                inst=fi,
                bunch=b,
                index=int(lut["fruit"][fi]),
                ripeness=f.ripeness,
                center_xyz_m=tuple(float(c) for c in f.center),
                radius_m=float(f.radius),
                box_xyxy=inst_boxes[fi - 1],
                visible_px=px,
                visible_fraction=float(min(px / area, 1.0)),
            )
        )
    lo, hi = params.working_distance_m
    bunches: list[BunchLabel] = []
    for b in scene.bunches:
        pick = np.asarray(b.pick_point, dtype=np.float64)
        uv = scene.project(pick[None])[0]
        in_img = bool(-0.5 <= uv[0] < w - 0.5 and -0.5 <= uv[1] < h - 0.5)
        # the picking point and its neighbourhood along the peduncle must be visible
        samples = b.peduncle_samples(params.pick_neighbourhood_m, n=5)
        suv = np.rint(scene.project(samples)).astype(np.int64)
        inside = (suv[:, 0] >= 0) & (suv[:, 0] < w) & (suv[:, 1] >= 0) & (suv[:, 1] < h)
        visible = False
        if inside.all():
            owners = inst[suv[:, 1], suv[:, 0]]
            ped = set(b.peduncle_ids)
            visible = all(int(o) in ped for o in owners)
        cls = PICKABLE if visible else NON_PICKABLE
        frac = float(min(fruit_bunch_px[b.index] / max(fruit_bunch_area[b.index], 1e-9), 1.0))
        vis_px = int(bunch_px[b.index + 1])
        reason = ""
        if b.row != 0:
            reason = "not on the nearest row"
        elif not lo <= pick[2] <= hi:
            reason = f"picking point depth {pick[2]:.3f} m outside working distance {lo}-{hi} m"
        elif bunch_boxes[b.index] is None or vis_px < params.min_visible_px:
            reason = f"only {vis_px} visible pixels (< {params.min_visible_px})"
        elif frac < params.min_visible_fraction:
            reason = f"visible fruit fraction {frac:.2f} < {params.min_visible_fraction}"
        labelled = reason == ""
        box = bunch_boxes[b.index]
        if labelled and cls == PICKABLE:
            # the visible picking point is on a visible bunch pixel, hence inside the box; make
            # sure of it at sub-pixel level (the point may sit on the box's last pixel)
            x, y = uv[0] + 0.5, uv[1] + 0.5
            box = (min(box[0], x), min(box[1], y), max(box[2], x), max(box[3], y))
        visibility = 2 if (visible and in_img) else (1 if in_img else 0)
        bunches.append(
            BunchLabel(
                bunch=b.index,
                row=b.row,
                labelled=labelled,
                reason=reason,
                cls=cls,
                box_xyxy=box,
                pick_xyz_m=tuple(float(c) for c in pick),
                pick_uv=(float(uv[0]), float(uv[1])),
                visibility=visibility,
                visible_px=vis_px,
                visible_fraction=frac,
                covered_by_construction=b.covered_by_construction,
                fruit_ids=[f.inst for f in b.fruits],
            )
        )
    return FrameLabels(bunches, fruits)


def rle_encode(mask: np.ndarray) -> dict[str, Any]:
    """COCO uncompressed RLE of a binary (H, W) mask (column-major run lengths, zeros first)."""
    h, w = mask.shape
    flat = np.asarray(mask, dtype=bool).T.reshape(-1)
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat.size and flat[0]:
        counts = [0, *counts]
    return {"size": [int(h), int(w)], "counts": [int(c) for c in counts]}


def rle_encode_box(crop: np.ndarray, x0: int, y0: int, height: int, width: int) -> dict[str, Any]:
    """COCO RLE of a full ``height`` x ``width`` mask that is zero outside ``crop``.

    ``crop`` is the mask inside the box whose top-left pixel is ``(x0, y0)``; equal to
    ``rle_encode(full_mask)`` at a fraction of the cost (only the box's columns are scanned).
    """
    bh, bw = crop.shape
    cols = np.zeros((bw, height), dtype=bool)  # column-major: one row per image column
    cols[:, y0 : y0 + bh] = np.asarray(crop, dtype=bool).T
    flat = cols.reshape(-1)
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    counts = np.diff(np.concatenate([[0], change, [flat.size]])).tolist()
    if flat.size and flat[0]:
        counts = [0, *counts]
    counts[0] += x0 * height  # all-zero columns before the box
    if len(counts) % 2 == 1:  # ends with zeros: extend them
        counts[-1] += (width - x0 - bw) * height
    elif width - x0 - bw > 0:
        counts.append((width - x0 - bw) * height)
    return {"size": [int(height), int(width)], "counts": [int(c) for c in counts]}


def rle_decode(rle: dict[str, Any]) -> np.ndarray:
    """Inverse of :func:`rle_encode`."""
    h, w = rle["size"]
    counts = np.asarray(rle["counts"], dtype=np.int64)
    vals = np.arange(counts.size) % 2 == 1
    flat = np.repeat(vals, counts)
    if flat.size != h * w:
        from pickpoint.errors import FileFormatError

        raise FileFormatError(f"RLE counts sum to {flat.size}, expected size {h}x{w} = {h * w}")
    return flat.reshape(w, h).T.copy()


def kind_name(kind: int) -> str:
    return KIND_NAMES[kind]
