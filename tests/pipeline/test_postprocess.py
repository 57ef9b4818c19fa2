import numpy as np
import pytest

from pickpoint.errors import CalibrationError, ConfigError
from pickpoint.pipeline import DepthRequiredError, HarvestPerception, PerceptionConfig
from pickpoint.rgbd import RGBDFrame, back_project
from tests.pipeline.conftest import fake_results


def _T():
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical frame -> base (x fwd, z up)
    T[:3, 3] = [0.1, 0.0, 1.2]
    return T


def test_3d_points_base_frame_order_and_range_filter(untrained, rig):
    depth = np.full((480, 640), 600, np.uint16)
    depth[:, 400:] = 450  # a nearer bunch on the right
    depth[300:, :100] = 1400  # a far one at the bottom left, beyond the working distance
    p = HarvestPerception(untrained, rig, _T())
    pred = fake_results(
        [[100, 50, 160, 150, 0.9, 0], [420, 50, 480, 150, 0.8, 0], [200, 60, 260, 160, 0.7, 1],
         [10, 320, 60, 400, 0.95, 0]],
        [[[130.5, 60.5, 0.9]], [[450.5, 70.5, 0.9]], [[230, 70, 0.2]], [[30.5, 330.5, 0.9]]],
    )  # fmt: skip
    res = p.postprocess(pred, depth, rig, 640, 480, "f")
    assert len(res) == 3 and res.dropped_out_of_range == 1
    np.testing.assert_allclose(res.depth_m, [0.6, 0.45, 0.6])
    expect = back_project([[130.0, 60.0], [450.0, 70.0]], [0.6, 0.45], rig.color)
    np.testing.assert_allclose(res.xyz_camera[:2], expect, atol=1e-6)
    assert np.isnan(res.pick_xy[2]).all() and np.isnan(res.xyz_camera[2]).all()  # non-pickable
    np.testing.assert_allclose(res.xyz_base[0], _T()[:3, :3] @ expect[0] + _T()[:3, 3])
    assert res.order.tolist() == [1, 0, -1]  # nearest pickable first
    np.testing.assert_allclose(res.distance_m[:2], np.linalg.norm(expect, axis=1), rtol=1e-6)


def test_depth_percentile_picks_the_stem_in_front_of_background(untrained, rig):
    depth = np.full((480, 640), 950, np.uint16)  # far row behind
    depth[:, 128:131] = 520  # a 3 px wide peduncle at u = 128..130
    p = HarvestPerception(untrained, rig)
    pred = fake_results([[100, 50, 160, 150, 0.9, 0]], [[[129.5, 80.5, 0.9]]])
    assert p.postprocess(pred, depth, rig, 640, 480).depth_m[0] == pytest.approx(0.52)
    median = HarvestPerception(untrained, rig, config=PerceptionConfig(depth_percentile=50))
    assert median.postprocess(pred, depth, rig, 640, 480).depth_m[0] == pytest.approx(0.95)


def test_ordering_strategy_is_a_parameter(untrained, rig):
    depth = np.full((480, 640), 600, np.uint16)
    depth[:, 400:] = 450
    pred = fake_results([[100, 50, 160, 150, 0.9, 0], [420, 50, 480, 150, 0.8, 0]],
                        [[[130, 60, 0.9]], [[450, 70, 0.9]]])  # fmt: skip
    lr = HarvestPerception(untrained, rig, config=PerceptionConfig(ordering="left_to_right"))
    assert lr.postprocess(pred, depth, rig, 640, 480).order.tolist() == [0, 1]
    with pytest.raises(ConfigError, match="ordering"):
        PerceptionConfig(ordering="random")


def test_no_detections_is_a_valid_empty_result(untrained, rig):
    p = HarvestPerception(untrained, rig)
    res = p.postprocess(fake_results([], []), np.full((480, 640), 600, np.uint16), rig, 640, 480)
    assert len(res) == 0 and res.to_dict()["targets"] == []


def test_rgbd_model_without_depth_names_model_and_remedy(untrained):
    p = HarvestPerception(untrained)
    with pytest.raises(DepthRequiredError, match="starbl-yolo.*--depth"):
        p(np.zeros((480, 640, 3), np.uint8))


def test_rig_size_mismatch_names_both_sizes(untrained, rig):
    p = HarvestPerception(untrained, rig)
    frame = RGBDFrame(np.zeros((240, 320, 3), np.uint8), np.full((240, 320), 600, np.uint16))
    with pytest.raises(CalibrationError, match="640x480.*320x240"):
        p(frame)


def test_rgb_model_runs_without_depth():
    from pickpoint.models import PickpointYOLO

    model = PickpointYOLO("yolov8n-pose-rgb")
    model.model.names = {0: "pickable", 1: "non-pickable"}
    p = HarvestPerception(model, config=PerceptionConfig(imgsz=160))
    res = p(np.zeros((120, 160, 3), np.uint8), frame_id="rgb")
    assert p.channels == 3 and res.frame_id == "rgb" and set(res.timings_ms) >= {"model", "3d"}


def test_depth_window_widens_when_the_stalk_has_no_reading(untrained, rig):
    depth = np.zeros((480, 640), np.uint16)  # background beyond range: no reading
    depth[70:90, 140:145] = 560  # a reading 12 px right of the point, outside the 9x9 window
    pred = fake_results([[100, 50, 160, 150, 0.9, 0]], [[[129.5, 80.5, 0.9]]])
    grown = HarvestPerception(untrained, rig).postprocess(pred, depth, rig, 640, 480)
    assert grown.depth_m[0] == pytest.approx(0.56) and grown.order[0] == 0
    fixed = HarvestPerception(untrained, rig, config=PerceptionConfig(depth_window_growth=1))
    res = fixed.postprocess(pred, depth, rig, 640, 480)
    assert np.isnan(res.depth_m[0]) and res.order[0] == -1  # kept, reported without 3D
    with pytest.raises(ConfigError, match="growth"):
        PerceptionConfig(depth_window_growth=0)


def test_same_bunch_detected_twice_is_merged_in_3d(untrained, rig):
    depth = np.full((480, 640), 600, np.uint16)
    # Two pickable boxes (IoU < 0.7, so NMS kept both) whose points are 1 px apart at 0.6 m.
    pred = fake_results([[100, 50, 160, 150, 0.6, 0], [95, 45, 150, 130, 0.9, 0]],
                        [[[130.5, 60.5, 0.9]], [[131.5, 60.5, 0.9]]])  # fmt: skip
    res = HarvestPerception(untrained, rig).postprocess(pred, depth, rig, 640, 480)
    assert len(res) == 1 and res.confidence[0] == pytest.approx(0.9)
    keep_all = HarvestPerception(untrained, rig, config=PerceptionConfig(merge_radius_mm=None))
    assert len(keep_all.postprocess(pred, depth, rig, 640, 480)) == 2
