"""YOLO-TMPPD's method (seed 001 §2.2, §3.5, Figs. 1, 13): tomatoes, ripeness, cut and grasp points.

The model (``yolo-tmppd``) is a 4-keypoint pose network over the four classes of seed 001 §2.2:
``tomato_stem`` (0, the combined box of a pickable tomato and its pedicel; keypoints p1..p4),
``stem`` (1, the pedicel; p1), ``tomato`` (2, a pickable fruit, stages firm and ripe; p2..p4)
and ``immature`` (3, green and turning; no keypoints). Keypoints: p1 pedicel (cut point), p2
calyx-fruit union (top of the fruit), p3 fruit centre, p4 bottom. Post-processing:

1. **Targets** are the ``tomato`` and ``immature`` detections, in the network's order; where a
   ``tomato`` and an ``immature`` box of one fruit overlap (IoU >= ``ripeness_iou``; NMS runs
   per class, so both survive it) only the more confident one is kept, so that a fruit between
   two stages is counted once (:func:`ripeness_duplicates`). The
   ``tomato_stem`` and ``stem`` detections are consumed: they lend keypoints to the tomatoes
   and are not reported (a combined or stem box that no tomato claims is dropped).
2. **Matching** (one-to-one, Hungarian, :func:`match_tomatoes`): each tomato to the combined box
   that contains it best (containment ``|T n C| / |T|`` >= ``contain_min``); each stem to the
   combined box that contains it best (``|S n C| / |S|``), so a tomato gets its combined box's
   stem. A tomato still without a stem takes the nearest free stem box within ``stem_gap``
   tomato heights of its top (its own p2, else its box's top centre).
3. **Points** (a keypoint counts when its confidence >= ``PerceptionConfig.keypoint_conf``):
   p2, p3, p4 each from the tomato's own keypoints, else from its combined box's; p1 (``cut``)
   from the combined box, else from the stem box. ``calyx`` and ``bottom`` are clipped into the
   tomato's box (seed 001 §2.2 keeps keypoints inside their box); ``k5``, ``k6``, ``grasp_1..3``
   are seed 001 Fig. 13's bisector construction
   (:mod:`pickpoint.pipeline.methods.grasp_points`, option ``inset``). Immature tomatoes get
   no points (NaN): §3.5 only counts them.
4. **Primary point** ``centre``: it is present for every detected pickable tomato, while the
   pedicel (``cut``) is often hidden by leaves. It drives the working-distance filter,
   duplicates and the shared harvest order (:mod:`pickpoint.pipeline.ordering`); every named
   point is back-projected by the shared 3D stage (depth measured at the point: the fruit's
   front surface, which is where fingertips land).
5. **End effector** (seed 001 §1, Fig. 1b): :data:`EFFECTOR_POINTS` names the points each of the
   four types uses; option ``effector`` (default ``grasp_and_cut``, the type the paper works
   for) chooses one. A pickable tomato is *actionable* (gets a place in the harvest order) only
   when all its effector's points are present; attribute ``x_effector_ready`` (0/1) says so.
6. **Yield** (§3.5): ``counts = {"immature": n3, "pickable": n2}`` per frame, the targets the
   shared 3D stage keeps (inside the working distance: the row in front of the robot, not the
   fruit seen through it; :meth:`TMPPD.final_counts`); ``pickpoint detect`` sums them
   (:mod:`pickpoint.pipeline.tally`).

Attributes: ``ripeness`` (0 immature, 1 pickable; names :data:`RIPENESS_NAMES`),
``diameter_m`` (:func:`pickpoint.rgbd.fruit.fruit_geometry` on the tomato's box and the depth,
estimator ``geometry``; NaN without depth or rig), ``x_combined_conf`` / ``x_stem_conf`` (the
confidence of the matched combined / stem box, NaN none) and ``x_effector_ready``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.pipeline.methods.base import (
    FrameInputs,
    Method,
    MethodOutput,
    options_from_mapping,
    register_method,
)
from pickpoint.pipeline.methods.grasp_points import DEFAULT_INSET, clip_to_box, grasp_points_batch
from pickpoint.pipeline.methods.tmppd_matching import (
    containment,
    match_tomatoes,
    ripeness_duplicates,
)
from pickpoint.rgbd.fruit import FRUIT_METHODS, fruit_geometry

__all__ = [
    "CLASS_NAMES",
    "EFFECTOR_POINTS",
    "POINT_NAMES",
    "RIPENESS_NAMES",
    "TMPPD",
    "TMPPDOptions",
    "WORKING_DISTANCE_MM",
    "containment",
    "ripeness_duplicates",
    "match_tomatoes",
]

#: Seed 001 §2.2 classes, in label-id order (the data format of the tomato task).
CLASS_NAMES = ("tomato_stem", "stem", "tomato", "immature")
#: The named points of a target; keypoints p1..p4 first, then the Fig. 13 construction.
POINT_NAMES = ("cut", "calyx", "centre", "bottom", "k5", "k6", "grasp_1", "grasp_2", "grasp_3")
#: Seed 001 §2.1's camera distance, 200-1000 mm (mm): use it as ``PerceptionConfig(near_mm=...,
#: far_mm=...)``; the pipeline's default working distance is seed 002's 300-1000 mm.
WORKING_DISTANCE_MM = (200.0, 1000.0)
#: ``ripeness`` values: 0 immature (green, turning), 1 pickable (firm, ripe), seed 001 §2.2.
RIPENESS_NAMES = ("immature", "pickable")
#: The four end-effector types of seed 001 §1 / Fig. 1b and the named points each acts on.
EFFECTOR_POINTS: dict[str, tuple[str, ...]] = {
    # grasps the fruit directly and pulls it off: two jaws on the flanks
    "direct_grasp": ("centre", "k5", "k6"),
    # three fingers close on the fruit as a hand does: bottom and the two lower points
    "three_finger": ("grasp_1", "grasp_2", "grasp_3"),
    # a suction cup holds the fruit, scissors cut the pedicel
    "suction_scissors": ("centre", "cut"),
    # grasps bottom and two sides, then cuts the stem (§3.5: keypoints 4, 7, 8 and 1)
    "grasp_and_cut": ("grasp_1", "grasp_2", "grasp_3", "cut"),
}


@dataclass(frozen=True)
class TMPPDOptions:
    """Settings of the seed 001 method (``PerceptionConfig.method_options``).

    Attributes:
        inset: fraction of the box- and radius-bounded length where k5..k8 and the bottom grasp
            point are placed (:mod:`.grasp_points`; the paper gives none, 0.85 is ours).
        contain_min: least containment (intersection / area of the inner box) for a tomato or a
            stem to belong to a combined box.
        stem_gap: a tomato without a combined box takes a stem box within this many tomato
            heights of its top.
        effector: a key of :data:`EFFECTOR_POINTS`.
        ripeness_iou: a ``tomato`` and an ``immature`` detection overlapping at least this much
            are one fruit; the less confident is dropped (1.0 keeps both).
        min_conf: the detection confidence threshold of this model, its operating point
            (``scripts/tmppd_operating_point.py`` stores it in the shipped weights' YAML as
            ``method_options``); ``None`` uses ``PerceptionConfig.conf``.
        geometry: diameter estimator of :func:`pickpoint.rgbd.fruit.fruit_geometry`. ``cone``:
            exact anywhere in the image from the box and the central depths; the ``sphere`` fit
            selects pixels in a 15 mm band sized for cherry tomatoes, too thin for a tomato of
            30-40 mm radius.
    """

    inset: float = DEFAULT_INSET
    contain_min: float = 0.7
    stem_gap: float = 0.25
    effector: str = "grasp_and_cut"
    geometry: str = "cone"
    ripeness_iou: float = 0.7
    min_conf: float | None = None

    def __post_init__(self) -> None:
        for name, allowed in (("effector", tuple(EFFECTOR_POINTS)), ("geometry", FRUIT_METHODS)):
            if getattr(self, name) not in allowed:
                raise ConfigError(
                    f"tmppd method option {name}: expected one of {', '.join(allowed)}, "
                    f"got {getattr(self, name)!r}"
                )
        for name, lo, hi, open_lo in (
            ("inset", 0.0, 1.0, True),
            ("contain_min", 0.0, 1.0, True),
            ("stem_gap", 0.0, 10.0, False),
            ("ripeness_iou", 0.0, 1.0, True),
            *((("min_conf", 0.0, 1.0, True),) if self.min_conf is not None else ()),
        ):
            v = getattr(self, name)
            bad = isinstance(v, bool) or not isinstance(v, int | float)
            if bad or not (lo < v <= hi if open_lo else lo <= v <= hi):
                span = f"({lo}, {hi}]" if open_lo else f"[{lo}, {hi}]"
                raise ConfigError(f"tmppd method option {name}: expected {span}, got {v!r}")

    @classmethod
    def from_mapping(cls, data: dict[str, Any] | None) -> TMPPDOptions:
        """From ``PerceptionConfig.method_options``; unknown keys name the known ones."""
        return options_from_mapping(cls, data, "tmppd")


@register_method
class TMPPD(Method):
    """Seed 001 §2.2, §3.5: ripeness classes, cut point p1, bisector grasp points, yield."""

    name = "tmppd"
    point_names = POINT_NAMES
    primary_point = "centre"
    task = "pose"
    cites = "seed 001 §2.2, §3.5, Figs. 1, 13"
    needs_frame: ClassVar[bool] = True
    options_cls = TMPPDOptions
    threshold_option = "min_conf"  # the detector's score gate; None: PerceptionConfig.conf

    @functools.cached_property
    def class_ids(self) -> dict[str, int]:
        """Class name -> id of the four seed 001 classes, from the model's names."""
        by_name = {v: k for k, v in self.names.items()}
        missing = [n for n in CLASS_NAMES if n not in by_name]
        if missing:
            raise ConfigError(
                f"method 'tmppd' ({self.cites}) needs the classes {', '.join(CLASS_NAMES)}; the "
                f"model has {sorted(self.names.values())} (missing {', '.join(missing)}): train "
                "it on a `pickpoint synth --task tomato` dataset, or set model.names"
            )
        return {n: by_name[n] for n in CLASS_NAMES}

    @functools.cached_property
    def pickable_ids(self) -> tuple[int, ...]:
        """With the default ``pickable_names`` (the bunch task's ``pickable``), the ``tomato``
        class; names given in the config are checked as for any method."""
        from pickpoint.pipeline.config import PerceptionConfig

        if tuple(self.config.pickable_names) == PerceptionConfig().pickable_names:
            return (self.class_ids["tomato"],)
        return Method.pickable_ids.func(self)  # type: ignore[attr-defined]

    def check_model(self, model: Any, model_name: str) -> None:
        super().check_model(model, model_name)
        kpt = getattr(getattr(model, "model", model), "kpt_shape", None)
        if kpt is not None and int(kpt[0]) != 4:
            raise ConfigError(
                f"method 'tmppd' ({self.cites}) needs a pose model with 4 keypoints (pedicel, "
                f"calyx, centre, bottom); {model_name} has kpt_shape {list(kpt)}"
            )
        _ = self.class_ids  # refuse wrong class names before the first frame
        # a trained model's operating point (min_conf) under the config's options
        self.options = self.carried_options(model, model_name, TMPPDOptions) or self.options

    def predict(self, model: Any, x: np.ndarray, imgsz: int, frame: FrameInputs | None = None):
        """The network as every pose method runs it, at the model's own operating point
        (option ``min_conf``) when it has one; the frame is used by :meth:`postprocess`."""
        cfg = self.config
        conf = cfg.conf if self.options.min_conf is None else self.options.min_conf
        return model.predict(
            x, imgsz=imgsz, conf=conf, iou=cfg.iou, device=cfg.device, verbose=False
        )[0]

    def _keypoints(self, pred: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(n, 4, 2) keypoints and (n, 4) confidences, NaN where below ``keypoint_conf``."""
        xy = np.full((n, 4, 2), np.nan)
        conf = np.full((n, 4), np.nan)
        kps = getattr(pred, "keypoints", None)
        if kps is None or kps.xy is None or kps.xy.shape[1] != 4:
            return xy, conf
        kxy = kps.xy.cpu().numpy().astype(np.float64)
        kc = kps.conf.cpu().numpy().astype(np.float64) if kps.conf is not None else np.ones((n, 4))
        ok = (kc >= self.config.keypoint_conf) & np.isfinite(kxy).all(-1)
        xy[ok], conf[ok] = kxy[ok], kc[ok]
        return xy, conf

    def postprocess(self, pred: Any, frame: FrameInputs | None = None) -> MethodOutput:
        ids = self.class_ids
        boxes = pred.boxes
        n_all = 0 if boxes is None else len(boxes)
        if n_all == 0:
            out = MethodOutput.empty(len(POINT_NAMES))
            out.counts = {"immature": 0, "pickable": 0}
            return out
        xyxy = boxes.xyxy.cpu().numpy().astype(np.float64)
        cls = boxes.cls.cpu().numpy().astype(np.int64)
        det_conf = boxes.conf.cpu().numpy().astype(np.float64)
        kxy, kconf = self._keypoints(pred, n_all)
        targets = np.flatnonzero(np.isin(cls, [ids["tomato"], ids["immature"]]))
        keep = ripeness_duplicates(
            xyxy[targets],
            det_conf[targets],
            cls[targets] == ids["tomato"],
            self.options.ripeness_iou,
        )
        targets = targets[keep]  # fmt: skip
        ripe = cls[targets] == ids["tomato"]
        n = targets.size
        xy = np.full((n, len(POINT_NAMES), 2), np.nan)
        pc = np.full((n, len(POINT_NAMES)), np.nan)
        comb_conf, stem_conf = np.full(n, np.nan), np.full(n, np.nan)
        t_rows = np.flatnonzero(ripe)  # target rows that are pickable tomatoes
        if t_rows.size:
            self._tomato_points(t_rows, targets[t_rows], cls, xyxy, det_conf, kxy, kconf, xy, pc,
                                comb_conf, stem_conf)  # fmt: skip
        k = {name: j for j, name in enumerate(POINT_NAMES)}
        need = [k[p] for p in EFFECTOR_POINTS[self.options.effector]]
        ready = ripe & np.isfinite(xy[:, need, 0]).all(axis=1)
        diameter = np.full(n, np.nan, np.float32)
        if n and frame is not None and frame.depth_mm is not None and frame.rig is not None:
            geo = fruit_geometry(frame.depth_mm, xyxy[targets], frame.rig.color,
                                 method=self.options.geometry)  # fmt: skip
            diameter = geo.diameter_m.astype(np.float32)
        attrs = {
            "ripeness": ripe.astype(np.int64),
            "diameter_m": diameter,
            "x_combined_conf": comb_conf,
            "x_stem_conf": stem_conf,
            "x_effector_ready": ready.astype(np.int64),
        }
        out = MethodOutput(cls[targets], det_conf[targets], xyxy[targets], xy, pc, attrs)
        out.counts = {"immature": int(n - ripe.sum()), "pickable": int(ripe.sum())}
        out.actionable = ready
        return out

    def final_counts(self, kept: MethodOutput) -> dict[str, int]:
        """Yield counts of the targets kept after the working-distance filter (step 6)."""
        ids = self.class_ids
        return {"immature": int((kept.class_id == ids["immature"]).sum()),
                "pickable": int((kept.class_id == ids["tomato"]).sum())}  # fmt: skip

    def _tomato_points(self, rows, det, cls, xyxy, det_conf, kxy, kconf, xy, pc, comb_conf,
                       stem_conf) -> None:  # fmt: skip
        """Steps 2-3 of the module docstring for the pickable tomatoes: detection indices
        ``det`` fill target rows ``rows`` of ``xy`` (N, P, 2), ``pc`` (N, P) and the matched
        boxes' confidences, in place."""
        ids, o = self.class_ids, self.options
        c_det = np.flatnonzero(cls == ids["tomato_stem"])
        s_det = np.flatnonzero(cls == ids["stem"])
        box = xyxy[det]
        own_top = kxy[det, 1]
        top = np.where(np.isfinite(own_top), own_top,
                       np.stack([(box[:, 0] + box[:, 2]) / 2, box[:, 1]], 1))  # fmt: skip
        comb, stem = match_tomatoes(box, xyxy[c_det], xyxy[s_det], top, o.contain_min, o.stem_gap)
        c_src, s_src = np.full(len(det), -1, np.int64), np.full(len(det), -1, np.int64)
        c_src[comb >= 0], s_src[stem >= 0] = c_det[comb[comb >= 0]], s_det[stem[stem >= 0]]
        comb_conf[rows[c_src >= 0]] = det_conf[c_src[c_src >= 0]]
        stem_conf[rows[s_src >= 0]] = det_conf[s_src[s_src >= 0]]

        def pick(first: np.ndarray, second: np.ndarray, kp: int) -> tuple[np.ndarray, np.ndarray]:
            """Keypoint ``kp`` of detections ``first``, else of ``second`` (-1: none)."""
            p, c = np.full((len(first), 2), np.nan), np.full(len(first), np.nan)
            for src in (second, first):  # the first source overwrites the fallback
                has = src >= 0
                has[has] = np.isfinite(kconf[src[has], kp])
                p[has], c[has] = kxy[src[has], kp], kconf[src[has], kp]
            return p, c

        cut, cut_c = pick(c_src, s_src, 0)
        calyx, calyx_c = pick(det, c_src, 1)
        centre, centre_c = pick(det, c_src, 2)
        bottom, bottom_c = pick(det, c_src, 3)
        calyx, bottom = clip_to_box(calyx, box), clip_to_box(bottom, box)
        grasp = grasp_points_batch(calyx, centre, bottom, box, o.inset)  # (T, 7, 2)
        derived_c = np.minimum(np.minimum(calyx_c, centre_c), bottom_c)
        cols = {"cut": (cut, cut_c), "calyx": (calyx, calyx_c), "centre": (centre, centre_c),
                "bottom": (bottom, bottom_c)}  # fmt: skip
        # GRASP_FIELDS order: k5, k6, k7, k8, grasp_1, grasp_2 (= k7), grasp_3 (= k8)
        for name, j in (("k5", 0), ("k6", 1), ("grasp_1", 4), ("grasp_2", 5), ("grasp_3", 6)):
            ok = np.isfinite(grasp[:, j, 0])
            cols[name] = (grasp[:, j], np.where(ok, derived_c, np.nan))
        for j, name in enumerate(POINT_NAMES):
            xy[rows, j], pc[rows, j] = cols[name]
