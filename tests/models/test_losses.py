"""L1 keypoint loss (seed 000 §2.2.4 Eq. 3), MPDIoU (seed 003) and their selection."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
from ultralytics.cfg import get_cfg
from ultralytics.utils.loss import BboxLoss, KeypointLoss, v8PoseLoss

import pickpoint.models as pm
from pickpoint.errors import ConfigError
from pickpoint.models.losses import (
    L1KeypointLoss,
    L1PixelKeypointLoss,
    MPDIoUBboxLoss,
    PickpointDetectionLoss,
    PickpointPoseLoss,
    check_loss_names,
    mpdiou,
)


def test_l1_loss_is_the_mean_absolute_error_of_visible_coordinates():
    pred = torch.tensor([[[1.0, 2.0, 0.0], [5.0, 5.0, 0.0]]])  # (M=1, K=2, 3)
    gt = torch.tensor([[[2.0, 4.0, 2.0], [0.0, 0.0, 0.0]]])
    mask = torch.tensor([[True, False]])
    area = torch.tensor([[4.0]])  # sqrt(area) = 2
    # visible keypoint: |1-2| + |2-4| = 3 over n = 2 coordinates, divided by scale 2
    assert L1KeypointLoss()(pred, gt, mask, area).item() == pytest.approx(3 / 2 / 2)


def test_l1_loss_is_scale_invariant_and_zero_when_exact():
    torch.manual_seed(0)
    pred, gt = torch.rand(5, 3, 3), torch.rand(5, 3, 3)
    mask, area = torch.ones(5, 3, dtype=torch.bool), torch.rand(5, 1) + 0.5
    loss = L1KeypointLoss()
    assert loss(gt, gt, mask, area) == 0
    assert loss(pred * 4, gt * 4, mask, area * 16).item() == pytest.approx(
        loss(pred, gt, mask, area).item()
    )
    assert loss(pred, gt, torch.zeros_like(mask), area) == 0  # nothing visible


def test_literal_l1_is_the_pixel_mae_of_seed000_eq3():
    pred = torch.tensor([[[1.0, 2.0, 0.0], [5.0, 5.0, 0.0]]])  # grid units, (M=1, K=2, 3)
    gt = torch.tensor([[[2.0, 4.0, 2.0], [0.0, 0.0, 0.0]]])
    mask = torch.tensor([[True, False]])
    loss = L1PixelKeypointLoss()
    loss.stride = torch.tensor([8.0])
    # |1-2| + |2-4| = 3 grid units = 24 px over n = 2 coordinates; the box area plays no part
    assert loss(pred, gt, mask, torch.tensor([[4.0]])).item() == pytest.approx(12.0)
    assert loss(pred, gt, mask, torch.tensor([[400.0]])).item() == pytest.approx(12.0)


def test_literal_l1_through_ultralytics_keypoint_path_uses_each_anchors_stride():
    net = _with_args(pm.create("starbl-yolo").model)
    crit = PickpointPoseLoss(net, kpt_loss="l1-px")
    assert isinstance(crit.keypoint_loss, L1PixelKeypointLoss)
    masks = torch.tensor([[False, True, False]])  # anchor 1 (stride 16) holds the object
    strides = torch.tensor([[8.0], [16.0], [32.0]])
    kpts = torch.tensor([[[[100.0, 60.0, 2.0]]]])  # (B, objects, K, 3) in pixels
    boxes = torch.tensor([[[0.0, 0.0, 32.0, 32.0], [80.0, 40.0, 120.0, 80.0], [0, 0, 64, 64]]])
    pred = torch.zeros(1, 3, 1, 3)
    pred[0, 1, 0, :2] = torch.tensor([6.5, 4.0])  # grid units at stride 16 = (104, 64) px
    loss, _ = crit.calculate_keypoints_loss(
        masks, torch.zeros(1, 3, dtype=torch.long), kpts, strides, boxes, pred
    )
    assert loss.item() == pytest.approx((4.0 + 4.0) / 2)  # |104-100| + |64-60| over 2 coords


def test_mpdiou_hand_computed():
    a = torch.tensor([[0.0, 0.0, 4.0, 4.0]])
    b = torch.tensor([[2.0, 0.0, 6.0, 4.0]])
    # IoU = 8 / 24; d1^2 = d2^2 = 4; image 10 x 10 -> norm 200
    assert mpdiou(a, b, 10, 10).item() == pytest.approx(8 / 24 - 8 / 200, abs=1e-5)
    assert mpdiou(a, a, 10, 10).item() == pytest.approx(1.0, abs=1e-5)


def _fake_loss_inputs():
    torch.manual_seed(0)
    b, a, reg = 1, 6, 16
    pred_dist = torch.randn(b, a, 4 * reg)
    anchors = torch.rand(a, 2) * 8
    pred = torch.cat((anchors - 1, anchors + 1), -1)[None]
    target = pred + 0.3 * torch.randn_like(pred)
    scores = torch.rand(b, a, 2)
    fg = torch.tensor([[True, False, True, True, False, True]])
    stride = torch.tensor([[8.0], [8.0], [8.0], [16.0], [16.0], [32.0]])
    return (
        pred_dist,
        pred,
        anchors,
        target,
        scores,
        scores.sum(),
        fg,
        torch.tensor([64.0, 64.0]),
        stride,
    )


def test_mpdiou_bbox_loss_keeps_dfl_and_replaces_iou_term():
    args = _fake_loss_inputs()
    iou_c, dfl_c = BboxLoss(16)(*args)
    iou_m, dfl_m = MPDIoUBboxLoss(16)(*args)
    assert torch.equal(dfl_c, dfl_m) and not torch.isclose(iou_c, iou_m)
    _, pred, _, target, scores, ssum, fg, imgsz, stride = args
    s = stride.view(1, -1).expand(fg.shape)[fg]
    expect = (
        (1 - mpdiou(pred[fg], target[fg], 64 / s, 64 / s)) * scores[fg].sum(-1, True)
    ).sum() / ssum
    assert iou_m.item() == pytest.approx(expect.item(), rel=1e-6)


def test_loss_names_are_checked():
    assert check_loss_names("L1", "MPDIoU") == ("l1", "mpdiou")
    assert check_loss_names("L1-PX", "ciou") == ("l1-px", "ciou")
    with pytest.raises(ConfigError, match="kpt_loss='l2'"):
        check_loss_names("l2")
    with pytest.raises(ConfigError, match="box_loss='giou'"):
        check_loss_names("oks", "giou")


def _with_args(net):
    net.args = get_cfg()
    return net


def test_criterion_follows_the_config():
    full = _with_args(pm.create("starbl-yolo").model)
    crit = full.init_criterion()
    assert isinstance(crit, PickpointPoseLoss) and isinstance(crit.keypoint_loss, L1KeypointLoss)
    base = _with_args(pm.create("yolov8n-pose-rgbd").model)
    crit = base.init_criterion()
    assert type(crit) is v8PoseLoss and isinstance(crit.keypoint_loss, KeypointLoss)
    scm = _with_args(pm.create("yolo-scm", scale="n").model)
    crit = scm.init_criterion()
    assert isinstance(crit, PickpointDetectionLoss) and isinstance(crit.bbox_loss, MPDIoUBboxLoss)


def test_l1_criterion_trains_a_step():
    net = _with_args(pm.create("starbl-yolo").model).train()
    batch = {
        "img": torch.rand(2, 4, 64, 64),
        "batch_idx": torch.tensor([0.0, 1.0]),
        "cls": torch.tensor([[0.0], [1.0]]),
        "bboxes": torch.tensor([[0.5, 0.5, 0.4, 0.4], [0.3, 0.3, 0.2, 0.3]]),
        "keypoints": torch.tensor([[[0.5, 0.3, 2.0]], [[0.3, 0.15, 2.0]]]),
    }
    loss, items = net.loss(batch)
    assert torch.isfinite(loss).all() and items["pose_loss"] > 0
    loss.sum().backward()
    assert net.model[0].conv.weight.grad.abs().sum() > 0


def test_non_v8_head_rejects_pickpoint_losses():
    net = SimpleNamespace()
    from pickpoint.models.nets import _require_v8_head

    net.model = [torch.nn.Identity()]
    with pytest.raises(ConfigError, match="YOLOv8-style"):
        _require_v8_head(net, "kpt_loss='l1'")
