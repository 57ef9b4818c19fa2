import numpy as np
import pytest

from pickpoint.errors import CalibrationError, ConfigError
from pickpoint.rgbd import Intrinsics, normal_angle, normal_angle_image, normals_from_depth
from pickpoint.rgbd.toyscene import Sphere, ToyScene, render_toy_scene, tilted_plane


@pytest.mark.parametrize("tilt", [0.0, 15.0, 35.0, 55.0])
def test_tilted_plane_gives_analytic_angle(intr, tilt):
    n, d = tilted_plane(tilt, 0.6)
    _, depth, _ = render_toy_scene(ToyScene(plane_normal=n, plane_offset=d, spheres=()), intr)
    normals = normals_from_depth(depth, intr, radius=10)
    inner = (slice(40, -40), slice(40, -40))
    theta = np.rad2deg(normal_angle(normals))[inner]
    assert np.isfinite(theta).all()
    assert np.abs(theta - tilt).max() <= 1.0
    np.testing.assert_allclose(np.nanmedian(normals[inner].reshape(-1, 3), axis=0), n, atol=0.01)
    code = normal_angle_image(depth, intr, radius=10)[inner]
    assert np.abs((code.astype(float) - 1) * 90 / 254 - tilt).max() <= 1.0 + 90 / 254


def test_sphere_normals_point_away_from_centre(intr):
    s = Sphere((0.0, 0.0, 0.4), 0.06)
    _, depth, obj = render_toy_scene(ToyScene(plane_offset=-2.0, spheres=(s,)), intr)
    normals = normals_from_depth(depth, intr, radius=6, max_depth_change=None)
    v, u = np.nonzero(obj == 1)
    uc, vc, r_px = intr.cx, intr.cy, 600 * 0.06 / np.sqrt(0.4**2 - 0.06**2)
    inner = np.hypot(u - uc, v - vc) < 0.7 * r_px  # away from the silhouette
    z = depth[v[inner], u[inner]] * 1e-3
    p = np.stack([(u[inner] - intr.cx) * z / intr.fx, (v[inner] - intr.cy) * z / intr.fy, z], 1)
    radial = (p - s.center) / np.linalg.norm(p - s.center, axis=1, keepdims=True)
    cos = np.sum(normals[v[inner], u[inner]] * radial, axis=1)
    assert inner.sum() > 2000
    assert np.nanmin(cos) > np.cos(np.deg2rad(8.0))
    assert np.nanmedian(cos) > np.cos(np.deg2rad(2.0))


def test_invalid_regions_give_no_normal(intr):
    depth = np.full((480, 640), 600, np.uint16)
    depth[200:220, 300:320] = 0  # a hole
    depth[:, 500:] = 900  # a 300 mm step
    code = normal_angle_image(depth, intr, radius=4)
    assert (code[205:215, 305:315] == 0).all()
    assert (code[:4] == 0).all() and (code[:, -4:] == 0).all()  # border
    assert (code[100, 496:504] == 0).all()  # discontinuity
    assert (code[100, 50:250] == 1).all()  # fronto-parallel: angle 0 -> code 1


def test_normal_errors(intr):
    with pytest.raises(ConfigError, match="radius"):
        normals_from_depth(np.ones((480, 640), np.uint16), intr, radius=0)
    with pytest.raises(CalibrationError, match="320x240"):
        normals_from_depth(np.ones((240, 320), np.uint16), intr)
    _ = Intrinsics
