"""The lychee task of seed 003 (YOLO-SCM): fruit boxes, clusters, branch masks, cut points.

``pickpoint synth --task lychee`` renders the scenes of
:mod:`pickpoint.data.synth.lychee_scene` (with :class:`LycheeGenerator`, which adds the fruit
skin and the canopy shadow) and labels them from the instance buffer:

* **fruit boxes** (detection, one class ``lychee``, seed 003 §3.1): the box of a fruit's visible
  pixels. A fruit is labelled when its cluster is not in the background canopy, at least
  :data:`MIN_VISIBLE_FRACTION` of its analytic disc (the pixels whose ray meets the sphere,
  counted beyond the image border too) and :data:`MIN_VISIBLE_PX` pixels are visible;
* per fruit ``occluded_by``: ``none`` when less than :data:`OCCLUDED_MIN` of its disc is hidden
  by something in front (no depth test is needed: a disc pixel that does not show the fruit is
  hidden by a nearer surface), else ``fruit`` or ``leaf`` (leaves, twigs and branches, seed
  003 §3.1 "branch and leaf occlusion"), whichever hides more pixels. The frame's ``occlusion``
  tag: ``both`` / ``fruit`` / ``leaf`` when any labelled fruit is hidden that way, else
  ``none`` (the "any" rule, docs/data.md);
* **clusters**: ground truth of the clustering (seed 003 §3.2, ARI), the box = union of the
  labelled fruits' boxes, and the **cut point** = the fork of the fruit-bearing branch
  (seed 003 §3.4, Fig. 25a) in 3D and in pixels. ``cut_visible``: the cut pixel is in the image,
  its +-:data:`CUT_WINDOW_PX` window shows the cluster's branch and the pixel itself is not a
  leaf or a fruit. ``branch_visible``: at least :data:`MIN_BRANCH_VISIBLE` of the branch samples
  between the fork and the cluster's top (the lowest 2 cm of the fruit-bearing branch above the
  fork and the sub-branches down to the box top: the part seed 003 §3.4 scans) are branch
  pixels of the mask;
* **branch mask** (segmentation, seed 003 §3.3): 1 where the pixel shows any woody part
  (:data:`~pickpoint.data.synth.lychee_scene.WOODY_KINDS`), else 0; 255 (ignore) is reserved.

Pixel conventions: ``*_px`` points are pixel centres at integers (:func:`pickpoint.rgbd.project`),
boxes are corner-origin ``x1 y1 x2 y2`` (x = u + 0.5), as in the rest of the ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.data.ground_truth import _r
from pickpoint.data.synth import SceneGenerator, SynthFrame, SynthParams
from pickpoint.data.synth.labels import _boxes_from_labels, make_labels
from pickpoint.data.synth.lychee_scene import (
    WOODY_KINDS,
    LycheeCluster,
    LycheeScene,
    generate_lychee_scene,
)
from pickpoint.data.synth.render import render
from pickpoint.data.synth.scene import FRUIT, LEAF, polyline_points

__all__ = [
    "CLASS_NAMES",
    "MIN_VISIBLE_FRACTION",
    "MIN_VISIBLE_PX",
    "ClusterTarget",
    "FruitTarget",
    "LycheeGenerator",
    "LycheeTargets",
    "branch_mask",
    "draw_lychee_labels",
    "lychee_annotation",
    "lychee_gt",
    "lychee_targets",
]

CLASS_NAMES = ("lychee",)
#: Smallest visible share of a labelled fruit's analytic disc.
MIN_VISIBLE_FRACTION = 0.25
#: Smallest number of visible pixels of a labelled fruit.
MIN_VISIBLE_PX = 20
#: Hidden share of the disc from which a fruit counts as occluded.
OCCLUDED_MIN = 0.15
#: Half size of the window around the cut pixel that must show the cluster's branch.
CUT_WINDOW_PX = 2
#: Share of the branch samples above the cluster that must be branch pixels.
MIN_BRANCH_VISIBLE = 0.3
Box = tuple[float, float, float, float]


class LycheeGenerator(SceneGenerator):
    """:class:`SceneGenerator` of lychee scenes; frame ``i`` draws from ``default_rng([seed,
    i])`` as usual, and the rendered colour gets the fruit skin and the canopy shadow."""

    def __init__(self, params: SynthParams | None = None, seed: int = 0) -> None:
        super().__init__(params, seed, generate_lychee_scene)

    def render_scene(self, scene: Any, rng: np.random.Generator, frame_id: str = "") -> SynthFrame:
        out = render(scene, self.params, rng)
        if isinstance(scene, LycheeScene):
            apply_lychee_look(scene, out.color, out.instances, out.depth_true_m)
        return SynthFrame(frame_id, scene, out, make_labels(scene, out, self.params),
                          self.intrinsics)  # fmt: skip


def _blobs(rng: np.random.Generator, h: int, w: int, gh: int, gw: int) -> np.ndarray:
    small = rng.random((max(gh, 2), max(gw, 2)), dtype=np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def apply_lychee_look(scene: LycheeScene, color: np.ndarray, inst: np.ndarray,
                      depth_m: np.ndarray) -> None:  # fmt: skip
    """In place on ``color`` (H, W, 3) uint8: a bumpy, speckled skin on fruit pixels (tubercles
    ~2 px) and, for the ``shadow`` light, a soft canopy shadow over 30-70 % of the scene (not
    the sky). The image has display gamma 2, so a linear factor k is sqrt(k) on the bytes."""
    h, w = inst.shape
    rng = np.random.default_rng(scene.look_seed)
    fruit = np.take(scene.lookup_tables()["kind"] == FRUIT, inst)
    skin = _blobs(rng, h, w, h // 2, w // 2)
    tex = 0.84 + 0.3 * skin - 0.1 * (skin < 0.15)
    gain = np.where(fruit, tex, np.float32(1.0)).astype(np.float32)
    if scene.light == "shadow":
        field_ = _blobs(rng, h, w, 3, 4) * 0.7 + _blobs(rng, h, w, 9, 12) * 0.3
        cut = np.quantile(field_, rng.uniform(0.3, 0.7))
        soft = np.clip((field_ - cut) / 0.06 + 0.5, 0.0, 1.0) * np.isfinite(depth_m)
        gain *= 1.0 - (1.0 - np.sqrt(scene.shadow_strength)) * soft
    np.copyto(color, np.clip(color * gain[..., None] + 0.5, 0, 255).astype(np.uint8))


def branch_mask(frame: SynthFrame) -> np.ndarray:
    """(H, W) uint8: 1 where the pixel shows a woody part (any cluster, main branches), else 0."""
    woody = np.isin(frame.scene.lookup_tables()["kind"], WOODY_KINDS).astype(np.uint8)
    return np.take(woody, frame.instances)


@dataclass(frozen=True)
class FruitTarget:
    """One fruit: ``box`` of its visible pixels (corner-origin) or None, ``center_px`` (2,)."""

    id: int
    cluster: int
    labelled: bool
    box: Box | None
    center_px: tuple[float, float]
    center_m: tuple[float, float, float]
    radius_m: float
    visible_px: int
    disc_px: int
    visible_fraction: float
    occluded_by: str


@dataclass(frozen=True)
class ClusterTarget:
    """One cluster: its fruits, box (union of labelled boxes) and the cut point (the fork)."""

    id: int
    background: bool
    fruit_ids: list[int]
    labelled_fruits: int
    box: Box | None
    cut_point_px: tuple[float, float]
    cut_point_m: tuple[float, float, float]
    cut_visible: bool
    branch_visible: bool
    branch_visible_share: float


@dataclass(frozen=True)
class LycheeTargets:
    fruits: list[FruitTarget]
    clusters: list[ClusterTarget]
    light: str
    occlusion: str


def _disc(scene: LycheeScene, c: np.ndarray, r: float) -> tuple[int, np.ndarray, int, int]:
    """Analytic disc of a sphere: ``(pixels in total, in-image mask of its box, x0, y0)``; a
    pixel belongs when the ray through its centre meets the sphere (exact, float64)."""
    h, w = scene.height, scene.width
    u, v = scene.project(c[None])[0]
    m = r * scene.fx / max(c[2] - r, 1e-3) * (1.0 + ((u - scene.cx) ** 2 + (v - scene.cy) ** 2)
                                              / scene.fx**2) + 2  # fmt: skip
    xs = np.arange(int(np.floor(u - m)), int(np.ceil(u + m)) + 1)
    ys = np.arange(int(np.floor(v - m)), int(np.ceil(v + m)) + 1)
    dx, dy = (xs - scene.cx) / scene.fx, (ys - scene.cy) / scene.fy
    dd = dx[None] ** 2 + dy[:, None] ** 2 + 1.0
    cd = c[0] * dx[None] + c[1] * dy[:, None] + c[2]
    hit = (c @ c) * dd - cd * cd < r * r * dd
    total = int(hit.sum())
    x0, y0 = min(max(xs[0], 0), w), min(max(ys[0], 0), h)
    x1, y1 = max(min(xs[-1] + 1, w), x0), max(min(ys[-1] + 1, h), y0)
    crop = hit[y0 - ys[0] : y1 - ys[0], x0 - xs[0] : x1 - xs[0]]
    return total, crop, int(x0), int(y0)


def _cluster_flags(frame: SynthFrame, mask: np.ndarray, cl: LycheeCluster, box: Box | None,
                   fruits: list[FruitTarget]) -> tuple[bool, bool, float, np.ndarray]:  # fmt: skip
    scene, inst = frame.scene, frame.instances
    h, w = inst.shape
    uv = scene.project(cl.fork[None])[0]
    cu, cv_ = int(np.rint(uv[0])), int(np.rint(uv[1]))
    cut_visible = False
    if 0 <= cu < w and 0 <= cv_ < h:
        k = CUT_WINDOW_PX
        win = inst[max(cv_ - k, 0) : cv_ + k + 1, max(cu - k, 0) : cu + k + 1]
        kind = int(scene.lookup_tables()["kind"][inst[cv_, cu]])
        cut_visible = bool(np.isin(win, cl.woody_ids).any()) and kind not in (LEAF, FRUIT)
    # branch samples between the fork and the cluster's top (every ~1 mm)
    if box is not None:
        v_top = box[1] - 0.5
    else:
        v_top = min((f.center_px[1] for f in fruits), default=uv[1])
    seg = np.linalg.norm(np.diff(cl.bearing, axis=0), axis=1).sum()
    s = np.arange(max(seg - 0.02, 0.0), seg, 0.001)
    pts = [polyline_points(cl.bearing, s)]
    for sub in cl.sub_branches:
        total = np.linalg.norm(np.diff(sub, axis=0), axis=1).sum()
        p = polyline_points(sub, np.arange(0.0, total, 0.001))
        pts.append(p[scene.project(p)[:, 1] <= v_top])
    p = np.concatenate(pts)
    suv = np.rint(scene.project(p)).astype(np.int64)
    ok = (suv[:, 0] >= 0) & (suv[:, 0] < w) & (suv[:, 1] >= 0) & (suv[:, 1] < h)
    share = float(mask[suv[ok, 1], suv[ok, 0]].sum() / max(len(suv), 1))
    return cut_visible, share >= MIN_BRANCH_VISIBLE, share, uv


def lychee_targets(frame: SynthFrame, mask: np.ndarray | None = None) -> LycheeTargets:
    """Fruits, clusters and the frame's light / occlusion tags (module docstring rules)."""
    scene: LycheeScene = frame.scene
    inst = frame.instances
    kind = np.take(scene.lookup_tables()["kind"], inst)
    mask = branch_mask(frame) if mask is None else mask
    n_f = len(scene.fruits)
    lut = np.zeros(len(scene.instances), np.int32)
    lut[[f.inst for f in scene.fruits]] = np.arange(1, n_f + 1)
    fruit_img = np.take(lut, inst)
    boxes = _boxes_from_labels(fruit_img, n_f)
    fruit_px = np.bincount(fruit_img.reshape(-1), minlength=n_f + 1)
    bg = {c.index for c in scene.clusters if c.background}
    fruits: list[FruitTarget] = []
    for f, box in zip(scene.fruits, boxes, strict=True):
        total, crop, x0, y0 = _disc(scene, f.center, f.radius)
        win = inst[y0 : y0 + crop.shape[0], x0 : x0 + crop.shape[1]]
        kwin = kind[y0 : y0 + crop.shape[0], x0 : x0 + crop.shape[1]]
        vis = int(fruit_px[f.index + 1])
        frac = min(vis / max(total, 1), 1.0)
        hidden = crop & (win != f.inst)
        by_fruit = int((hidden & (kwin == FRUIT)).sum())
        by_leaf = int(hidden.sum()) - by_fruit
        occ = "none"
        if (by_fruit + by_leaf) >= OCCLUDED_MIN * max(total, 1):
            occ = "fruit" if by_fruit >= by_leaf else "leaf"
        labelled = (f.cluster not in bg and box is not None and vis >= MIN_VISIBLE_PX
                    and frac >= MIN_VISIBLE_FRACTION)  # fmt: skip
        uv = scene.project(f.center[None])[0]
        fruits.append(FruitTarget(f.index, f.cluster, bool(labelled), box,
                                  (float(uv[0]), float(uv[1])), tuple(map(float, f.center)),
                                  float(f.radius), vis, total, float(frac), occ))  # fmt: skip
    clusters: list[ClusterTarget] = []
    for cl in scene.clusters:
        mine = [fruits[f.index] for f in cl.fruits]
        lab = [t.box for t in mine if t.labelled]
        box = None
        if lab:
            box = (min(b[0] for b in lab), min(b[1] for b in lab), max(b[2] for b in lab),
                   max(b[3] for b in lab))  # fmt: skip
        cut_vis, br_vis, share, uv = _cluster_flags(frame, mask, cl, box, mine)
        fork_m = tuple(map(float, cl.fork))
        clusters.append(ClusterTarget(cl.index, cl.background, [t.id for t in mine], len(lab),
                                      box, (float(uv[0]), float(uv[1])), fork_m, cut_vis,
                                      br_vis, share))  # fmt: skip
    kinds = {t.occluded_by for t in fruits if t.labelled}
    occlusion = {(True, True): "both", (True, False): "fruit", (False, True): "leaf"}.get(
        ("fruit" in kinds, "leaf" in kinds), "none"
    )
    return LycheeTargets(fruits, clusters, scene.light, occlusion)


def lychee_annotation(frame: SynthFrame, targets: LycheeTargets) -> ImageAnn:
    """Detection annotation (class 0 ``lychee``, no keypoints) of the labelled fruits."""
    h, w = frame.color.shape[:2]
    objs = [ObjectAnn(0, t.box, np.zeros((0, 3))) for t in targets.fruits if t.labelled]
    return ImageAnn(f"{frame.frame_id}.png", w, h, objs)


def lychee_gt(targets: LycheeTargets) -> dict[str, Any]:
    """The ``"lychee"`` object of ``raw/<frame>.json`` (docs/data.md gives its shape)."""

    def box(b: Box | None) -> list[float] | None:
        return None if b is None else [_r(v, 3) for v in b]

    return {
        "light": targets.light,
        "occlusion": targets.occlusion,
        "fruits": [
            {"id": t.id, "cluster": t.cluster, "labelled": t.labelled, "box": box(t.box),
             "center_px": [_r(v) for v in t.center_px], "center_m": [_r(v) for v in t.center_m],
             "radius_m": _r(t.radius_m), "visible_fraction": _r(t.visible_fraction, 4),
             "occluded_by": t.occluded_by}
            for t in targets.fruits
        ],
        "clusters": [
            {"id": c.id, "fruit_ids": c.fruit_ids, "labelled_fruits": c.labelled_fruits,
             "box": box(c.box), "cut_point_px": [_r(v) for v in c.cut_point_px],
             "cut_point_m": [_r(v) for v in c.cut_point_m], "cut_visible": c.cut_visible,
             "branch_visible": c.branch_visible}
            for c in targets.clusters
        ],
    }  # fmt: skip


_PALETTE = ((255, 60, 60), (60, 160, 255), (255, 220, 0), (0, 230, 120), (255, 0, 255),
            (0, 255, 255), (255, 140, 0), (160, 90, 255))  # fmt: skip


def draw_lychee_labels(frame: SynthFrame, targets: LycheeTargets | None = None) -> np.ndarray:
    """Colour image with the branch mask tinted cyan, fruit boxes coloured by cluster, each
    near cluster's cut point as a cross (white x when hidden), and the light/occlusion tags."""
    mask = branch_mask(frame)
    targets = targets or lychee_targets(frame, mask)
    img = frame.color.copy()
    tint = np.array([0, 255, 255], np.float32)
    sel = mask.astype(bool)
    img[sel] = (img[sel] * 0.45 + tint * 0.55).astype(np.uint8)
    for t in targets.fruits:
        if t.labelled:
            x0, y0, x1, y1 = (int(round(v)) for v in t.box)
            cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), _PALETTE[t.cluster % 8], 1)
    for c in targets.clusters:
        if c.background:
            continue
        u, v = (int(round(x)) for x in c.cut_point_px)
        colour = _PALETTE[c.id % 8] if c.cut_visible else (255, 255, 255)
        marker = cv2.MARKER_CROSS if c.cut_visible else cv2.MARKER_TILTED_CROSS
        cv2.drawMarker(img, (u, v), colour, marker, 14, 2)
    cv2.putText(img, f"{targets.light} / {targets.occlusion}", (4, img.shape[0] - 6),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)  # fmt: skip
    return img
