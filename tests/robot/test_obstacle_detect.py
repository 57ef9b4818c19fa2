"""Obstacle detection on rendered aisle frames: sizes, distances, zones, the colour/depth rule."""

import numpy as np
import pytest

from pickpoint.errors import ConfigError, DTypeError, ShapeError
from pickpoint.robot.obstacles import (
    AisleScene,
    FloorPatch,
    ObstacleConfig,
    ToFNoise,
    box_object,
    detect_obstacles,
    floor_region,
    render_scene,
    sphere_object,
    tof30_intrinsics,
    vine_object,
)
from pickpoint.robot.obstacles.detect import fit_floor, floor_colours

INTR = tof30_intrinsics()
CFG = ObstacleConfig()
FLOOR_RGB = (150, 146, 138)


def _detect(*objects, patches=(), seed=0, noise=None, cfg=CFG, **scene_kw):
    scene = AisleScene(objects=tuple(objects), patches=tuple(patches), **scene_kw)
    color, depth, truth = render_scene(scene, np.random.default_rng(seed), noise=noise)
    return detect_obstacles(color, depth, INTR, cfg), truth


def test_10cm_box_at_1_5m_straight_ahead():
    det, _ = _detect(box_object(1.5, 0.0, (0.10, 0.10, 0.10), rgb=(40, 90, 200)))
    (obs,) = det.obstacles
    assert obs.diameter_m == pytest.approx(0.10, abs=0.015)
    assert obs.distance_m == pytest.approx(1.5, abs=0.05)
    assert obs.zone == "yellow"
    assert obs.lateral_m == pytest.approx(0.0, abs=0.02)
    assert obs.height_m == pytest.approx(0.10, abs=0.015)
    assert not det.blind and det.valid_fraction > 0.8


def test_1cm_pebble_at_0_6m_is_ignored():
    det, _ = _detect(sphere_object(0.6, 0.05, 0.01, rgb=(120, 90, 60)))
    assert det.obstacles == ()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_floor_coloured_box_is_found_by_depth(seed):
    box = box_object(1.2, 0.1, (0.05, 0.05, 0.04), yaw=0.4, rgb=FLOOR_RGB, ir_albedo=0.45)
    det, _ = _detect(box, seed=seed, floor_rgb=FLOOR_RGB)
    (obs,) = det.obstacles
    assert obs.zone == "yellow" and obs.distance_m == pytest.approx(1.2, abs=0.03)
    assert obs.salient < 0.2  # colour did not find it: depth did


def test_flat_red_mark_and_shadow_do_not_stop_the_robot():
    patches = (
        FloorPatch("mark", (0.8, 0.0), (0.25, 0.10), 0.3, rgb=(210, 25, 25)),
        FloorPatch("mark", (1.5, -0.2), (0.05, 0.05), 0.0, rgb=(250, 250, 250)),
        FloorPatch("shadow", (1.2, 0.15), (0.4, 0.2), 0.5, gain=0.35),
    )
    det, _ = _detect(patches=patches, canopy_shadow=0.4)
    assert det.obstacles == ()


def test_colour_lowers_the_height_needed_but_never_alone():
    """A 4.5 mm-high slab (between colour_min_height_m and min_height_m): found when its colour
    stands out from the floor, not when it is floor-coloured."""
    slab = dict(distance_m=0.9, lateral_m=0.0, size=(0.10, 0.10, 0.0045))
    red, _ = _detect(box_object(**slab, rgb=(200, 30, 30)), noise=ToFNoise.none())
    grey, _ = _detect(box_object(**slab, rgb=FLOOR_RGB), noise=ToFNoise.none())
    assert len(red.obstacles) == 1 and red.obstacles[0].zone == "red"
    assert red.obstacles[0].salient > 0.5
    assert grey.obstacles == ()


def test_two_objects_sorted_by_distance_with_own_zones():
    det, _ = _detect(box_object(0.7, 0.15, (0.06, 0.06, 0.06), rgb=(200, 200, 40)),
                     sphere_object(2.4, -0.1, 0.12, rgb=(30, 160, 60)))  # fmt: skip
    assert [o.zone for o in det.obstacles] == ["red", "green"]
    assert det.obstacles[0].distance_m == pytest.approx(0.7, abs=0.02)
    assert det.obstacles[1].distance_m == pytest.approx(2.4, abs=0.05)
    assert det.obstacles[1].diameter_m == pytest.approx(0.12, abs=0.02)


def test_box_in_front_of_a_person_keeps_its_own_distance():
    from pickpoint.robot.obstacles import person_object

    det, _ = _detect(box_object(0.9, 0.0, (0.1, 0.3, 0.15), rgb=(40, 90, 200)),
                     person_object(1.5, 0.05, rgb=(90, 60, 50)))  # fmt: skip
    zones = sorted((round(o.distance_m, 1), o.zone) for o in det.obstacles if o.pixels > 200)
    assert zones[0] == (0.9, "red")
    assert any(z == "yellow" and d >= 1.4 for d, z in zones)


def test_vine_across_the_track_is_an_obstacle():
    pts = np.array([[1.3, -0.3], [1.32, -0.1], [1.35, 0.1], [1.33, 0.3]])
    det, _ = _detect(vine_object(pts, 0.015))
    assert det.obstacles and det.obstacles[0].zone == "yellow"
    assert det.obstacles[0].diameter_m > 0.3


def test_outside_the_corridor_is_not_counted():
    det, _ = _detect(box_object(1.0, 0.52, (0.1, 0.1, 0.1), rgb=(200, 30, 30)))
    assert det.obstacles == ()
    assert any(o.distance_m == pytest.approx(1.0, abs=0.03) for o in det.ignored)


def test_blind_frame_and_floor_region():
    color = np.zeros((480, 640, 3), np.uint8)
    det = detect_obstacles(color, np.zeros((480, 640), np.uint16), INTR)
    assert det.blind and det.valid_fraction == 0.0 and det.obstacles == ()
    region = floor_region(INTR, CFG)
    # the corridor's floor up to yellow_m = 2 m: image bottom (0.32 m ahead) up to row ~158
    assert region[479, 320] and region[160, 320] and not region[150, 320]
    assert not region[260, 0] and 0.4 < region.mean() < 0.6


def test_floor_refit_absorbs_mount_wobble():
    """Frames rendered with the AGV pitched/rolled on its rails still show a flat floor."""
    scene = AisleScene()
    rng = np.random.default_rng(4)
    _, depth, _ = render_scene(scene, rng, noise=ToFNoise.none(), wobble=True)
    from pickpoint.rgbd.geometry import point_cloud

    pts = point_cloud(depth, INTR).reshape(-1, 3) @ CFG.mount.R_agv_camera.T
    x, y, z = (pts[:, i].reshape(depth.shape) for i in range(3))
    z = z + CFG.sensor_height_m
    a, b, c = fit_floor(x, y, z, CFG)
    resid = z - (a + b * x + c * y)
    floor = np.isfinite(resid) & (x < 3.0) & (np.abs(y) < 0.4)
    assert np.abs(resid[floor]).max() < 0.004
    assert (a, b, c) != (0.0, 0.0, 0.0)


def test_floor_colours_are_deterministic_kmeans_centres():
    lab = np.concatenate([np.full((50, 3), [60.0, 2.0, 5.0]), np.full((30, 3), [75.0, 0.0, 0.0])])
    centres = floor_colours(lab.astype(np.float32), 2)
    np.testing.assert_allclose(sorted(centres[:, 0]), [60.0, 75.0], atol=1e-4)


def test_bad_inputs_are_refused_with_clear_messages():
    color = np.zeros((480, 640, 3), np.uint8)
    depth = np.zeros((480, 640), np.uint16)
    with pytest.raises(ShapeError, match=r"color must be an \(H, W, 3\)"):
        detect_obstacles(color[..., 0], depth, INTR)
    with pytest.raises(DTypeError, match="color must be uint8"):
        detect_obstacles(color.astype(np.float32), depth, INTR)
    with pytest.raises(DTypeError, match="uint16 millimetres"):
        detect_obstacles(color, depth.astype(np.float32), INTR)
    with pytest.raises(ShapeError, match="register depth to colour"):
        detect_obstacles(color, depth[:, :320], INTR)
    with pytest.raises(ShapeError, match="intrinsics are for 640x480"):
        detect_obstacles(color[:240, :320], depth[:240, :320], INTR)


def test_config_validation_names_the_field(tmp_path):
    with pytest.raises(ConfigError, match="red_m < yellow_m"):
        ObstacleConfig(red_m=2.5)
    with pytest.raises(ConfigError, match="ObstacleConfig.min_height_m must be > 0"):
        ObstacleConfig(min_height_m=0)
    with pytest.raises(ConfigError, match="stop_release_frames must be an integer"):
        ObstacleConfig.from_dict({"stop_release_frames": 2.5})
    with pytest.raises(ConfigError, match="unknown ObstacleConfig keys red"):
        ObstacleConfig.from_dict({"red": 1.0})
    path = tmp_path / "obstacles.yaml"
    path.write_text("red_m: 0.8\nyellow_m: 1.6\nslow_release_frames: 4\n")
    cfg = ObstacleConfig.load(path)
    assert (cfg.red_m, cfg.yellow_m, cfg.slow_release_frames) == (0.8, 1.6, 4)
    assert cfg.min_diameter_m == 0.02 and cfg.max_range_m == 3.0
    assert [cfg.zone_of(d) for d in (0.79, 0.8, 1.59, 1.6, 3.0, 3.01)] == [
        "red", "yellow", "yellow", "green", "green", "none"]  # fmt: skip
    path.write_text("min_height_m: abc\n")
    with pytest.raises(ConfigError, match=r"obstacles.yaml: ObstacleConfig.min_height_m"):
        ObstacleConfig.load(path)
    assert ObstacleConfig.from_dict(CFG.to_dict()) == CFG
