"""StarBL-YOLO's post-processing (seed 000): pickable split and the cutting point of a bunch.

Seed 000 §2.1.3 labels two classes, pickable and non-pickable cherry-tomato bunches, and one
keypoint, the picking (cutting) point on the peduncle, only for pickable bunches; §2.2 predicts
it with a YOLOv8-pose head. So a target's point ``cut`` is the pose keypoint 0 of a detection of
a pickable class whose keypoint confidence reaches ``PerceptionConfig.keypoint_conf``; a
non-pickable bunch has no point (NaN) and is reported for obstacle awareness only. Its depth
(for the working-distance filter) is then the box's robust depth, taken by the shared 3D stage.

Beyond the paper, a checkpoint may carry a *second look* (:mod:`pickpoint.models.second_look`,
docs/decisions.md "Second look"): the detector then runs with the low score gate
``candidate_conf``, a small network re-reads each candidate at full resolution around its
picking point and predicts its class and a point offset, and its ``decision`` (points only,
classify, or merge one bunch's class boxes; docs/second-look.md) makes the targets; the final
threshold is the second look's ``min_score`` (chosen with it, stored in the checkpoint; option
``min_score`` overrides it), not ``PerceptionConfig.conf``; :meth:`StarBL.operating_point` says
which applies. ``method_options: {second_look: false}`` runs the detector alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.pipeline.methods.base import Method, MethodOutput, register_method

__all__ = ["StarBL", "StarBLOptions"]


@dataclass(frozen=True)
class StarBLOptions:
    """Settings of the seed 000 method (``PerceptionConfig.method_options``).

    Attributes:
        second_look: use the checkpoint's second look when it has one.
        candidate_conf: detector score gate of the candidates the second look reads.
        min_score: final threshold on the second look's score; ``None`` = the one stored with
            it (chosen on a calibration split, docs/model-card.md).
        nms_iou: IoU of the class-agnostic NMS (``classify``) or of a bunch's group
            (``merge``) after the second look.
        refine_point: move the picking point by the second look's offset.
        decision: ``"points"`` (the detector's class and score stand, points move),
            ``"classify"`` (the second look's class and score) or ``"merge"`` (one target per
            bunch: summed class scores, the second look's class); ``None`` = as stored with it
            (:func:`pickpoint.models.second_look.decide`).
        tta: how the detector reads a frame for the second look: ``"none"`` (the frame) or
            ``"flip"`` (the frame and its mirror in one batch, fused per bunch:
            :mod:`pickpoint.models.flip_views`); ``None`` = as stored with it (the way its
            threshold was chosen).
    """

    second_look: bool = True
    candidate_conf: float = 0.05
    min_score: float | None = None
    nms_iou: float = 0.6
    refine_point: bool = True
    decision: str | None = None
    tta: str | None = None

    def __post_init__(self) -> None:
        from pickpoint.models.second_look import DECISIONS, TTA_MODES

        if self.decision is not None and self.decision not in DECISIONS:
            raise ConfigError(f"starbl method option decision: expected one of "
                              f"{', '.join(DECISIONS)} or null, got {self.decision!r}")  # fmt: skip
        if self.tta is not None and self.tta not in TTA_MODES:
            raise ConfigError(f"starbl method option tta: expected one of "
                              f"{', '.join(TTA_MODES)} or null, got {self.tta!r}")  # fmt: skip
        for name in ("second_look", "refine_point"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"starbl method option {name}: expected true or false, got "
                                  f"{getattr(self, name)!r}")  # fmt: skip
        for name in ("candidate_conf", "nms_iou", "min_score"):
            v = getattr(self, name)
            if name == "min_score" and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= v <= 1:
                raise ConfigError(f"starbl method option {name}: expected 0..1, got {v!r}")


@dataclass
class _Looked:
    """What :meth:`StarBL.predict` hands to :meth:`StarBL.postprocess` with a second look:
    the detector's results and the full-resolution network input they came from."""

    results: Any
    image: np.ndarray
    mirror_results: Any = None


@register_method
class StarBL(Method):
    """Seed 000 §2.1.3 / §2.2: one cutting point per pickable bunch (pose keypoint 0)."""

    name = "starbl"
    point_names = ("cut",)
    primary_point = "cut"
    task = "pose"
    cites = "seed 000 §2.1.3, §2.2"
    options_cls = StarBLOptions
    threshold_option = "min_score"

    def __init__(self, config: Any, names: dict[int, str]) -> None:
        super().__init__(config, names)
        #: the checkpoint's :class:`~pickpoint.models.second_look_runtime.SecondLook` in use
        #: (None: the detector alone); ``_loaded_look``: the one loaded, used or not
        self.second_look = None
        self._loaded_look = None
        self._look_ids: tuple[int, int] = (0, 1)  # (pickable, non-pickable), set with it

    def check_model(self, model: Any, model_name: str) -> None:
        """Refuse a model without a keypoint head; load the checkpoint's second look (on the
        pipeline's backend) when it has one and ``second_look`` is on."""
        super().check_model(model, model_name)
        kpt = getattr(getattr(model, "model", model), "kpt_shape", None)
        if kpt is not None and int(kpt[0]) < 1:
            raise ConfigError(f"method 'starbl' needs a keypoint head; {model_name} has {kpt}")
        if not self.options.second_look:
            return
        from pickpoint.models.second_look import read_state

        state = read_state(getattr(model, "ckpt", None), model_name)
        if state is None:
            return
        if len(self.pickable_ids) != 1 or len(self.names) != 2:
            raise ConfigError("the second look decides between one pickable and one "
                              f"non-pickable class; the model has {self.names}")  # fmt: skip
        from pickpoint.models.second_look_runtime import SecondLook
        from pickpoint.pipeline.backends import backend_of

        pick_id = self.pickable_ids[0]
        self._look_ids = (pick_id, next(k for k in self.names if k != pick_id))
        self.second_look = SecondLook(state, backend_of(model), model_name, pick_id)
        self._loaded_look = self.second_look

    def reconfigure(self, config: Any) -> None:
        """:meth:`Method.reconfigure`; option ``second_look`` switches the loaded second look
        on or off (one not loaded by :meth:`check_model`, because the option was off then,
        stays off)."""
        super().reconfigure(config)
        self.second_look = self._loaded_look if self.options.second_look else None

    def _operating_point(self, config: Any, options: StarBLOptions) -> tuple[float, str]:
        """With a second look: option ``min_score`` (``"method_options"``), else the one stored
        with it, chosen on a calibration split (``"model"``, docs/second-look.md); without:
        the detector's ``PerceptionConfig.conf`` (seed 000 §2.2), whatever ``min_score`` says."""
        if options is self.options:
            look = self.second_look
        else:
            look = self._loaded_look if options.second_look else None
        if look is None:
            return float(config.conf), "conf"
        if options.min_score is not None:
            return float(options.min_score), "method_options"
        return float(look.min_score), "model"

    @property
    def batches(self) -> bool:
        """Frames run in batches, with or without a second look: the network call is batched,
        the second look then reads each frame's candidates in :meth:`postprocess`."""
        return True

    def _detector_kwargs(self) -> dict[str, Any]:
        cfg = self.config
        conf = cfg.conf if self.second_look is None else self.options.candidate_conf
        return {"conf": conf, "iou": cfg.iou, "device": cfg.device, "verbose": False}

    @property
    def tta(self) -> str:
        """How the detector reads a frame: ``"flip"`` (the frame and its mirror, fused) or
        ``"none"``; option ``tta``, else as stored with the second look; ``"none"`` without
        one (the detector alone reads the frame once)."""
        if self.second_look is None:
            return "none"
        return self.second_look.tta if self.options.tta is None else self.options.tta

    def predict(self, model: Any, x: np.ndarray, imgsz: int) -> Any:
        return self.predict_batch(model, [x], imgsz)[0]

    def predict_batch(self, model: Any, xs: list[np.ndarray], imgsz: int) -> list[Any]:
        """One network call for the frames (with ``tta`` ``"flip"``: the frames and their
        mirrors, 2N inputs)."""
        from pickpoint.models.flip_views import mirrored

        flip = self.tta == "flip"
        views = [*xs, *(mirrored(x) for x in xs)] if flip else xs
        res = list(model.predict(views if len(views) > 1 else views[0], imgsz=imgsz,
                                 **self._detector_kwargs()))  # fmt: skip
        if self.second_look is None:
            return res
        n = len(xs)
        mirrors = res[n:] if flip else [None] * n
        return [_Looked(r, x, m) for r, x, m in zip(res[:n], xs, mirrors, strict=True)]

    def postprocess(self, pred: Any) -> MethodOutput:
        if isinstance(pred, _Looked):
            return self._second_look(pred)
        boxes = pred.boxes
        n = 0 if boxes is None else len(boxes)
        if n == 0:
            return MethodOutput.empty(1)
        xyxy = boxes.xyxy.cpu().numpy().astype(np.float32)
        cls = boxes.cls.cpu().numpy().astype(np.int64)
        conf = boxes.conf.cpu().numpy().astype(np.float32)
        pick = np.isin(cls, self.pickable_ids)
        xy = np.full((n, 1, 2), np.nan, np.float32)
        pconf = np.full((n, 1), np.nan, np.float32)
        kps = getattr(pred, "keypoints", None)
        if kps is not None and kps.xy is not None and kps.xy.shape[1] > 0:
            kxy = kps.xy[:, 0].cpu().numpy()
            kc = kps.conf[:, 0].cpu().numpy() if kps.conf is not None else np.ones(n)
            has = pick & (kc >= self.config.keypoint_conf)
            xy[has, 0] = kxy[has]
            pconf[has, 0] = kc[has]
        return MethodOutput(cls, conf, xyxy, xy, pconf)

    def _second_look(self, pred: _Looked) -> MethodOutput:
        from pickpoint.models.second_look import candidates_from_results, decide

        look, o = self.second_look, self.options
        if pred.mirror_results is None:
            cand = candidates_from_results(pred.results)
        else:
            from pickpoint.models.flip_views import two_view_candidates

            cand = two_view_candidates(pred.results, pred.mirror_results, pred.image.shape[1])
        if len(cand) == 0:
            return MethodOutput.empty(1)
        pick_id, other = self._look_ids
        keep, cls, score, pts = decide(
            cand, look(pred.image, cand), look.min_score if o.min_score is None else o.min_score,
            o.nms_iou, o.refine_point, look.decision if o.decision is None else o.decision,
            pick_id, other,
        )  # fmt: skip
        n = len(keep)
        xy = np.full((n, 1, 2), np.nan, np.float32)
        pconf = np.full((n, 1), np.nan, np.float32)
        kc = cand.point_conf[keep]
        has = (cls == pick_id) & (kc >= self.config.keypoint_conf)
        xy[has, 0] = pts[has]
        pconf[has, 0] = kc[has]
        return MethodOutput(cls, score, cand.xyxy[keep], xy, pconf)
