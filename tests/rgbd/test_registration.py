import numpy as np
import pytest

from pickpoint.errors import CalibrationError, ShapeError
from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame, fuse_rgbd, register_depth
from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene


def _offset_rig():
    color = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)
    depth = Intrinsics(640.0, 640.0, 370.0, 290.0, 740, 580)  # wider view than colour
    a = np.deg2rad(2.0)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[:3, 3] = [0.025, -0.004, 0.003]  # 25 mm baseline, as in a RealSense D435
    return CameraRig(color, depth, T)


def test_registration_reproduces_colour_frame_depth():
    rig = _offset_rig()
    scene = ToyScene()
    _, truth, obj = render_toy_scene(scene, rig.color)  # colour camera = scene frame
    _, raw, _ = render_toy_scene(scene, rig.depth, T_scene_camera=rig.T_color_depth)
    reg = register_depth(raw, rig)
    assert reg.shape == truth.shape and reg.dtype == np.uint16

    # Non-occluded, interior pixels: same object in a 5x5 neighbourhood and a gentle slope, so
    # that a sub-pixel position error of at most 0.5 px cannot move the depth by > 2 mm.
    gy, gx = np.gradient(truth.astype(np.float64))
    gentle = np.hypot(gx, gy) < 3.0
    same = np.ones_like(gentle)
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            same &= np.roll(obj, (dy, dx), axis=(0, 1)) == obj
    interior = gentle & same & (truth > 0)
    interior[:8], interior[-8:], interior[:, :8], interior[:, -8:] = False, False, False, False
    hit = interior & (reg > 0)
    assert hit.sum() / interior.sum() > 0.97  # dense depth camera: almost no forward-map holes
    err = np.abs(reg[hit].astype(np.int32) - truth[hit].astype(np.int32))
    assert err.max() <= 2


def test_identity_rig_is_a_no_op_and_principal_point_shift_moves_pixels():
    color = Intrinsics(100.0, 100.0, 1.5, 1.5, 4, 4)
    raw = np.zeros((4, 4), np.uint16)
    raw[1, 1], raw[2, 2] = 800, 500
    assert register_depth(raw, CameraRig(color, color)) is raw  # no copy, no work
    # Same optics, depth principal point one pixel further right/down: pixels move by -1, -1.
    out = register_depth(raw, CameraRig(color, Intrinsics(100.0, 100.0, 2.5, 2.5, 4, 4)))
    assert out[0, 0] == 800 and out[1, 1] == 500 and np.count_nonzero(out) == 2


def test_z_buffer_resolves_collisions_to_nearest():
    color = Intrinsics(100.0, 100.0, 1.0, 1.0, 4, 4)
    dep = Intrinsics(400.0, 400.0, 1.5, 1.5, 4, 4)  # 4x magnification: neighbours collide
    rig = CameraRig(color, dep)
    raw = np.zeros((4, 4), np.uint16)
    raw[1, 1], raw[1, 2], raw[2, 1], raw[2, 2] = 700, 650, 900, 880
    out = register_depth(raw, rig)
    # The four central depth pixels land at 1 +- 0.125 px: all on colour pixel (1, 1).
    assert np.count_nonzero(out) == 1 and out[1, 1] == 650


def test_frame_registration_and_fusion(tmp_path):
    rig = _offset_rig()
    color, _, _ = render_toy_scene(ToyScene(), rig.color)
    _, raw, _ = render_toy_scene(ToyScene(), rig.depth, T_scene_camera=rig.T_color_depth)
    frame = RGBDFrame(color, raw, rig)
    assert not frame.is_registered
    fused = fuse_rgbd(frame)
    assert fused.shape == (480, 640, 4)
    assert frame.registered().rig.is_registered


def test_registration_input_errors():
    rig = _offset_rig()
    with pytest.raises(ShapeError, match="uint16"):
        register_depth(np.zeros((580, 740), np.float32), rig)
    with pytest.raises(CalibrationError, match="740x580"):
        register_depth(np.zeros((480, 640), np.uint16), rig)
