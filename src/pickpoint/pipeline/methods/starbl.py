"""StarBL-YOLO's post-processing (seed 000): pickable split and the cutting point of a bunch.

Seed 000 §2.1.3 labels two classes, pickable and non-pickable cherry-tomato bunches, and one
keypoint, the picking (cutting) point on the peduncle, only for pickable bunches; §2.2 predicts
it with a YOLOv8-pose head. So a target's point ``cut`` is the pose keypoint 0 of a detection of
a pickable class whose keypoint confidence reaches ``PerceptionConfig.keypoint_conf``; a
non-pickable bunch has no point (NaN) and is reported for obstacle awareness only. Its depth
(for the working-distance filter) is then the box's robust depth, taken by the shared 3D stage.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.pipeline.methods.base import Method, MethodOutput, register_method

__all__ = ["StarBL"]


@register_method
class StarBL(Method):
    """Seed 000 §2.1.3 / §2.2: one cutting point per pickable bunch (pose keypoint 0)."""

    name = "starbl"
    point_names = ("cut",)
    primary_point = "cut"
    task = "pose"
    cites = "seed 000 §2.1.3, §2.2"

    def check_model(self, model: Any, model_name: str) -> None:
        super().check_model(model, model_name)
        kpt = getattr(getattr(model, "model", model), "kpt_shape", None)
        if kpt is not None and int(kpt[0]) < 1:
            raise ConfigError(f"method 'starbl' needs a keypoint head; {model_name} has {kpt}")

    def postprocess(self, pred: Any) -> MethodOutput:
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
