"""Ultralytics model subclasses whose criterion follows the config's loss choice.

``PickpointPoseModel`` / ``PickpointDetectionModel`` are the stock ``PoseModel`` /
``DetectionModel`` (same layers, same checkpoints) except ``init_criterion``, which reads the model
YAML keys ``kpt_loss`` and ``box_loss`` (see :mod:`pickpoint.models.losses`).
"""

from __future__ import annotations

from ultralytics.nn.tasks import DetectionModel, PoseModel

from pickpoint.errors import ConfigError
from pickpoint.models.losses import PickpointDetectionLoss, PickpointPoseLoss, check_loss_names

__all__ = ["MODEL_CLASSES", "PickpointDetectionModel", "PickpointPoseModel", "loss_choice"]


def loss_choice(cfg: dict) -> tuple[str, str]:
    """``(kpt_loss, box_loss)`` named by a model YAML dict (defaults ``oks``, ``ciou``)."""
    return check_loss_names(cfg.get("kpt_loss", "oks"), cfg.get("box_loss", "ciou"))


def _require_v8_head(model: DetectionModel, what: str) -> None:
    head = model.model[-1]
    if getattr(head, "one2one_cv2", None) is not None or type(head).__name__ not in (
        "Detect",
        "Pose",
    ):
        raise ConfigError(
            f"{what} needs a YOLOv8-style Detect/Pose head (no end-to-end branch); this model has "
            f"{type(head).__name__}"
        )


class PickpointPoseModel(PoseModel):
    """PoseModel with the keypoint loss of seed 000 §2.2.4 available (``kpt_loss: l1``)."""

    def init_criterion(self):
        kpt, box = loss_choice(self.yaml)
        if (kpt, box) == ("oks", "ciou"):
            return super().init_criterion()
        _require_v8_head(self, f"kpt_loss={kpt!r}, box_loss={box!r}")
        return PickpointPoseLoss(self, kpt_loss=kpt, box_loss=box)


class PickpointDetectionModel(DetectionModel):
    """DetectionModel with the MPDIoU box loss of seed 003 available (``box_loss: mpdiou``)."""

    def init_criterion(self):
        _, box = loss_choice(self.yaml)
        if box == "ciou":
            return super().init_criterion()
        _require_v8_head(self, f"box_loss={box!r}")
        return PickpointDetectionLoss(self, box_loss=box)


MODEL_CLASSES = (PickpointPoseModel, PickpointDetectionModel)
