"""Colour-only HSV jitter for RGB-D, channel checks, recipes (no training here)."""

from __future__ import annotations

import numpy as np
import pytest
from ultralytics.data.augment import Compose, RandomFlip, RandomHSV

import pickpoint.models as pm
from pickpoint.errors import ConfigError, FileFormatError, ShapeError
from pickpoint.models.factory import RECIPE_SEED000, RECIPE_SEED001
from pickpoint.models.trainer import ColourHSV, _swap_hsv, check_data_channels


def _bgrd(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(30, 220, size=(32, 32, 4), dtype=np.uint8)


def test_stock_random_hsv_skips_4_channel_images():
    img = _bgrd()
    out = RandomHSV(0.5, 0.5, 0.5).apply_image({"img": img.copy()})["img"]
    assert np.array_equal(out, img)  # the Ultralytics 8.4 behaviour pickpoint works around


def test_colour_hsv_changes_colour_and_keeps_depth():
    img = _bgrd()
    np.random.seed(3)  # noqa: NPY002  (RandomHSV draws from the global RNG)
    out = ColourHSV(0.5, 0.7, 0.6).apply_image({"img": img.copy()})["img"]
    assert out.shape == img.shape and out.dtype == np.uint8
    assert np.array_equal(out[..., 3], img[..., 3])
    assert not np.array_equal(out[..., :3], img[..., :3])


def test_colour_hsv_equals_stock_hsv_on_the_colour_channels():
    img = _bgrd(1)
    np.random.seed(7)  # noqa: NPY002  (RandomHSV draws from the global RNG)
    ours = ColourHSV(0.3, 0.4, 0.5).apply_image({"img": img.copy()})["img"]
    np.random.seed(7)  # noqa: NPY002  (RandomHSV draws from the global RNG)
    ref = RandomHSV(0.3, 0.4, 0.5).apply_image({"img": np.ascontiguousarray(img[..., :3])})["img"]
    assert np.array_equal(ours[..., :3], ref)


def test_colour_hsv_leaves_3_channel_behaviour_unchanged():
    img = _bgrd()[..., :3].copy()
    np.random.seed(5)  # noqa: NPY002  (RandomHSV draws from the global RNG)
    a = ColourHSV(0.5, 0.5, 0.5).apply_image({"img": img.copy()})["img"]
    np.random.seed(5)  # noqa: NPY002  (RandomHSV draws from the global RNG)
    b = RandomHSV(0.5, 0.5, 0.5).apply_image({"img": img.copy()})["img"]
    assert np.array_equal(a, b)


def test_swap_replaces_only_random_hsv():
    t = Compose([RandomHSV(0.1, 0.2, 0.3), RandomFlip(p=0.5)])
    assert _swap_hsv(t) == 1
    assert isinstance(t.transforms[0], ColourHSV) and t.transforms[0].sgain == 0.2
    assert isinstance(t.transforms[1], RandomFlip)
    assert _swap_hsv(t) == 0  # ColourHSV is not swapped again


def test_channel_mismatch_is_a_shape_error():
    with pytest.raises(ShapeError, match="expects 4-channel input"):
        check_data_channels({"input_order": "BGRD"}, {"channels": 3, "yaml_file": "d.yaml"})
    check_data_channels({"input_order": "BGR"}, {"channels": 3})
    check_data_channels({}, {"channels": 4})  # user YAML without a declared input


def _capture_train(monkeypatch):
    seen = {}

    def fake_train(self, trainer=None, **kwargs):
        seen.update(kwargs, trainer=trainer)
        return None

    monkeypatch.setattr("ultralytics.engine.model.Model.train", fake_train)
    return seen


def test_train_uses_the_paper_recipe_and_cli_overrides_win(monkeypatch, pose_data):
    seen = _capture_train(monkeypatch)
    pm.create("starbl-yolo").train(data=str(pose_data), lr0=0.02)
    assert seen["lr0"] == 0.02
    for key in ("optimizer", "momentum", "weight_decay", "batch", "pretrained", "patience"):
        assert seen[key] == RECIPE_SEED000[key]
    pm.create("yolo-tmppd", channels=4).train(data=str(pose_data))
    assert seen["weight_decay"] == RECIPE_SEED001["weight_decay"] == 0.005
    assert seen["lr0"] == 0.01 and seen["epochs"] == 300 and seen["imgsz"] == 640
    seen.clear()
    pm.create("yolo-tmppd", channels=4).train(data=str(pose_data), recipe=False)
    assert "weight_decay" not in seen


def test_train_loss_arguments_are_recorded_and_checked(monkeypatch, pose_data):
    _capture_train(monkeypatch)
    y = pm.create("yolov8n-pose-rgbd")
    y.train(data=str(pose_data), kpt_loss="l1", box_loss="mpdiou")
    assert (y.model.yaml["kpt_loss"], y.model.yaml["box_loss"]) == ("l1", "mpdiou")
    with pytest.raises(ConfigError, match="kpt_loss='huber'"):
        y.train(data=str(pose_data), kpt_loss="huber")
    with pytest.raises(ConfigError, match="applies to pose models"):
        pm.create("yolo-scm", scale="n").train(data=str(pose_data), kpt_loss="l1")
    with pytest.raises(FileFormatError, match="data config"):
        y.train(data="no/such/data.yaml")
