"""The synthetic aisle: exact truth, reproducibility, size bands and forward sequences."""

import numpy as np
import pytest

from pickpoint.rgbd.geometry import point_cloud
from pickpoint.robot.obstacles import (
    AisleScene,
    ObstacleConfig,
    SensorMount,
    ToFNoise,
    aisle_sequence,
    box_object,
    cylinder_object,
    render_aisle,
    render_scene,
    sphere_object,
    tof30_intrinsics,
)

INTR = tof30_intrinsics()
MOUNT = SensorMount()


def _agv_points(depth_mm):
    cloud = point_cloud(depth_mm, INTR).reshape(-1, 3).astype(np.float64)
    pts = cloud @ MOUNT.R_agv_camera.T
    pts[:, 2] += MOUNT.height_m
    return pts.reshape(depth_mm.shape + (3,))


def test_same_seed_same_bytes_and_types():
    a = render_aisle(np.random.default_rng(7))
    b = render_aisle(np.random.default_rng(7))
    assert a[0].shape == (480, 640, 3) and a[0].dtype == np.uint8
    assert a[1].shape == (480, 640) and a[1].dtype == np.uint16
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    assert a[2].objects == b[2].objects
    c = render_aisle(np.random.default_rng(8))
    assert c[1].tobytes() != a[1].tobytes()


def test_box_truth_distance_matches_its_depth_pixels():
    """Projection: the labelled pixels of a box back-project to its truth distance/extent."""
    scene = AisleScene(objects=(box_object(1.5, 0.05, (0.10, 0.10, 0.10)),))
    _, depth, truth = render_scene(
        scene, np.random.default_rng(0), noise=ToFNoise.none(), wobble=False
    )
    (obj,) = truth.objects
    assert obj.distance_m == pytest.approx(1.5, abs=1e-9)
    assert obj.diameter_m == pytest.approx(np.hypot(0.1, 0.1))
    assert obj.height_m == pytest.approx(0.10)
    assert obj.expected_zone == "yellow" and obj.in_corridor and not obj.occluded
    pts = _agv_points(depth)[truth.labels == 0]
    assert obj.pixels > 500 and len(pts) == obj.pixels
    assert pts[:, 0].min() == pytest.approx(1.5, abs=0.004)  # front face, 1 mm depth steps
    # the pixels along the top edge mix box and far floor (ToF flying pixels), the rest is exact
    x95, y5, y95 = np.percentile(pts[:, 0], 95), *np.percentile(pts[:, 1], [0.5, 99.5])
    assert x95 <= 1.6 + 0.003 and y5 == pytest.approx(0.0, abs=0.006)
    assert y95 == pytest.approx(0.10, abs=0.006)
    assert np.percentile(pts[:, 2], 99) == pytest.approx(0.10, abs=0.006)


def test_floor_depth_is_the_plane_below_the_sensor():
    _, depth, _ = render_scene(AisleScene(), np.random.default_rng(0), noise=ToFNoise.none(),
                               wobble=False)  # fmt: skip
    pts = _agv_points(depth)
    floor = pts[300:, 200:440].reshape(-1, 3)  # below the horizon, inside the corridor
    assert np.abs(floor[:, 2]).max() < 0.003
    # nearest visible floor: bottom row, 0.35 m / tan(20 deg + half the vertical FOV)
    near = 0.35 / np.tan(np.radians(20.0) + np.arctan(240.0 / 460.0))
    assert pts[479, 320, 0] == pytest.approx(near, abs=0.01)
    assert near < 0.33


def test_tof_noise_grows_with_range():
    scene = AisleScene()
    _, clean, _ = render_scene(scene, np.random.default_rng(1), noise=ToFNoise.none(), wobble=False)
    _, noisy, _ = render_scene(scene, np.random.default_rng(1), wobble=False)
    both = (clean > 0) & (noisy > 0)
    rel = (noisy.astype(float) - clean)[both] / clean[both]
    assert 0.008 < rel.std() < 0.013  # sigma ~ 1% of range (plus flying pixels)
    assert 0.02 < (noisy == 0).mean() < 0.5  # dropouts and beyond-range pixels


def test_random_objects_avoid_the_ambiguous_size_band():
    rng = np.random.default_rng(3)
    sizes = []
    for _ in range(25):
        scene = AisleScene.random(rng, n_objects=6, vine_prob=0.0, person_prob=0.0)
        for obj in scene.objects:
            lo, hi = obj.bounds()
            sizes.append(obj.diameter_m)
            if obj.diameter_m < 0.02:
                assert obj.diameter_m < 0.016 and hi[2] - lo[2] <= obj.diameter_m + 1e-9
            else:  # every horizontal width and the height >= 2 cm
                assert hi[2] - lo[2] >= 0.02 - 1e-9
                assert min(hi[0] - lo[0], hi[1] - lo[1]) >= 0.02 - 1e-9
    sizes = np.array(sizes)
    assert ((sizes >= 0.016) & (sizes < 0.02)).sum() == 0
    assert (sizes < 0.016).sum() > 20 and (sizes > 0.1).sum() > 20


def test_shapes_truth_sizes_and_zones():
    cfg = ObstacleConfig()
    scene = AisleScene(
        objects=(
            sphere_object(0.99, 0.0, 0.05),  # nearest point 0.99 m: red
            cylinder_object(1.2, 0.44, 0.04, 0.1, standing=True),  # 2 cm outside the corridor
            cylinder_object(2.5, -0.1, 0.03, 0.2, standing=False, yaw=0.0),
            sphere_object(1.0, 0.2, 0.01),  # pebble: below 2 cm
        )
    )
    _, _, truth = render_scene(scene, np.random.default_rng(0), config=cfg, wobble=False)
    ball, outside, rod, pebble = truth.objects
    assert ball.expected_zone == "red" and ball.distance_m == pytest.approx(0.99)
    assert outside.expected_zone == "none" and not outside.in_corridor
    assert outside.corridor_overlap_m == pytest.approx(-0.02)
    assert rod.diameter_m == pytest.approx(np.hypot(0.2, 0.03)) and rod.expected_zone == "green"
    assert rod.height_m == pytest.approx(0.03)
    assert pebble.expected_zone == "none"
    assert truth.command == "stop"


def test_nearest_point_is_taken_inside_the_corridor():
    """A box sticking 5 cm into the corridor at an angle: the distance is where the AGV meets it."""
    box = box_object(1.0, 0.45, (0.3, 0.1, 0.1), yaw=np.radians(-30))  # near end outside
    _, _, truth = render_scene(AisleScene(objects=(box,)), np.random.default_rng(0),
                               wobble=False)  # fmt: skip
    (obj,) = truth.objects
    lo, _ = box.bounds()
    assert obj.in_corridor and obj.distance_m > lo[0] + 0.02


def test_sequence_brings_objects_closer():
    frames = list(aisle_sequence(np.random.default_rng(2), 3, speed_m_s=1.0, fps=10.0))
    d0 = [o.distance_m for o in frames[0][2].objects]
    d2 = [o.distance_m for o in frames[2][2].objects]
    assert len(d0) >= 3
    np.testing.assert_allclose(np.subtract(d0, d2), 0.2, atol=1e-9)
    assert [f[2].agv_x for f in frames] == pytest.approx([0.0, 0.1, 0.2])
