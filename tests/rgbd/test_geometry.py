import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pickpoint.errors import ShapeError
from pickpoint.rgbd import (
    Intrinsics,
    back_project,
    box_depth,
    point_cloud,
    project,
    transform_points,
)

finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(
    fx=st.floats(100, 3000, **finite),
    fy=st.floats(100, 3000, **finite),
    cx=st.floats(0, 2000, **finite),
    cy=st.floats(0, 2000, **finite),
    u=st.floats(-100, 2100, **finite),
    v=st.floats(-100, 2100, **finite),
    z=st.floats(0.05, 20.0, **finite),
)
def test_project_back_project_round_trip(fx, fy, cx, cy, u, v, z):
    intr = Intrinsics(fx, fy, cx, cy, 2048, 2048)
    xyz = back_project([[u, v]], [z], intr)
    assert xyz[0, 2] == z
    uv = project(xyz, intr)
    assert np.abs(uv - [[u, v]]).max() < 1e-6


def test_known_point(intr):
    xyz = back_project([[919.5, 239.5]], [2.0], intr)  # 600 px right of centre at f=600
    np.testing.assert_allclose(xyz, [[2.0, 0.0, 2.0]])
    assert np.isnan(project([[0.0, 0.0, -1.0]], intr)).all()


def test_transform_points_rotation_and_translation():
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [1.0, 2.0, 3.0]
    np.testing.assert_allclose(transform_points(T, [[1.0, 0.0, 0.0]]), [[1.0, 3.0, 3.0]])
    with pytest.raises(ShapeError):
        transform_points(np.eye(3), [[1.0, 0.0, 0.0]])
    with pytest.raises(ShapeError, match=r"\(N, 3\)"):
        transform_points(T, [[1.0, 0.0]])


def test_point_cloud_matches_back_project(intr):
    depth = np.zeros((480, 640), np.uint16)
    depth[100, 200] = 750
    cloud = point_cloud(depth, intr)
    np.testing.assert_allclose(cloud[100, 200], back_project([[200, 100]], [0.75], intr)[0], 1e-6)
    assert np.isnan(cloud[0, 0]).all()


def test_box_depth_percentile_on_crafted_box():
    depth = np.zeros((20, 20), np.uint16)
    box = depth[5:15, 5:15]  # 100 pixels: 10 holes, 80 fruit at 500..579 mm, 10 leaf at 300 mm
    box.flat[:80] = np.arange(500, 580)
    box.flat[80:90] = 300
    assert box_depth(depth, [5, 5, 15, 15], 50) == pytest.approx(np.percentile(
        np.r_[np.arange(500, 580), [300] * 10], 50))  # fmt: skip
    assert box_depth(depth, [5, 5, 15, 15], 0) == 300.0
    assert box_depth(depth, [5, 5, 15, 15], 100) == 579.0
    assert box_depth(depth, [5, 5, 15, 15], 0, near_mm=400) == 500.0
    assert np.isnan(box_depth(depth, [0, 0, 4, 4]))
    with pytest.raises(ValueError, match="percentile"):
        box_depth(depth, [5, 5, 15, 15], 101)
    with pytest.raises(ShapeError, match="box"):
        box_depth(depth, [5, 5, 15], 50)


def test_surface_depth_removes_the_noise_bias_of_a_low_percentile():
    from pickpoint.rgbd import surface_depth

    rng = np.random.default_rng(0)
    depth = np.full((21, 21), 950, np.uint16)  # background row
    stem = np.rint(rng.normal(520.0, 6.0, (21, 11))).astype(np.uint16)  # stalk + ToF noise
    depth[:, 5:16] = stem
    depth[0, :3] = 0  # holes are ignored
    box = [0, 0, 21, 21]
    assert abs(surface_depth(depth, box, 10, 20) - 520.0) <= 2.0
    assert box_depth(depth, box, 10) < 516.0  # the plain low percentile sits ~0.8 sigma short
    assert box_depth(depth, box, 90) == 950.0  # high percentiles are the background
    assert np.isnan(surface_depth(np.zeros((4, 4), np.uint16), [0, 0, 4, 4]))
