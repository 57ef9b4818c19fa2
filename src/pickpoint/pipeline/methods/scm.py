"""YOLO-SCM's method (seed 003 §3.2, §3.4, §1): lychee clusters and their cut on the branch.

The recipe, from the frame to cluster targets with a cut point in 3D (docs/seed003.md):

1. **Fruits** (§3.1): the ``yolo-scm`` detector (one class ``lychee``, colour input) finds the
   fruits; each is a target of its class with the named point ``centre`` (its box centre).
   Fruits are reported, not picked: the robot cuts a cluster's branch.
2. **Branches** (§3.3): a semantic segmenter (:mod:`pickpoint.models.segmentation`, option
   ``branch_model``) gives the branch mask of the colour image (class ``branch_class``).
3. **Clusters** (§3.2): MeanShift (the paper's best, default) or k-means groups the fruit centres
   (:mod:`.scm_grouping`), in the image (the paper) or in 3D (option ``space="3d"``: the fruit
   centres back-projected with the depth; the paper had none, §3.6). Fruits whose depth lies
   outside the working distance are not grouped: the shared stage drops them.
4. **Picking point** (§3.4, Fig. 25): from each cluster's rectangle (the union of its fruit
   boxes) upwards over the branch mask (:func:`.scm_picking.picking_point`). Each cluster is a
   target of the class ``lychee_cluster`` with the named point ``cut``; it is *actionable* (gets
   a place in the harvest order) when it has one.
5. **3D** (§3.6, §4 "mapping detected cutting points to 3D"): the cut's depth is the median of
   the branch pixels' depths around it (:func:`.scm_picking.cut_depth_m`, radius
   ``cut_depth_radius_px``), handed to the shared 3D stage, which back-projects every point.
6. **Order** (§1, §4 "priority harvesting regions"): :func:`.scm_picking.harvest_priority`, more
   fruits first, then the nearer cut, then the higher one: the attribute ``x_priority`` and
   :meth:`SCM.harvest_order`.

Attributes: ``cluster_id`` (a fruit's cluster, -1 none; -1 on cluster targets, which are the
clusters, not members), ``x_cluster`` (the cluster a cluster target stands for, -1 on fruits),
``x_fruits`` (fruits in the cluster; 1 on fruits), ``x_pick_rule`` (index into
:data:`.scm_picking.PICK_RULES`, -1 on fruits) and ``x_priority`` (-1 unranked). ``counts``:
``fruits`` and ``clusters`` kept by the shared stage.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from pickpoint.errors import ShapeError
from pickpoint.pipeline.methods.base import (
    FrameInputs,
    Method,
    MethodOutput,
    register_method,
)
from pickpoint.pipeline.methods.scm_grouping import cluster_rects, group_fruits
from pickpoint.pipeline.methods.scm_options import SCMOptions
from pickpoint.pipeline.methods.scm_picking import (
    PICK_RULES,
    cut_depth_m,
    harvest_priority,
    picking_point,
    tracked_picking_point,
)

__all__ = [
    "BRANCH_WEIGHTS",
    "CLUSTER_NAME",
    "NoBranchModelWarning",
    "POINT_NAMES",
    "SCM",
    "SCMOptions",
    "SCMPrediction",
    "WORKING_DISTANCE_MM",
]

#: The named points: ``cut`` (clusters, the primary point) and ``centre`` (fruits).
POINT_NAMES = ("cut", "centre")
#: Class name of the cluster targets, added after the detector's classes.
CLUSTER_NAME = "lychee_cluster"
#: Working distance of the lychee scenes, mm: the generator labels the clusters of the near
#: canopy, 0.3-1.2 m from the camera (docs/data.md, "Lychee scenes"); the demo and the
#: evaluation pass it as ``PerceptionConfig(near_mm=..., far_mm=...)``.
WORKING_DISTANCE_MM = (300.0, 1200.0)
#: File name of the packaged branch segmenter (``pickpoint/weights/``), used when present.
BRANCH_WEIGHTS = "scm-branch-synth.pt"


class NoBranchModelWarning(UserWarning):
    """The ``scm`` method runs without a branch segmenter: clusters get no cut point."""


@dataclass
class SCMPrediction:
    """What :meth:`SCM.predict` hands to :meth:`SCM.postprocess`: the detector's Ultralytics
    ``Results`` and the branch mask (H, W) bool of the frame (``None`` without a segmenter)."""

    results: Any
    branch_mask: np.ndarray | None


@register_method
class SCM(Method):
    """Seed 003 §3.2, §3.4: fruits, clusters, the cut on the branch, a cluster priority.

    Args:
        config, names: as for every method; the class :data:`CLUSTER_NAME` is added to
            ``names`` (the driver's dict, so that its results name the cluster targets).
        segmenter: a branch segmenter (``predict(color_rgb (H, W, 3) uint8) -> (H, W) uint8``
            class mask), e.g. from :func:`pickpoint.models.segmentation.load_segmenter`;
            ``None`` loads the one option ``branch_model`` names on first use.
    """

    name = "scm"
    point_names = POINT_NAMES
    primary_point = "cut"
    task = "detect"
    cites = "seed 003 §3.2, §3.4"
    needs_frame: ClassVar[bool] = True
    options_cls = SCMOptions
    threshold_option = "min_conf"  # the fruit detector's score gate; None: PerceptionConfig.conf

    def __init__(self, config: Any, names: dict[int, str], segmenter: Any = None) -> None:
        super().__init__(config, names)
        have = [k for k, v in self.names.items() if v == CLUSTER_NAME]
        self.cluster_class_id = have[0] if have else (max(self.names) + 1 if self.names else 1)
        self.fruit_ids = tuple(sorted(k for k in self.names if k != self.cluster_class_id))
        self.names[self.cluster_class_id] = CLUSTER_NAME
        if isinstance(names, dict):  # the driver's names: its results must know the class
            names.setdefault(self.cluster_class_id, CLUSTER_NAME)
        self._segmenter = segmenter
        self._segmenter_loaded = segmenter is not None
        self._warned = False

    @functools.cached_property
    def pickable_ids(self) -> tuple[int, ...]:
        """With the default ``pickable_names``, the cluster class (the robot cuts clusters);
        names given in the config are checked as for any method."""
        from pickpoint.pipeline.config import PerceptionConfig

        if tuple(self.config.pickable_names) == PerceptionConfig().pickable_names:
            return (self.cluster_class_id,)
        return Method.pickable_ids.func(self)  # type: ignore[attr-defined]

    def check_model(self, model: Any, model_name: str) -> None:
        """Also take the operating point a trained model carries (its YAML's
        ``method_options``) under ``PerceptionConfig.method_options``."""
        super().check_model(model, model_name)
        self.options = self.carried_options(model, model_name, SCMOptions) or self.options

    # ---- the branch segmenter -----------------------------------------------------------------
    def branch_model_path(self) -> Path | None:
        """The segmenter checkpoint to load: option ``branch_model``, else the packaged one
        when installed; ``None`` = run without segmentation."""
        opt = self.options.branch_model
        if opt == "off":
            return None
        if opt is not None:
            return Path(opt)
        packaged = Path(str(resources.files("pickpoint") / "weights" / BRANCH_WEIGHTS))
        return packaged if packaged.is_file() else None

    @property
    def segmenter(self) -> Any:
        """The branch segmenter, loaded on first use (``None``: none configured)."""
        if not self._segmenter_loaded:
            self._segmenter_loaded = True
            path = self.branch_model_path()
            if path is not None:
                from pickpoint.models.segmentation import load_segmenter

                self._segmenter = load_segmenter(str(path), device=self.config.device)
        return self._segmenter

    @segmenter.setter
    def segmenter(self, value: Any) -> None:
        self._segmenter, self._segmenter_loaded = value, True

    def branch_mask(self, color: np.ndarray | None) -> np.ndarray | None:
        """(H, W) bool branch pixels of an RGB image; ``None`` without segmenter or image."""
        seg = self.segmenter
        if seg is None or color is None:
            if not self._warned:
                self._warned = True
                why = ("no branch model (option branch_model; the packaged "
                       f"{BRANCH_WEIGHTS} is not installed)" if seg is None
                       else "no colour image reached the method")  # fmt: skip
                warnings.warn(f"scm: {why}: clusters are reported without a cut point "
                              "(x_pick_rule 3 = no_segmentation)", NoBranchModelWarning,
                              stacklevel=3)  # fmt: skip
            return None
        mask = np.asarray(seg.predict(np.ascontiguousarray(color)))
        if mask.shape != color.shape[:2]:
            raise ShapeError(f"branch segmenter returned a {mask.shape} mask for a "
                             f"{color.shape[:2]} image")  # fmt: skip
        return mask == self.branch_class(seg)

    def branch_class(self, seg: Any) -> int:
        """Option ``branch_class``, else the index of ``branch`` in ``seg.names`` (a list or a
        mapping), else 1."""
        if self.options.branch_class is not None:
            return self.options.branch_class
        names = getattr(seg, "names", None)
        items = names.items() if isinstance(names, dict) else enumerate(names or ())
        return next((int(k) for k, v in items if v == "branch"), 1)

    # ---- network and post-processing ----------------------------------------------------------
    def predict(self, model: Any, x: np.ndarray, imgsz: int, frame: FrameInputs | None = None):
        """The detector at the method's operating point, and the branch mask of the frame's
        colour (for ``rgb`` input built from an array, the network input B, G, R reversed)."""
        cfg = self.config
        conf = cfg.conf if self.options.min_conf is None else self.options.min_conf
        res = model.predict(x, imgsz=imgsz, conf=conf, iou=cfg.iou, device=cfg.device,
                            verbose=False)[0]  # fmt: skip
        color = None if frame is None else frame.color
        if color is None and x.ndim == 3 and x.shape[2] == 3:
            color = np.ascontiguousarray(x[..., ::-1])
        return SCMPrediction(res, self.branch_mask(color))

    def postprocess(self, pred: Any, frame: FrameInputs | None = None) -> MethodOutput:
        """Steps 1-6 of the module docstring. ``pred`` is an :class:`SCMPrediction` or a bare
        Ultralytics ``Results`` (then the frame's colour is segmented here)."""
        if isinstance(pred, SCMPrediction):
            res, mask = pred.results, pred.branch_mask
        else:
            res, mask = pred, self.branch_mask(None if frame is None else frame.color)
        boxes = res.boxes
        n_all = 0 if boxes is None else len(boxes)
        if n_all == 0:
            out = MethodOutput.empty(len(POINT_NAMES))
            out.counts = {"fruits": 0, "clusters": 0}
            return out
        cls = boxes.cls.cpu().numpy().astype(np.int64)
        keep = np.isin(cls, self.fruit_ids)
        xyxy = boxes.xyxy.cpu().numpy().astype(np.float64)[keep]
        conf = boxes.conf.cpu().numpy().astype(np.float64)[keep]
        cls = cls[keep]
        width = mask.shape[1] if mask is not None else int(res.orig_shape[1])
        return self._targets(xyxy, conf, cls, mask, frame, width)

    def _fruit_xyz(
        self, centres: np.ndarray, frame: FrameInputs | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(F,) depth (m, NaN none) at the fruit centres by the shared stage's rule, and (F, 3)
        their camera-frame points (NaN without depth or rig)."""
        from pickpoint.pipeline.spatial import point_depth_m
        from pickpoint.rgbd.geometry import back_project

        f = len(centres)
        z, xyz = np.full(f, np.nan), np.full((f, 3), np.nan)
        if frame is None or frame.depth_mm is None:
            return z, xyz
        z = np.array([point_depth_m(frame.depth_mm, c, self.config) for c in centres])
        ok = np.isfinite(z)
        if frame.rig is not None and ok.any():
            xyz[ok] = back_project(centres[ok] - 0.5, z[ok], frame.rig.color)
        return z, xyz

    def _targets(self, xyxy, conf, cls, mask, frame, width) -> MethodOutput:  # fmt: skip
        o, cfg = self.options, self.config
        f = len(xyxy)
        centres = np.stack([(xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2], 1)
        z, xyz = self._fruit_xyz(centres, frame)
        z_mm = z * 1000.0
        grouped = ~(np.isfinite(z_mm) & ((z_mm < cfg.near_mm) | (z_mm > cfg.far_mm)))
        bw_px = o.bandwidth_px
        if bw_px is not None and o.bandwidth_ref_width_px is not None:
            bw_px = bw_px * width / o.bandwidth_ref_width_px
        g = group_fruits(centres[grouped], xyz[grouped] if o.space == "3d" else None,
                         o.grouping, bw_px, o.bandwidth_m, o.k, o.init)  # fmt: skip
        labels = np.full(f, -1, np.int64)
        labels[grouped] = g.labels
        rects = cluster_rects(xyxy[grouped], g.labels)
        c = len(rects)
        members = [np.flatnonzero(labels == j) for j in range(c)]
        cut = np.full((c, 2), np.nan)
        rule = np.full(c, PICK_RULES.index("no_segmentation"), np.int64)
        cut_z = np.full(c, np.nan)
        source = np.zeros(c, np.int64)  # 0: the branch's depth, 1: the cluster's fruits'
        for j in range(c):
            if mask is None:
                continue
            if o.scan == "paper":
                p = picking_point(mask, rects[j], o.max_gap_px)
            else:
                ref = o.bandwidth_ref_width_px
                scale = 1.0 if ref is None else width / ref
                p = tracked_picking_point(mask, rects[j], o.max_width_px * scale,
                                          4 if o.max_gap_px is None else o.max_gap_px)  # fmt: skip
            rule[j] = PICK_RULES.index(p.rule)
            if p.xy is not None:
                cut[j] = p.xy
                if frame is not None and frame.depth_mm is not None:
                    cut_z[j] = cut_depth_m(frame.depth_mm, mask, p.xy, o.cut_depth_radius_px)
                    fz = z[members[j]]
                    fz = np.median(fz[np.isfinite(fz)]) if np.isfinite(fz).any() else np.nan
                    if np.isfinite(fz) and not abs(cut_z[j] - fz) <= o.cut_depth_max_offset_m:
                        cut_z[j] = fz  # no branch reading near the fruit's depth: theirs
                        source[j] = 1
        has_cut = np.isfinite(cut[:, 0])
        c_conf = np.array([conf[m].mean() for m in members]) if c else np.zeros(0)
        n_fruits = np.array([len(m) for m in members], np.int64)
        n = f + c
        pts = np.full((n, 2, 2), np.nan)
        pconf = np.full((n, 2), np.nan)
        pdepth = np.full((n, 2), np.nan)
        pts[:f, 1], pconf[:f, 1] = centres, conf
        pts[f:, 0], pconf[f:, 0] = cut, np.where(has_cut, c_conf, np.nan)
        pdepth[f:, 0] = cut_z
        attrs = {
            "cluster_id": np.concatenate([labels, np.full(c, -1, np.int64)]),
            "x_cluster": np.concatenate([np.full(f, -1, np.int64), np.arange(c)]),
            "x_cut_depth_source": np.concatenate([np.full(f, -1, np.int64), source]),
            "x_fruits": np.concatenate([np.ones(f, np.int64), n_fruits]),
            "x_pick_rule": np.concatenate([np.full(f, -1, np.int64), rule]),
            "x_priority": np.concatenate(
                [np.full(f, -1, np.int64), harvest_priority(n_fruits, cut_z, cut[:, 1], has_cut)]
            ),
        }
        clusters = []
        for j, m in enumerate(members):
            entry: dict[str, Any] = {"id": j, "members": m.tolist()}
            pts3 = xyz[m][np.isfinite(xyz[m]).all(axis=1)]
            if len(pts3):
                entry["xyz_camera"] = pts3.mean(axis=0).tolist()  # mean of its fruit centres
            clusters.append(entry)
        return MethodOutput(
            np.concatenate([cls, np.full(c, self.cluster_class_id, np.int64)]),
            np.concatenate([conf, c_conf]),
            np.concatenate([xyxy, rects]),
            pts, pconf, attrs, {"fruits": f, "clusters": c}, clusters, pdepth,
            np.concatenate([np.zeros(f, bool), has_cut]),
        )  # fmt: skip

    def final_counts(self, kept: MethodOutput) -> dict[str, int]:
        """Fruits and clusters among the targets the shared 3D stage kept."""
        return {"fruits": int(np.isin(kept.class_id, self.fruit_ids).sum()),
                "clusters": int((kept.class_id == self.cluster_class_id).sum())}  # fmt: skip

    def harvest_order(
        self, kept: MethodOutput, candidates: np.ndarray, xyz_camera: np.ndarray
    ) -> np.ndarray | None:
        """The cluster priority (step 6) as a harvest order over the kept targets: (K,) int64,
        0..k-1 on ``candidates`` (bool, the actionable pickable targets with a 3D cut), -1
        elsewhere; the cut's depth is ``xyz_camera[:, 2]`` (K, 3) of the primary point.
        ``None`` with option ``priority="framework"`` (``PerceptionConfig.ordering`` decides)."""
        if self.options.priority == "framework":
            return None
        fruits = np.asarray(kept.attributes.get("x_fruits", np.ones(len(kept.class_id))))
        return harvest_priority(fruits, np.asarray(xyz_camera)[:, 2], kept.points_xy[:, 0, 1],
                                np.asarray(candidates, bool))  # fmt: skip
