"""Loss options: the L1 keypoint loss of seed 000 §2.2.4 (Eq. 3) and the MPDIoU box loss (seed 003).

Seed 000 Eq. 3 is a plain mean absolute error in pixels. Two forms are offered
(docs/decisions.md, "L1 keypoint loss"): ``l1`` divides the error by ``sqrt(area)`` of the box
(scale-normalised, O(1) like the OKS loss it replaces; the default of the ablation tables) and
``l1-px`` is the literal Eq. 3, the MAE in input-image pixels.

Both plug into Ultralytics' own criteria by subclassing (``v8PoseLoss``, ``v8DetectionLoss``,
``BboxLoss``), never by patching. Which one a model uses is read from its YAML keys ``kpt_loss``
(``oks`` | ``l1``) and ``box_loss`` (``ciou`` | ``mpdiou``), which training arguments override
(:meth:`pickpoint.models.PickpointYOLO.train`).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from ultralytics.utils.loss import BboxLoss, v8DetectionLoss, v8PoseLoss
from ultralytics.utils.metrics import bbox_iou

from pickpoint.errors import ConfigError

__all__ = [
    "BOX_LOSSES",
    "KPT_LOSSES",
    "L1KeypointLoss",
    "L1PixelKeypointLoss",
    "MPDIoUBboxLoss",
    "PickpointDetectionLoss",
    "PickpointPoseLoss",
    "check_loss_names",
    "mpdiou",
]

#: Keypoint losses: Ultralytics' OKS loss, seed 000's L1 (MAE) loss scale-normalised, or literal.
KPT_LOSSES = ("oks", "l1", "l1-px")
#: Box IoU losses: Ultralytics' CIoU, or MPDIoU (seed 003).
BOX_LOSSES = ("ciou", "mpdiou")


def check_loss_names(kpt_loss: Any = "oks", box_loss: Any = "ciou") -> tuple[str, str]:
    """Return ``(kpt_loss, box_loss)`` lower-cased; :class:`ConfigError` names a bad value."""
    kpt = str(kpt_loss).lower() if kpt_loss is not None else "oks"
    box = str(box_loss).lower() if box_loss is not None else "ciou"
    if kpt not in KPT_LOSSES:
        raise ConfigError(
            f"kpt_loss={kpt_loss!r} is not a keypoint loss; expected one of {KPT_LOSSES}"
        )
    if box not in BOX_LOSSES:
        raise ConfigError(f"box_loss={box_loss!r} is not a box loss; expected one of {BOX_LOSSES}")
    return kpt, box


class L1KeypointLoss(nn.Module):
    """Mean absolute keypoint error, seed 000 §2.2.4 Eq. 3, normalised by object scale.

    ``MAE = sum_i |y_i - y_i^p| / n`` over the x and y coordinates of visible keypoints. The
    coordinates are divided by ``sqrt(area)`` of the matched box first (both in feature-grid
    units), so the loss does not grow with object size or stride and stays O(1), like the OKS loss
    it replaces; otherwise large bunches dominate and training diverges at Ultralytics' pose gain.

    Same call signature as ``ultralytics.utils.loss.KeypointLoss``.

    Args (forward):
        pred_kpts: ``(M, K, >=2)`` predicted keypoints. gt_kpts: ``(M, K, >=2)`` targets.
        kpt_mask: ``(M, K)`` visible keypoints. area: ``(M, 1)`` box areas.
    """

    def __init__(self, eps: float = 1e-9) -> None:
        super().__init__()
        self.eps = eps
        self.sigmas = None  # KeypointLoss API compatibility (unused by L1)

    def forward(
        self,
        pred_kpts: torch.Tensor,
        gt_kpts: torch.Tensor,
        kpt_mask: torch.Tensor,
        area: torch.Tensor,
    ) -> torch.Tensor:
        weight = self._weight(pred_kpts, area)  # (M, 1)
        err = (pred_kpts[..., :2] - gt_kpts[..., :2]).abs().sum(-1) * weight  # (M, K) |dx| + |dy|
        mask = kpt_mask.to(err.dtype)
        return (err * mask).sum() / (2 * mask.sum()).clamp_min(1.0)

    def _weight(self, pred_kpts: torch.Tensor, area: torch.Tensor) -> torch.Tensor:
        """(M, 1) factor applied to each object's errors: ``1 / sqrt(area)``."""
        return 1.0 / area.clamp_min(self.eps).sqrt()


class L1PixelKeypointLoss(L1KeypointLoss):
    """Seed 000 §2.2.4 Eq. 3 literally: ``MAE = sum_i |y_i - y_i^p| / n`` in pixels.

    The mean over the x and y coordinates of visible keypoints, in pixels of the network input.
    Ultralytics hands the keypoints over in each anchor's feature-grid units, so the errors are
    multiplied by that anchor's stride (``self.stride``, (M,), set by
    :meth:`PickpointPoseLoss.calculate_keypoints_loss` before each call). For the same errors
    it is :class:`L1KeypointLoss` times the box's ``sqrt(area)`` in pixels (about 120 for a
    100 x 150 px bunch), so at Ultralytics' pose gain it weighs far more against the box and
    class terms: that is the paper's loss as written, kept for the comparison
    (docs/decisions.md).

    Args (forward): as :class:`L1KeypointLoss`; ``area`` is unused.
    """

    def __init__(self) -> None:
        super().__init__()
        self.stride: torch.Tensor | None = None

    def _weight(self, pred_kpts: torch.Tensor, area: torch.Tensor) -> torch.Tensor:
        """(M, 1) pixels per grid unit of each object's anchor (1 when not set)."""
        stride = self.stride if self.stride is not None else torch.ones(len(pred_kpts))
        return stride.to(pred_kpts.dtype).reshape(-1, 1)


def mpdiou(
    box1: torch.Tensor, box2: torch.Tensor, width: Any, height: Any, eps: float = 1e-7
) -> torch.Tensor:
    """MPDIoU of ``xyxy`` boxes (Ma & Xu 2023), the box loss of YOLO-SCM (seed 003 §1).

    ``MPDIoU = IoU - d1^2 / (w^2 + h^2) - d2^2 / (w^2 + h^2)`` where ``d1``/``d2`` are the distances
    between the top-left / bottom-right corners and ``w``, ``h`` the image size (same units).

    Args:
        box1, box2: ``(..., 4)`` boxes. width, height: image size, scalars or ``(...)`` tensors.

    Returns:
        ``(..., 1)`` MPDIoU in ``[-2, 1]``.

    Example:
        >>> b = torch.tensor([[0.0, 0.0, 2.0, 2.0]])
        >>> float(mpdiou(b, b, 10, 10))
        1.0
    """
    iou = bbox_iou(box1, box2, xywh=False, eps=eps)  # (..., 1)
    d1 = (box1[..., 0] - box2[..., 0]).pow(2) + (box1[..., 1] - box2[..., 1]).pow(2)
    d2 = (box1[..., 2] - box2[..., 2]).pow(2) + (box1[..., 3] - box2[..., 3]).pow(2)
    norm = torch.as_tensor(width, dtype=box1.dtype, device=box1.device).pow(2) + torch.as_tensor(
        height, dtype=box1.dtype, device=box1.device
    ).pow(2)
    return iou - ((d1 + d2) / norm).unsqueeze(-1)


class MPDIoUBboxLoss(BboxLoss):
    """Ultralytics' BboxLoss with ``1 - MPDIoU`` in place of ``1 - CIoU`` (DFL unchanged).

    Boxes reach the loss in each anchor's feature-grid units, so the image size used by MPDIoU is
    ``imgsz / stride`` of that anchor.
    """

    def forward(
        self,
        pred_dist: torch.Tensor,
        pred_bboxes: torch.Tensor,
        anchor_points: torch.Tensor,
        target_bboxes: torch.Tensor,
        target_scores: torch.Tensor,
        target_scores_sum: torch.Tensor,
        fg_mask: torch.Tensor,
        imgsz: torch.Tensor,
        stride: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        _, loss_dfl = super().forward(
            pred_dist,
            pred_bboxes,
            anchor_points,
            target_bboxes,
            target_scores,
            target_scores_sum,
            fg_mask,
            imgsz,
            stride,
        )
        fg = fg_mask.nonzero(as_tuple=True)
        weight = target_scores[fg].sum(-1, keepdim=True)
        s = stride.view(1, -1).expand(fg_mask.shape)[fg]  # stride of each foreground anchor
        m = mpdiou(pred_bboxes[fg], target_bboxes[fg], imgsz[1] / s, imgsz[0] / s)
        loss_iou = ((1.0 - m) * weight).sum() / target_scores_sum
        return loss_iou, loss_dfl


class PickpointDetectionLoss(v8DetectionLoss):
    """``v8DetectionLoss`` with a selectable box loss (``ciou`` | ``mpdiou``)."""

    def __init__(self, model: nn.Module, box_loss: str = "ciou", **kwargs: Any) -> None:
        super().__init__(model, **kwargs)
        _, self.box_loss_name = check_loss_names("oks", box_loss)
        if self.box_loss_name == "mpdiou":
            self.bbox_loss = MPDIoUBboxLoss(self.reg_max).to(self.device)


class PickpointPoseLoss(v8PoseLoss):
    """``v8PoseLoss`` with keypoint (``oks`` | ``l1``) and box (``ciou`` | ``mpdiou``) options."""

    def __init__(
        self, model: nn.Module, kpt_loss: str = "oks", box_loss: str = "ciou", **kwargs: Any
    ) -> None:
        super().__init__(model, **kwargs)
        self.kpt_loss_name, self.box_loss_name = check_loss_names(kpt_loss, box_loss)
        if self.kpt_loss_name == "l1":
            self.keypoint_loss = L1KeypointLoss()
        elif self.kpt_loss_name == "l1-px":
            self.keypoint_loss = L1PixelKeypointLoss()
        if self.box_loss_name == "mpdiou":
            self.bbox_loss = MPDIoUBboxLoss(self.reg_max).to(self.device)

    def calculate_keypoints_loss(
        self,
        masks: torch.Tensor,
        target_gt_idx: torch.Tensor,
        keypoints: torch.Tensor,
        stride_tensor: torch.Tensor,
        target_bboxes: torch.Tensor,
        pred_kpts: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Ultralytics' keypoint loss; for ``l1-px`` the foreground anchors' strides go first to
        :class:`L1PixelKeypointLoss` (same selection order as Ultralytics' ``[masks]``)."""
        if isinstance(self.keypoint_loss, L1PixelKeypointLoss):
            per_anchor = stride_tensor.view(1, -1).expand(masks.shape[0], -1)
            self.keypoint_loss.stride = per_anchor[masks]
        return super().calculate_keypoints_loss(
            masks, target_gt_idx, keypoints, stride_tensor, target_bboxes, pred_kpts
        )
