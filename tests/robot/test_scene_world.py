"""The world of an acquisition from the scene graph, and the depth cloud of the planner
(pickpoint.robot.sim.scene_world; docs/robot.md, "The world of an acquisition")."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from pickpoint.data.synth import SceneGenerator, SynthParams  # noqa: E402
from pickpoint.data.synth.scene import Leaflet  # noqa: E402
from pickpoint.rgbd import Intrinsics  # noqa: E402
from pickpoint.robot.sim.acquisition import T_BASE_CAMERA  # noqa: E402
from pickpoint.robot.sim.scene_world import (  # noqa: E402
    _leaflet_boxes,
    depth_points_base,
    scene_objects,
)


@pytest.fixture(scope="module")
def frame():
    return SceneGenerator(SynthParams(width=320, height=240), 0).frame(3)


def test_every_fruit_near_the_point_is_built_at_its_label_centre(frame):
    f0 = frame.labels.fruits[0]
    c0 = T_BASE_CAMERA[:3, :3] @ np.asarray(f0.center_xyz_m) + T_BASE_CAMERA[:3, 3]
    objs = scene_objects(frame, T_BASE_CAMERA, c0, radius_m=0.2)
    expect = []
    for f in frame.labels.fruits:  # every ripeness
        c = T_BASE_CAMERA[:3, :3] @ np.asarray(f.center_xyz_m) + T_BASE_CAMERA[:3, 3]
        if np.linalg.norm(c - c0) <= 0.2 + f.radius_m:
            expect.append((f.inst, tuple(c), f.radius_m))
    got = [(i, f.centre_m, f.radius_m) for i, f in zip(objs.fruit_inst, objs.fruits, strict=True)]
    assert [g[0] for g in got] == [e[0] for e in expect]
    for g, e in zip(got, expect, strict=True):
        assert g[1] == pytest.approx(e[1]) and g[2] == pytest.approx(e[2])
    assert objs.kinds["fruit"] == len(expect) and objs.stems and objs.kinds.get("stem", 0) >= 0


def test_a_flat_leaflet_becomes_twelve_boxes_inside_its_outline():
    lf = Leaflet(0, np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 0.08, 0.02)
    boxes = _leaflet_boxes(lf, np.eye(4))
    assert len(boxes) == 12
    assert all(abs(b.centre_m[2]) < 1e-12 for b in boxes)
    # second segment, s in [1/6, 2/6]: over its middle half the outline 4.1 s (1 - s)(1.25 - s)
    # is narrowest at s = 1.25 / 6
    lo = 1.25 / 6
    w = 4.1 * lo * (1 - lo) * (1.25 - lo)
    second = boxes[2]
    assert second.half_size_m == pytest.approx((0.001, 0.08 / 12, w * 0.02 / 2))
    assert second.centre_m == pytest.approx((0.25 * 0.08, -w * 0.02 / 2, 0.0))
    assert abs(second.rotation[:, 0] @ [0, 0, 1.0]) == pytest.approx(1.0)  # thin along z


def test_depth_cloud_drops_holes_and_flying_pixels():
    intr = Intrinsics(100.0, 100.0, 15.5, 11.5, 32, 24)
    depth = np.full((24, 32), 1000, np.uint16)
    depth[0, 0] = 0  # no reading
    depth[12, 16] = 1300  # a flying pixel: 30 cm off its neighbourhood
    pts = depth_points_base(depth, intr, np.eye(4))
    assert len(pts) == 32 * 24 - 2
    assert pts[:, 2] == pytest.approx(1.0)
    kept = depth_points_base(depth, intr, np.eye(4), flying_mm=0)
    assert len(kept) == 32 * 24 - 1
