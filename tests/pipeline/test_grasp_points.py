"""Seed 001 Fig. 13 grasp points on hand-drawn fruit: bisectors, box bounds, clipping, refusals."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.pipeline.methods import grasp_points as gp_module
from pickpoint.pipeline.methods.grasp_points import (
    GRASP_FIELDS,
    GraspPoints,
    angle_bisector,
    clip_to_box,
    grasp_points,
    grasp_points_batch,
    ray_box_distance,
)

S = 25.5 / math.sqrt(2)  # 0.85 x 30 px at 45 deg: 18.0312
UPRIGHT = ([100, 70], [100, 100], [100, 130], [70, 70, 130, 130])
UPRIGHT_EXPECTED = {
    "k5": [125.5, 100.0],
    "k6": [74.5, 100.0],
    "k7": [100 + S, 100 + S],
    "k8": [100 - S, 100 + S],
    "grasp_1": [100.0, 125.5],
    "grasp_2": [100 + S, 100 + S],
    "grasp_3": [100 - S, 100 + S],
}


def assert_points(g: GraspPoints, expected: dict[str, list[float]]) -> None:
    for name, xy in expected.items():
        np.testing.assert_allclose(getattr(g, name), xy, atol=1e-9, err_msg=name)


def test_the_docstring_examples_hold():
    result = doctest.testmod(gp_module, verbose=False)
    assert result.attempted >= 12 and result.failed == 0


def test_angle_bisector_values_and_the_collinear_conventions():
    np.testing.assert_allclose(
        angle_bisector([0, -1], [5, 0]), [1 / math.sqrt(2), -1 / math.sqrt(2)]
    )
    # 0 deg and 60 deg: 30 deg, whatever the lengths
    np.testing.assert_allclose(angle_bisector([3, 0], [0.5, math.sqrt(3) / 2]),
                               [math.sqrt(3) / 2, 0.5])  # fmt: skip
    # anti-parallel: u rotated by +90 deg in image axes, (x, y) -> (-y, x)
    assert angle_bisector([0, -1], [0, 1]).tolist() == [1.0, 0.0]  # up -> right
    assert angle_bisector([1, 0], [-4, 0]).tolist() == [0.0, 1.0]  # right -> down
    near = angle_bisector([0, -1], [1e-8, 1])  # within the 1e-6 tolerance: still the fallback
    np.testing.assert_allclose(near, [1.0, 0.0])
    # just outside the tolerance the true bisector is taken: perpendicular, on the bent side
    bent = angle_bisector([0, -1], [1e-3, 1])
    np.testing.assert_allclose(bent, [1.0, 0.0], atol=1e-3)
    bent_other = angle_bisector([0, -1], [-1e-3, 1])
    np.testing.assert_allclose(bent_other, [-1.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(angle_bisector([2, 2], [1, 1]), [1 / math.sqrt(2)] * 2)  # parallel
    assert np.isnan(angle_bisector([0, 0], [1, 0])).all()
    assert np.isnan(angle_bisector([np.nan, 0], [1, 0])).all()
    # vectorised and broadcast
    out = angle_bisector([[0, -1], [1, 0], [0, -1]], [0, 1])
    np.testing.assert_allclose(out, [[1, 0], [1 / math.sqrt(2)] * 2, [1, 0]])
    with pytest.raises(ShapeError, match=r"u must have shape \(\.\.\., 2\)"):
        angle_bisector([1, 2, 3], [1, 0])


def test_ray_box_distance_inside_on_the_edge_and_outside():
    box = [70, 70, 130, 130]
    assert ray_box_distance([100, 100], [0, -1], box) == 30.0
    assert ray_box_distance([80, 100], [-2, 0], box) == pytest.approx(10.0)
    assert ray_box_distance([100, 100], [1, 1], box) == pytest.approx(30 * math.sqrt(2))
    assert ray_box_distance([100, 90], [1, 1], box) == pytest.approx(30 * math.sqrt(2))
    assert ray_box_distance([100, 120], [1, 1], box) == pytest.approx(10 * math.sqrt(2))
    assert ray_box_distance([130, 100], [1, 0], box) == 0.0  # on the edge looking out
    assert ray_box_distance([130, 100], [-1, 0], box) == 60.0  # on the edge looking in
    assert np.isnan(ray_box_distance([140, 100], [-1, 0], box))  # outside
    assert np.isnan(ray_box_distance([100, 100], [0, 0], box))
    many = ray_box_distance([[100, 100], [75, 75]], [[1, 0], [-1, -1]], [box, box])
    np.testing.assert_allclose(many, [30.0, 5 * math.sqrt(2)])


def test_clip_to_box_moves_only_the_points_outside():
    out = clip_to_box([[100, 140], [60, 50], [90, 90], [np.nan, 1]], [70, 70, 130, 130])
    np.testing.assert_array_equal(out[:3], [[100, 130], [70, 70], [90, 90]])
    assert np.isnan(out[3, 0]) and out[3, 1] == 70


def test_upright_fruit_flanks_at_the_inset_radius_and_45_degree_points():
    g = grasp_points(*UPRIGHT)
    assert_points(g, UPRIGHT_EXPECTED)
    np.testing.assert_allclose(g.as_array(), [UPRIGHT_EXPECTED[n] for n in GRASP_FIELDS])
    with pytest.raises(ValueError, match="read-only"):
        g.k5[0] = 0.0
    # inset 1: the flanks on the tight box's edge, the bottom on the bottom
    g1 = grasp_points(*UPRIGHT, inset=1.0)
    assert g1.k5.tolist() == [130.0, 100.0] and g1.grasp_1.tolist() == [100.0, 130.0]
    np.testing.assert_allclose(g1.k7, [100 + 30 / math.sqrt(2)] * 2)


def test_a_narrow_box_bounds_the_length_before_the_radius():
    # radius 40 px, but the box leaves 20 px to each side
    g = grasp_points([100, 60], [100, 100], [100, 140], [80, 60, 120, 140])
    assert_points(g, {"k5": [117, 100], "k6": [83, 100], "k7": [117, 117], "k8": [83, 117],
                      "grasp_1": [100, 134]})  # fmt: skip
    # k7: the ray at 45 deg leaves the box at 20 sqrt 2 = 28.28 < 40; 0.85 x 28.28 / sqrt 2 = 17


def test_a_bent_fruit_puts_k5_on_the_concave_side():
    # top straight up, bottom to the right: a 90 deg bend; box large enough not to bind
    g = grasp_points([100, 70], [100, 100], [130, 100], [60, 60, 140, 140])
    c, s = math.cos(math.radians(22.5)), math.sin(math.radians(22.5))
    assert_points(g, {
        "k5": [100 + S, 100 - S],  # interior bisector at -45 deg (up-right)
        "k6": [100 - S, 100 + S],  # exterior
        "k7": [100 + 25.5 * c, 100 - 25.5 * s],  # between k5 (-45 deg) and the bottom (0 deg)
        "k8": [100 + 25.5 * s, 100 + 25.5 * c],  # between k6 (135 deg) and the bottom: 67.5 deg
        "grasp_1": [125.5, 100],
    })  # fmt: skip


def test_a_tilted_straight_fruit_rotates_the_upright_answer():
    theta = math.radians(30)  # top leaning right by 30 deg
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    top = np.array([math.sin(theta), -math.cos(theta)])
    p3 = np.array([100.0, 100.0])
    box = [0, 0, 200, 200]  # loose: the radius binds, as in the tight upright box
    g = grasp_points(p3 + 30 * top, p3, p3 - 30 * top, box)
    np.testing.assert_allclose(g.k5, [100 + 25.5 * math.cos(theta), 100 + 25.5 * math.sin(theta)])
    np.testing.assert_allclose(g.k5, [122.0836, 112.75], atol=1e-4)
    for name, xy in UPRIGHT_EXPECTED.items():
        want = p3 + rot @ (np.array(xy) - p3)
        np.testing.assert_allclose(getattr(g, name), want, atol=1e-9, err_msg=name)


def test_keypoints_outside_the_box_are_clipped_and_a_centre_outside_is_refused():
    # the bottom predicted 10 px below the box: clipped onto the edge, as if labelled there
    g = grasp_points([100, 65], [100, 100], [100, 140], [70, 70, 130, 130])
    assert_points(g, UPRIGHT_EXPECTED)
    # the centre outside or on the box edge: no grasp points
    assert grasp_points([100, 40], [100, 60], [100, 120], [70, 70, 130, 130]) is None
    assert grasp_points([130, 70], [130, 100], [130, 130], [70, 70, 130, 130]) is None
    # a top clipped to within 0.5 px of the centre: degenerate
    assert grasp_points([100, 50], [100, 70.5], [100, 120], [70, 70, 130, 130]) is None
    assert grasp_points([100, 50], [100, 72], [100, 120], [70, 70, 130, 130]) is not None


def test_missing_and_degenerate_input_gives_none_never_nan():
    box = [70, 70, 130, 130]
    assert grasp_points([np.nan, 70], [100, 100], [100, 130], box) is None
    assert grasp_points([100, 70], [100, np.nan], [100, 130], box) is None
    assert grasp_points([100, 70], [100, 100], [100, 130], [np.nan, 70, 130, 130]) is None
    assert grasp_points([100, 100], [100, 100], [100, 130], box) is None  # p2 == p3
    assert grasp_points([100, 70], [100, 100], [100, 100], box) is None  # p4 == p3
    assert grasp_points([100, 70], [100, 100], [100, 100.5], box) is None  # arm 0.5 < 1 px
    assert grasp_points([100, 70], [100, 100], [100, 100.5], box, min_arm_px=0.25) is not None
    # a fruit folded onto itself (top and bottom on the same side) still gives finite points
    folded = grasp_points([100, 70], [100, 100], [100, 80], box)
    assert folded is not None and np.isfinite(folded.as_array()).all()


def test_batch_matches_the_single_call_and_marks_missing_rows():
    p2 = np.array([[100, 70], [np.nan, np.nan], [100, 70], [100, 100]], float)
    p3 = np.array([[100, 100]] * 4, float)
    p4 = np.array([[100, 130], [100, 130], [130, 100], [100, 130]], float)
    boxes = np.array([[70, 70, 130, 130], [70, 70, 130, 130], [60, 60, 140, 140],
                      [70, 70, 130, 130]], float)  # fmt: skip
    out = grasp_points_batch(p2, p3, p4, boxes)
    assert out.shape == (4, 7, 2) and out.dtype == np.float64
    np.testing.assert_allclose(out[0], grasp_points(p2[0], p3[0], p4[0], boxes[0]).as_array())
    np.testing.assert_allclose(out[2], grasp_points(p2[2], p3[2], p4[2], boxes[2]).as_array())
    assert np.isnan(out[1]).all() and np.isnan(out[3]).all()
    assert grasp_points_batch(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)),
                              np.zeros((0, 4))).shape == (0, 7, 2)  # fmt: skip


def test_bad_arguments_are_named():
    with pytest.raises(ConfigError, match=r"inset must be in \(0, 1\], got 1.2"):
        grasp_points(*UPRIGHT, inset=1.2)
    with pytest.raises(ConfigError, match="inset must be in"):
        grasp_points(*UPRIGHT, inset=0)
    with pytest.raises(ConfigError, match="min_arm_px must be > 0"):
        grasp_points(*UPRIGHT, min_arm_px=0)
    with pytest.raises(ShapeError, match=r"box_xyxy \(4,\)"):
        grasp_points([100, 70], [100, 100], [100, 130], [70, 70, 130])
    with pytest.raises(ShapeError, match=r"boxes\[0\] = \[130.0, 70.0, 70.0, 130.0\]"):
        grasp_points([100, 70], [100, 100], [100, 130], [130, 70, 70, 130])
    with pytest.raises(ShapeError, match=r"must be \(N, 2\) and boxes \(N, 4\)"):
        grasp_points_batch(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((3, 2)), np.zeros((2, 4)))
