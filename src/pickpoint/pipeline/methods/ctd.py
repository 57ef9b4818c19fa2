"""YOLOv7-tiny-CTD's method (seed 002 §2.2.2-2.2.5, §2.4): single ripe cherry tomatoes.

The recipe, from the frame to targets with a 3D centre, a diameter and a gripper opening:

1. **Input** (§2.2.5 (1)): the ``ctd`` encoding of :mod:`pickpoint.rgbd.encodings` - L, a, b and
   the normal-angle code inside the Lab/depth ROI - built by the driver as the model declares.
2. **Where the detector looks** (§2.2.2): ``input_mode="patch"`` cuts the frame into a patch grid,
   keeps patches with at least ``min_roi_px`` ROI pixels (Eq. 4, S_p; the ROI of Eqs. 1-3 with
   morphology is :func:`pickpoint.rgbd.roi_mask`), merges neighbouring patches
   (:func:`pickpoint.rgbd.merge_patches`) and runs the detector on the merged patches as one
   batch, mapping boxes back to the frame; ``"full"`` runs it on the whole frame. Patches are cut
   from the frame resized to the scale the network sees in full-frame mode (``patch_scale``
   ``None``), so a model trained on whole frames sees fruit at its training size; give
   ``patch_scale=1.0`` for a model trained at native resolution (the paper's motivation: no
   down-sampling).
3. **No objectness** (§2.2.5 (2)): Ultralytics' anchor-free ``Detect`` head has none - a box
   carries its class score only - which is what the paper does to YOLOv7-tiny.
4. **Classness** (§2.2.5 (3), Eq. 10; :func:`pickpoint.rgbd.fruit.classness`) from the depth in
   each candidate box: ``classness="replace"`` (the paper: it is *the* score of the box),
   ``"multiply"`` (network score x Classness) or ``"off"``. Candidates are first gated by the
   network score ``candidate_conf``; the final score is compared with ``PerceptionConfig.conf``.
5. **NMS** (§2.2.5 (4)): ``nms="cwd"`` is Eq. 11's CWD-NMS; the other variants of seed 002
   Table 1 are selectable (:mod:`pickpoint.models.nms`).
6. **The target** (§2.4): the fruit's diameter and 3D centre from the box and the depth
   (:func:`pickpoint.rgbd.fruit.fruit_geometry`), the gripper opening = diameter + 1 cm, and the
   harvest order "the closest and fully exposed one": targets estimated to be hidden in part
   (:func:`exposure`) are reported but not put in the sequence.

The named point is ``centre``: the projection of the estimated 3D centre, with that centre's
depth handed to the shared 3D stage (``MethodOutput.points_depth_m``), so ``xyz_camera`` of a
target is the fruit centre, not its front surface.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import cv2
import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.models.candidates import Candidates, raw_candidates
from pickpoint.pipeline.methods.base import (
    FrameInputs,
    Method,
    MethodOutput,
    options_from_mapping,
    register_method,
)
from pickpoint.rgbd.fruit import FRUIT_METHODS, classness, fruit_geometry
from pickpoint.rgbd.roi import merge_patches, roi_mask, roi_patches

__all__ = ["CTD", "CTDOptions", "CTDPrediction", "exposure"]

#: Letterbox padding value of Ultralytics (grey 114), used for the padded patch batch.
PAD_VALUE = 114


@dataclass(frozen=True)
class CTDOptions:
    """Settings of the seed 002 method (``PerceptionConfig.method_options``).

    Attributes:
        input_mode: ``patch`` (seed 002 §2.2.2, ROI patches as one batch) or ``full``.
        patch_px: side of the patch grid, pixels of the frame (the paper gives none).
        min_roi_px: S_p threshold of Eq. 4 (the paper: 10).
        merge_gap_px, merge_border_px: patch merging distances of §2.2.2 (pixels).
        patch_scale: resize factor of the frame before patches are cut; ``None`` = the
            full-frame network scale (``imgsz / max(H, W)``).
        classness: ``replace`` (the paper), ``multiply`` or ``off`` (step 4 above).
        candidate_conf: network-score gate of the candidates scored by Classness.
        nms: a name of :data:`pickpoint.models.nms.NMS_METHODS` (the paper: ``cwd``).
        nms_iou: the threshold T of Eq. 11 (CIoU for cwd, IoU for the others).
        geometry: diameter / centre estimator of :func:`pickpoint.rgbd.fruit.fruit_geometry`.
        grip_margin_m: added to the diameter for the gripper opening (§2.4: about 1 cm).
        exposed_min_aspect, exposed_max_front: thresholds of :func:`exposure`.
        min_score: final score threshold (after Classness); ``None`` = ``PerceptionConfig.conf``.
    """

    input_mode: str = "patch"
    patch_px: int = 160
    min_roi_px: int = 10
    merge_gap_px: int = 0
    merge_border_px: int = 0
    patch_scale: float | None = None
    classness: str = "replace"
    candidate_conf: float = 0.1
    nms: str = "cwd"
    nms_iou: float = 0.5
    geometry: str = "sphere"
    grip_margin_m: float = 0.01
    exposed_min_aspect: float = 0.8
    exposed_max_front: float = 0.1
    min_score: float | None = None

    def __post_init__(self) -> None:
        from pickpoint.models.nms import NMS_METHODS  # torch: imported when a CTD is built

        choices = {
            "input_mode": ("patch", "full"),
            "classness": ("replace", "multiply", "off"),
            "nms": NMS_METHODS,
            "geometry": FRUIT_METHODS,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(
                    f"ctd method option {name}: expected one of {', '.join(allowed)}, "
                    f"got {getattr(self, name)!r}"
                )
        for name in ("patch_px", "min_roi_px", "merge_gap_px", "merge_border_px"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int)
                or v < (1 if name == "patch_px" else 0)
            ):
                raise ConfigError(
                    f"ctd method option {name}: expected an integer >= "
                    f"{1 if name == 'patch_px' else 0}, got {v!r}"
                )
        for name, lo, hi in (
            ("candidate_conf", 0.0, 1.0),
            ("nms_iou", 0.0, 1.0),
            ("grip_margin_m", 0.0, 0.2),
            ("exposed_min_aspect", 0.0, 1.0),
            ("exposed_max_front", 0.0, 1.0),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
                raise ConfigError(f"ctd method option {name}: expected {lo}..{hi}, got {v!r}")
        m = self.min_score
        if m is not None and (
            isinstance(m, bool) or not isinstance(m, int | float) or not 0 <= m <= 1
        ):
            raise ConfigError(f"ctd method option min_score: expected 0..1 or null, got {m!r}")
        s = self.patch_scale
        if s is not None and (
            isinstance(s, bool) or not isinstance(s, int | float) or not 0.05 <= s <= 4
        ):
            raise ConfigError(f"ctd method option patch_scale: expected 0.05..4 or null, got {s!r}")

    @classmethod
    def from_mapping(cls, data: dict[str, Any] | None) -> CTDOptions:
        """From ``PerceptionConfig.method_options``; unknown keys name the known ones."""
        return options_from_mapping(cls, data, "ctd")


@dataclass
class CTDPrediction:
    """What :meth:`CTD.predict` hands to :meth:`CTD.postprocess`: the kept boxes with their
    scores (after Classness and NMS), the network score and Classness of each, and how many
    patches were run (0 in full-frame mode)."""

    boxes: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    network_score: np.ndarray
    classness: np.ndarray
    patches: np.ndarray
    candidates: int


def exposure(depth_mm: np.ndarray, boxes: np.ndarray, surface_m: np.ndarray, opts: CTDOptions,
             margin_mm: float = 15.0) -> np.ndarray:  # fmt: skip
    """(N,) bool: is the fruit in each box judged *fully exposed* (seed 002 §2.4)?

    The paper does not say how the robot tells; our rule, from the box and the depth alone:
    the box does not touch the image border (2 px), its aspect ratio ``min(w, h) / max(w, h)``
    is at least ``exposed_min_aspect`` (a partly hidden sphere gives a cut, elongated box), and
    at most ``exposed_max_front`` of its valid depths lie more than ``margin_mm`` in front of
    the fruit's surface (a leaf or another fruit in front of it).
    """
    h, w = depth_mm.shape
    out = np.zeros(len(boxes), dtype=bool)
    for i, (b, zs) in enumerate(zip(boxes, surface_m, strict=True)):
        x0, y0, x1, y1 = (float(v) for v in b)
        if x0 < 2 or y0 < 2 or x1 > w - 2 or y1 > h - 2 or not math.isfinite(zs):
            continue
        bw, bh = x1 - x0, y1 - y0
        if min(bw, bh) / max(bw, bh, 1e-9) < opts.exposed_min_aspect:
            continue
        crop = depth_mm[int(y0) : int(math.ceil(y1)), int(x0) : int(math.ceil(x1))]
        valid = crop[crop > 0].astype(np.float64)
        if valid.size == 0:
            continue
        front = np.mean(valid < zs * 1000.0 - margin_mm)
        out[i] = front <= opts.exposed_max_front
    return out


@register_method
class CTD(Method):
    """Seed 002 §2.2.2-2.2.5, §2.4: single ripe fruit, Classness, CWD-NMS, diameter."""

    name = "ctd"
    point_names = ("centre",)
    primary_point = "centre"
    task = "detect"
    cites = "seed 002 §2.2.2-2.2.5, §2.4"
    needs_frame: ClassVar[bool] = True
    options_cls = CTDOptions
    threshold_option = "min_score"  # after Classness; None: PerceptionConfig.conf

    def check_model(self, model: Any, model_name: str) -> None:
        """Also take the operating point a trained model carries: its YAML's
        ``method_options`` (written by ``scripts/ctd_operating_point.py``) are the defaults,
        ``PerceptionConfig.method_options`` override them."""
        super().check_model(model, model_name)
        self.options = self.carried_options(model, model_name, CTDOptions) or self.options

    @functools.cached_property
    def pickable_ids(self) -> tuple[int, ...]:
        """Seed 002 detects one target type (§2.2.5 (2)): with the default
        ``pickable_names`` (the bunch task's ``pickable``), every class of the model is a
        target; names given in the config are checked as for any method."""
        from pickpoint.pipeline.config import PerceptionConfig

        if tuple(self.config.pickable_names) == PerceptionConfig().pickable_names:
            return tuple(sorted(self.names))
        return Method.pickable_ids.func(self)  # type: ignore[attr-defined]

    # ---- the detector: whole frame or ROI patches ---------------------------------------------
    def patch_boxes(self, frame: FrameInputs) -> np.ndarray:
        """(M, 4) int64 merged ROI patches ``x0, y0, x1, y1`` of the frame (native pixels)."""
        o, cfg = self.options, self.config
        mask = roi_mask(frame.color, frame.depth_mm, near_mm=cfg.near_mm, far_mm=cfg.far_mm)
        kept = roi_patches(mask, o.patch_px, o.min_roi_px)
        h, w = mask.shape
        return merge_patches(kept, (w, h), o.merge_gap_px, o.merge_border_px)

    def candidates(
        self, model: Any, x: np.ndarray, imgsz: int, frame: FrameInputs
    ) -> tuple[Candidates, np.ndarray]:
        """Pre-NMS candidates of one frame (step 2), boxes in frame pixels, and the merged ROI
        patches run ((M, 4) int64 ``x0, y0, x1, y1``; none in full-frame mode)."""
        o, cfg = self.options, self.config
        if o.input_mode == "full":
            c = raw_candidates(model, [x], imgsz, o.candidate_conf, cfg.device)[0]
            return c, np.zeros((0, 4), np.int64)
        patches = self.patch_boxes(frame)
        if len(patches) == 0:
            return Candidates.empty(), patches
        h, w = x.shape[:2]
        s = o.patch_scale or imgsz / max(h, w)
        xs = (
            x
            if s == 1
            else cv2.resize(x, (round(w * s), round(h * s)), interpolation=cv2.INTER_LINEAR)
        )
        sp = (
            np.stack([np.floor(patches[:, :2] * s), np.ceil(patches[:, 2:] * s)], axis=1)
            .reshape(-1, 4)
            .astype(np.int64)
        )
        sp[:, [0, 2]] = np.clip(sp[:, [0, 2]], 0, xs.shape[1])
        sp[:, [1, 3]] = np.clip(sp[:, [1, 3]], 0, xs.shape[0])
        ph = int(math.ceil((sp[:, 3] - sp[:, 1]).max() / 32) * 32)
        pw = int(math.ceil((sp[:, 2] - sp[:, 0]).max() / 32) * 32)
        crops = []
        for x0, y0, x1, y1 in sp:
            crop = np.full((ph, pw, xs.shape[2]), PAD_VALUE, np.uint8)
            crop[: y1 - y0, : x1 - x0] = xs[y0:y1, x0:x1]
            crops.append(crop)
        cands = raw_candidates(model, crops, (ph, pw), o.candidate_conf, cfg.device)
        parts = []
        for (x0, y0, x1, y1), c in zip(sp, cands, strict=True):
            # drop boxes that lie in the padding only; clip the rest to the patch
            b = c.boxes
            inside = (b[:, 0] < x1 - x0) & (b[:, 1] < y1 - y0)
            c = Candidates(b[inside], c.scores[inside], c.classes[inside])
            c.boxes[:, [0, 2]] = np.clip(c.boxes[:, [0, 2]], 0, x1 - x0)
            c.boxes[:, [1, 3]] = np.clip(c.boxes[:, [1, 3]], 0, y1 - y0)
            parts.append(c.shifted(float(x0), float(y0), s))
        return Candidates.concatenate(parts), patches

    def predict(self, model: Any, x: np.ndarray, imgsz: int, frame: FrameInputs | None = None):
        """Candidates -> Classness -> NMS (steps 2, 4, 5 of the module docstring)."""
        if frame is None or frame.depth_mm is None:
            raise ConfigError(
                "method 'ctd' (seed 002) needs depth: the Classness of Eq. 10 and the fruit "
                "geometry are computed from it; pass an RGBDFrame with depth"
            )
        o, cfg = self.options, self.config
        cand, patches = self.candidates(model, x, imgsz, frame)
        conf = cfg.conf if o.min_score is None else o.min_score
        return score_and_suppress(cand, frame.depth_mm, o, cfg.near_mm, cfg.far_mm, conf,
                                  patches)  # fmt: skip

    def postprocess(self, pred: CTDPrediction, frame: FrameInputs | None = None) -> MethodOutput:
        n = len(pred.scores)
        if n == 0:
            out = MethodOutput.empty(1)
            out.points_depth_m = np.zeros((0, 1), np.float32)
            return out
        o = self.options
        xy = np.full((n, 1, 2), np.nan, np.float32)
        zc = np.full((n, 1), np.nan, np.float32)
        attrs: dict[str, Any] = {
            "diameter_m": np.full(n, np.nan, np.float32),
            "gripper_opening_m": np.full(n, np.nan, np.float32),
            "x_classness": pred.classness.astype(np.float64),
            "x_network_score": pred.network_score.astype(np.float64),
            "x_fully_exposed": np.zeros(n, np.int64),
        }
        actionable = np.ones(n, dtype=bool)
        rig = None if frame is None else frame.rig
        if frame is not None and frame.depth_mm is not None and rig is not None:
            geo = fruit_geometry(frame.depth_mm, pred.boxes, rig.color, method=o.geometry)
            ok = np.isfinite(geo.centre_xyz_m[:, 2])
            c = geo.centre_xyz_m[ok]
            k = rig.color
            xy[ok, 0, 0] = k.fx * c[:, 0] / c[:, 2] + k.cx + 0.5  # pixel centre -> corner origin
            xy[ok, 0, 1] = k.fy * c[:, 1] / c[:, 2] + k.cy + 0.5
            zc[ok, 0] = c[:, 2]
            attrs["diameter_m"] = geo.diameter_m.astype(np.float32)
            attrs["gripper_opening_m"] = (geo.diameter_m + o.grip_margin_m).astype(np.float32)
            exposed = exposure(frame.depth_mm, pred.boxes, geo.surface_depth_m, o)
            attrs["x_fully_exposed"] = exposed.astype(np.int64)
            actionable = exposed
        # targets without a 3D centre keep the box centre as their point (depth measured there)
        miss = ~np.isfinite(xy[:, 0, 0])
        xy[miss, 0] = np.stack(
            [(pred.boxes[miss, 0] + pred.boxes[miss, 2]) / 2,
             (pred.boxes[miss, 1] + pred.boxes[miss, 3]) / 2], axis=1)  # fmt: skip
        out = MethodOutput(pred.classes, pred.scores, pred.boxes, xy, np.ones((n, 1), np.float32),
                           attrs)  # fmt: skip
        out.points_depth_m = zc
        out.actionable = actionable
        out.counts = {"patches": int(len(pred.patches))}
        return out


def score_and_suppress(
    cand: Candidates,
    depth_mm: np.ndarray,
    opts: CTDOptions,
    z_min_mm: float,
    z_max_mm: float,
    conf: float,
    patches: np.ndarray | None = None,
) -> CTDPrediction:
    """Classness (Eq. 10) and the selected NMS (Eq. 11 for cwd) on one frame's candidates.

    Shared by the pipeline and ``pickpoint experiment nms`` so that both score boxes alike.
    """
    from pickpoint.models.nms import suppress

    net = cand.scores.astype(np.float32)
    if len(cand) and opts.classness != "off":
        cls_score = classness(depth_mm, cand.boxes, z_min_mm, z_max_mm).astype(np.float32)
    else:
        cls_score = np.full(len(cand), np.nan, np.float32)
    if opts.classness == "replace":
        score = cls_score
    elif opts.classness == "multiply":
        score = net * cls_score
    else:
        score = net
    keep = score >= conf
    kept = suppress(cand.boxes[keep], score[keep], opts.nms, opts.nms_iou, cand.classes[keep])
    src = np.flatnonzero(keep)[kept.index]
    return CTDPrediction(
        kept.boxes.astype(np.float32),
        kept.scores.astype(np.float32),
        kept.classes.astype(np.int64),
        net[src],
        cls_score[src],
        np.zeros((0, 4), np.int64) if patches is None else patches,
        int(len(cand)),
    )
