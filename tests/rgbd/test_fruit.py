import doctest

import numpy as np
import pytest

from pickpoint.errors import CalibrationError, ConfigError, ShapeError
from pickpoint.rgbd import Intrinsics
from pickpoint.rgbd import fruit as fruit_module
from pickpoint.rgbd.fruit import FRUIT_METHODS, classness, classness_terms, fruit_geometry

R = 0.012  # a 24 mm cherry tomato ...
ON_AXIS = (0.0, 0.0, 0.5)  # ... 0.5 m ahead, on a flat background at 0.9 m


def render_sphere(intr: Intrinsics, centre, radius=R, bg_mm=900.0):
    """Exact depth (mm, float) of a sphere by ray-sphere intersection, and its pixel mask."""
    v, u = np.mgrid[: intr.height, : intr.width].astype(np.float64)
    d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
    c, r = np.asarray(centre) * 1e3, radius * 1e3
    dc, dd = d @ c, np.sum(d * d, axis=-1)
    disc = dc**2 - dd * (c @ c - r * r)
    hit = disc > 0
    t = (dc - np.sqrt(np.where(hit, disc, 0.0))) / dd  # ray z = 1: distance t is depth t
    return np.where(hit, t, bg_mm), hit


def to_mm(z: np.ndarray, sigma=0.0, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.rint(z + rng.normal(0.0, sigma, z.shape) * (sigma > 0)).astype(np.uint16)


def tight_box(hit: np.ndarray) -> np.ndarray:
    v, u = np.nonzero(hit)
    return np.array([[u.min(), v.min(), u.max() + 1, v.max() + 1]], np.float64)


def analytic_box(intr: Intrinsics, centre, radius=R) -> np.ndarray:
    """Continuous corner-origin box: image lines whose planes are tangent to the sphere."""
    x, y, z = centre
    edges = []
    for a, f, c in ((x, intr.fx, intr.cx), (y, intr.fy, intr.cy)):
        # plane a = m z tangent: (Z^2 - r^2) m^2 - 2 a Z m + a^2 - r^2 = 0
        root = radius * np.sqrt(a * a + z * z - radius * radius)
        m = (a * z + np.array([-root, root])) / (z * z - radius * radius)
        edges.append(c + f * m + 0.5)
    return np.array([[edges[0][0], edges[1][0], edges[0][1], edges[1][1]]])


def errors_mm(g, centre, radius=R):
    return abs(g.diameter_m[0] - 2 * radius) * 1e3, np.linalg.norm(g.centre_xyz_m[0] - centre) * 1e3


# ---- Classness, seed 002 Eq. 10 -----------------------------------------------------------------


def test_classness_terms_hand_computed():
    # 4 x 4 box: 12 pixels at 500, 2 at 505, 2 background at 900 (the docstring example).
    # 25th percentile of 16 sorted values: index 0.25 * 15 = 3.75, both neighbours 500 -> 500.
    # A_d: |d - 500| <= 15 -> 14 pixels; 14 / (2 * 16) = 0.4375; (1 - 200 / 700) / 2 = 5 / 14.
    d = np.array([[500] * 4] * 3 + [[505, 505, 900, 900]], np.uint16)
    t = classness_terms(d, [[0, 0, 4, 4]], 300, 1000)
    assert t.z_p_mm.tolist() == [500.0] and t.area_px.tolist() == [14]
    assert t.box_area_px.tolist() == [16]
    np.testing.assert_allclose(t.term_area, [0.4375])
    np.testing.assert_allclose(t.term_depth, [5 / 14], rtol=1e-6)
    np.testing.assert_allclose(t.score, [0.4375 + 5 / 14], rtol=1e-6)
    assert t.score.dtype == np.float32 and t.area_px.dtype == np.int64

    # 3 x 2 box with a hole: valid 400, 410, 420, 430, 800; 25th percentile: index 0.25 * 4 = 1
    # -> 410. Within 15 mm: 400, 410, 420 -> A_d = 3; w h = 6 (the hole counts in the box):
    # 3 / 12 = 0.25; (1 - 110 / 700) / 2 = 0.42143; P = 0.67143.
    d = np.zeros((5, 5), np.uint16)
    d[1:4, 2:4] = [[400, 410], [420, 0], [800, 430]]
    t = classness_terms(d, [[2, 1, 4, 4]], 300, 1000)
    assert (t.z_p_mm[0], t.area_px[0], t.box_area_px[0]) == (410.0, 3, 6)
    np.testing.assert_allclose(t.score, [0.25 + 0.5 * 590 / 700], rtol=1e-6)
    # percentile 100 -> Z_p = 800, only itself within 15 mm: 1 / 12 + (1 - 500 / 700) / 2
    t = classness_terms(d, [[2, 1, 4, 4]], 300, 1000, percentile=100)
    np.testing.assert_allclose(t.score, [1 / 12 + 0.5 * 200 / 700], rtol=1e-6)


def test_classness_pixel_membership_by_centre():
    d = np.full((4, 4), 500, np.uint16)
    # centres 0.5, 1.5, 2.5: only column 1 has its centre in [0.6, 2.4); rows 0..1 in [0, 2)
    t = classness_terms(d, [[0.6, 0.0, 2.4, 2.0]])
    assert t.box_area_px.tolist() == [2] and t.area_px.tolist() == [2]


def test_classness_zero_where_no_target_in_range():
    d = np.zeros((48, 64), np.uint16)
    d[:, 32:] = 1200  # beyond Z_max
    d[:, 48:] = 250  # before Z_min
    boxes = [[0, 0, 16, 16], [100, 100, 120, 120], [32, 0, 40, 8], [50, 0, 60, 8]]
    t = classness_terms(d, boxes, 300, 1000)
    assert t.score.tolist() == [0.0, 0.0, 0.0, 0.0]
    assert np.isnan(t.z_p_mm[:2]).all() and t.z_p_mm[2:].tolist() == [1200.0, 250.0]
    assert t.box_area_px.tolist() == [256, 0, 64, 80]  # fully outside: no pixel
    assert t.term_depth[2:].tolist() == [0.0, 0.5]  # clipped, reported, but score 0


def test_classness_partly_outside_box_is_clipped():
    d = np.zeros((4, 4), np.uint16)
    d[:2, :2] = [[600, 600], [600, 0]]
    t = classness_terms(d, [[-2, -2, 2, 2]], 300, 1000)
    assert (t.box_area_px[0], t.area_px[0], t.z_p_mm[0]) == (4, 3, 600.0)
    np.testing.assert_allclose(t.score, [3 / 8 + 0.5 * 400 / 700], rtol=1e-6)


def test_empty_boxes(intr):
    d = np.full((480, 640), 500, np.uint16)
    for boxes in (np.zeros((0, 4)), []):
        out = classness(d, boxes)
        assert out.shape == (0,) and out.dtype == np.float32
        g = fruit_geometry(d, boxes, intr)
        assert g.centre_xyz_m.shape == (0, 3) and g.diameter_m.shape == (0,)
        assert g.method_used == ()


def test_classness_of_a_sphere_counts_the_fruit(intr):
    z, hit = render_sphere(intr, ON_AXIS)
    box = tight_box(hit)
    t = classness_terms(to_mm(z), box, 300, 1000)
    # the whole 488-500 mm surface lies within 15 mm of Z_p, the 900 mm background does not
    assert t.area_px[0] == hit.sum() and 488 <= t.z_p_mm[0] <= 492
    assert t.box_area_px[0] == (box[0, 2] - box[0, 0]) * (box[0, 3] - box[0, 1])
    assert abs(t.term_area[0] - np.pi / 8) < 0.03  # a disc fills pi / 4 of its box


# ---- fruit geometry, seed 002 §2.4 ---------------------------------------------------------------


@pytest.mark.parametrize("method", FRUIT_METHODS)
def test_geometry_exact_box_on_axis(intr, method):
    z, _ = render_sphere(intr, ON_AXIS)
    g = fruit_geometry(to_mm(z), analytic_box(intr, ON_AXIS), intr, method=method)
    d_err, c_err = errors_mm(g, ON_AXIS)
    assert g.method_used == (method,)
    assert d_err < 0.5 and c_err < 1.0
    np.testing.assert_allclose(g.surface_depth_m, g.centre_xyz_m[:, 2] - g.diameter_m / 2)
    assert abs(g.surface_depth_m[0] - 0.488) < 0.001


@pytest.mark.parametrize(("method", "d_tol"), [("sphere", 0.5), ("cone", 1.0), ("box", 1.0)])
def test_geometry_tight_box_on_axis(intr, method, d_tol):
    # the tight box of the rasterised disc is off by < 1 px per side: |ds| < 1 px, i.e.
    # < Z / f = 0.83 mm in diameter for the box-based methods; the sphere fit is not limited by it
    z, hit = render_sphere(intr, ON_AXIS)
    g = fruit_geometry(to_mm(z), tight_box(hit), intr, method=method)
    d_err, c_err = errors_mm(g, ON_AXIS)
    assert d_err < d_tol and c_err < 1.0


@pytest.mark.parametrize("centre", [(0.25, 0.0, 0.5), (0.15, 0.12, 0.5), (-0.1, 0.15, 0.4)])
def test_box_estimator_bias_off_axis(intr, centre):
    # the image of an off-axis sphere is an ellipse stretched radially; the larger box side
    # overestimates the diameter by up to 1 / cos(alpha); the cone estimate is exact
    z, _ = render_sphere(intr, centre)
    depth, box = to_mm(z), analytic_box(intr, centre)
    box_g = fruit_geometry(depth, box, intr, method="box")
    cone_g = fruit_geometry(depth, box, intr, method="cone")
    cos_alpha = centre[2] / np.linalg.norm(centre)
    w, h = box[0, 2] - box[0, 0], box[0, 3] - box[0, 1]
    assert 1.0 < max(w, h) / min(w, h) < 1 / cos_alpha + 0.005
    bias = box_g.diameter_m[0] / (2 * R) - 1
    assert 0.02 < bias < 1 / cos_alpha - 1 + 0.01, bias  # +2 % .. +12 % here
    d_err, c_err = errors_mm(cone_g, centre)
    assert d_err < 0.3 and c_err < 0.5


def test_box_bias_on_the_x_axis_is_one_over_cos_alpha(intr):
    centre = (0.25, 0.0, 0.5)  # alpha = 26.6 deg: +11.8 %
    z, _ = render_sphere(intr, centre)
    g = fruit_geometry(to_mm(z), analytic_box(intr, centre), intr, method="box")
    ratio = g.diameter_m[0] / (2 * R)
    assert abs(ratio - np.linalg.norm(centre) / centre[2]) < 0.01  # 1.124 against 1.118


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_geometry_with_noise_and_box_jitter(intr, seed):
    # sigma = 1 mm depth noise and every box edge moved by -1, 0 or +1 px. The sphere fit does
    # not depend on the box extent (worst of 30 seeds: 0.4 mm); a 1 px edge error moves the
    # box-based estimates by up to Z / f = 0.83 mm per edge (worst of 30: cone 1.7, box 2.8 mm)
    rng = np.random.default_rng(seed)
    centre = (rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), 0.5)
    z, hit = render_sphere(intr, centre)
    depth = to_mm(z, sigma=1.0, seed=seed)
    box = tight_box(hit) + rng.integers(-1, 2, (1, 4))
    tol = {"sphere": (0.6, 0.6), "cone": (2.0, 1.5), "box": (3.0, 2.5)}  # (diameter, centre) mm
    for method, (d_tol, c_tol) in tol.items():
        g = fruit_geometry(depth, box, intr, method=method)
        d_err, c_err = errors_mm(g, centre)
        assert g.method_used == (method,)
        assert d_err < d_tol and c_err < c_tol, (method, d_err, c_err)


def test_cone_drops_an_edge_on_the_image_border(intr):
    centre = (-0.2621, 0.0, 0.5)  # projects to u = 5: the left of the fruit is cut off
    z, hit = render_sphere(intr, centre)
    box = tight_box(hit)
    assert box[0, 0] == 0
    for method in ("cone", "sphere"):
        d_err, c_err = errors_mm(fruit_geometry(to_mm(z), box, intr, method=method), centre)
        assert d_err < 1.0 and c_err < 1.0, method


def test_sphere_fit_falls_back_to_cone(intr):
    wall = np.full((480, 640), 488, np.uint16)  # a flat wall: no sphere to fit
    box = analytic_box(intr, ON_AXIS)
    g = fruit_geometry(wall, box, intr)
    assert g.method_used == ("cone",)
    np.testing.assert_allclose(g.diameter_m, fruit_geometry(wall, box, intr, "cone").diameter_m)


def test_geometry_unknown_without_depth(intr):
    _, hit = render_sphere(intr, ON_AXIS)
    g = fruit_geometry(np.zeros((480, 640), np.uint16), tight_box(hit), intr)
    assert np.isnan(g.centre_xyz_m).all() and np.isnan(g.diameter_m).all()
    assert np.isnan(g.surface_depth_m).all() and g.method_used == ("",)


# ---- bad input ----------------------------------------------------------------------------------


def test_bad_input(intr):
    d = np.full((480, 640), 500, np.uint16)
    box = [[300, 220, 340, 260]]
    with pytest.raises(ShapeError, match=r"depth_mm must be a numeric \(H, W\)"):
        classness(d[..., None], box)
    with pytest.raises(ShapeError, match=r"boxes must have shape \(N, 4\)"):
        classness(d, [300, 220, 340, 260])
    with pytest.raises(ShapeError, match=r"boxes must have shape \(N, 4\)"):
        fruit_geometry(d, [[1, 2, 3, 4, 5]], intr)
    with pytest.raises(ShapeError, match="finite.*row 1"):
        classness(d, [[0, 0, 1, 1], [0, np.nan, 1, 1]])
    with pytest.raises(ShapeError, match="x1 >= x0"):
        classness(d, [[10, 10, 5, 20]])
    for p in (-1, 100.5):
        with pytest.raises(ConfigError, match=r"percentile must be in \[0, 100\]"):
            classness(d, box, percentile=p)
    with pytest.raises(ConfigError, match="z_min_mm must be < z_max_mm"):
        classness(d, box, 1000, 300)
    with pytest.raises(ConfigError, match="band_mm must be > 0"):
        fruit_geometry(d, box, intr, band_mm=0)
    with pytest.raises(ConfigError, match=r"method must be one of \('sphere'"):
        fruit_geometry(d, box, intr, method="ransac")
    with pytest.raises(CalibrationError, match="320x240"):
        fruit_geometry(np.ones((240, 320), np.uint16), box, intr)


def test_docstring_examples_run():
    result = doctest.testmod(fruit_module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 5 and result.failed == 0
