import cv2
import numpy as np
import pytest

from pickpoint.errors import CalibrationError, ConfigError
from pickpoint.rgbd import (
    CameraRig,
    RGBDFrame,
    ctd_input,
    encode_depth,
    normal_angle_image,
    roi_mask,
)
from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene


@pytest.fixture
def toy(intr):
    color, depth, obj = render_toy_scene(ToyScene(), intr)
    return RGBDFrame(color, depth, CameraRig.from_intrinsics(intr)), obj


def test_ctd_channels_are_lab_and_masked_normal_angle(toy, intr):
    frame, obj = toy
    x = ctd_input(frame)
    assert x.shape == (480, 640, 4) and x.dtype == np.uint8
    np.testing.assert_array_equal(x[..., :3], cv2.cvtColor(frame.color, cv2.COLOR_RGB2Lab))
    roi = roi_mask(frame.color, frame.depth)
    expect = np.where(roi, normal_angle_image(frame.depth, intr), 0)
    np.testing.assert_array_equal(x[..., 3], expect)
    # The red spheres are ROI, the green plane is not.
    assert roi[obj >= 1].mean() > 0.5 and not roi[obj == 0].any()  # shaded rims fall below L


def test_ctd_alternative_fourth_channels(toy):
    frame, _ = toy
    np.testing.assert_array_equal(
        ctd_input(frame, fourth="depth")[..., 3], encode_depth(frame.depth)
    )
    assert set(np.unique(ctd_input(frame, fourth="mask")[..., 3])) == {0, 255}
    with pytest.raises(ConfigError, match="fourth"):
        ctd_input(frame, fourth="nir")


def test_ctd_needs_intrinsics_for_normals(toy):
    frame, _ = toy
    bare = RGBDFrame(frame.color, frame.depth)
    with pytest.raises(CalibrationError, match="intrinsics"):
        ctd_input(bare)
    assert ctd_input(bare, fourth="depth").shape == (480, 640, 4)
