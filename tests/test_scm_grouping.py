"""Seed 003 §3.2's fruit grouping: k-means, MeanShift, 3D with fallbacks, cluster rectangles."""

from __future__ import annotations

import doctest
import math
import warnings

import numpy as np
import pytest

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.pipeline.methods import scm_grouping
from pickpoint.pipeline.methods.scm_grouping import (
    cluster_rects,
    effective_k,
    estimated_bandwidth,
    group_fruits,
    kmeans_groups,
    meanshift_groups,
)

# two groups 270 px apart; within each, 0-10-30 px along x
TWO = np.array([[0.0, 0], [10, 0], [30, 0], [300, 0], [310, 0], [330, 0]])


def test_docstring_examples_hold():
    assert doctest.testmod(scm_grouping).failed == 0


def test_kmeans_finds_the_groups_and_its_best_split_for_larger_k():
    assert kmeans_groups(TWO, 2).tolist() == [0, 0, 0, 1, 1, 1]
    # k = 4: the least inertia splits 30 off each group (50 + 50 against 200 for 0 | 10, 30)
    assert kmeans_groups(TWO, 4, n_init=10).tolist() == [0, 0, 1, 2, 2, 3]
    assert kmeans_groups(TWO, 2, init="random", seed=3).tolist() == [0, 0, 0, 1, 1, 1]


def test_kmeans_k_beyond_the_points_gives_each_point_its_group_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert kmeans_groups(TWO, 16).tolist() == [0, 1, 2, 3, 4, 5]
        same = np.array([[5.0, 5], [5, 5], [9, 9]])
        assert effective_k(same, 16) == 2
        assert kmeans_groups(same, 16).tolist() == [0, 0, 1]
    assert kmeans_groups(np.zeros((0, 2)), 4).shape == (0,)
    assert kmeans_groups(np.array([[1.0, 2.0]]), 4).tolist() == [0]
    with pytest.raises(ConfigError, match="k must be an integer >= 1, got 0"):
        kmeans_groups(TWO, 0)
    with pytest.raises(ConfigError, match="init must be one of k-means\\+\\+, random"):
        kmeans_groups(TWO, 2, init="forgy")


def test_meanshift_groups_within_the_bandwidth():
    assert meanshift_groups(TWO, 40).tolist() == [0, 0, 0, 1, 1, 1]
    assert meanshift_groups(TWO, 40, bin_seeding=True).tolist() == [0, 0, 0, 1, 1, 1]
    assert meanshift_groups(TWO, 1000).tolist() == [0] * 6
    # the estimate (13.3 px, below) is the nearest-neighbour scale: 30 is 20 px from 10
    assert meanshift_groups(TWO, None).tolist() == [0, 0, 1, 2, 2, 3]
    assert meanshift_groups(np.array([[3.0, 4.0]]), 40).tolist() == [0]
    assert meanshift_groups(np.zeros((0, 2)), 40).shape == (0,)
    assert meanshift_groups(np.full((4, 2), 7.0), None).tolist() == [0] * 4  # estimate 0


@pytest.mark.parametrize("bad", [0, -5.0, math.nan, math.inf, True])
def test_meanshift_refuses_bad_bandwidths_by_value(bad):
    with pytest.raises(ConfigError, match=f"bandwidth must be a finite number > 0 .*{bad!r}"):
        meanshift_groups(TWO, bad)


def test_nan_centres_and_wrong_shapes_are_refused():
    with pytest.raises(ConfigError, match=r"points\[1\] = \[nan, 0.0\] is not finite"):
        meanshift_groups(np.array([[0.0, 0], [np.nan, 0]]), 40)
    with pytest.raises(ShapeError, match=r"\(N, 2\) pixels or \(N, 3\) metres"):
        kmeans_groups(np.zeros((3, 4)), 2)


def test_the_estimated_bandwidth_sees_the_nearest_other_point():
    from sklearn.cluster import estimate_bandwidth

    pts = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert estimate_bandwidth(pts) == 0.0  # sklearn's own: the point itself, for N < 7
    assert estimated_bandwidth(pts) == 5.0
    # N = 6: the nearest other point of each: 10, 10, 20, 10, 10, 20 -> mean 13.33
    assert estimated_bandwidth(TWO) == pytest.approx(80 / 6)
    assert estimated_bandwidth(np.zeros((1, 2))) == 0.0


def test_group_fruits_in_3d_with_fruits_without_depth():
    px = np.array([[100.0, 100], [110, 100], [400, 100], [405, 102], [700, 100]])
    xyz = np.array([[0.0, 0, 0.5], [0.01, 0, 0.5], [0.3, 0, 0.5], [np.nan] * 3, [np.nan] * 3])
    g = group_fruits(px, xyz, "meanshift", bandwidth_px=40, bandwidth_m=0.05)
    # fruit 3 lies 5.4 px from fruit 2 in the image: its group; fruit 4 is 295 px from any: new
    assert g.space == "3d" and g.labels.tolist() == [0, 0, 1, 1, 2]
    assert g.fallback.tolist() == [False, False, False, True, True] and g.bandwidth == 0.05
    none = group_fruits(px, np.full((5, 3), np.nan), bandwidth_px=40)
    assert none.space == "2d" and none.labels.tolist() == [0, 0, 1, 1, 2]
    km = group_fruits(px, xyz, "kmeans", k=2)
    assert km.k == 2 and km.labels.tolist() == [0, 0, 1, 1, 1]  # k-means: nearest, any reach
    assert group_fruits(np.zeros((0, 2))).labels.shape == (0,)
    assert group_fruits(np.array([[5.0, 5.0]])).labels.tolist() == [0]
    with pytest.raises(ConfigError, match="grouping method must be one of meanshift, kmeans"):
        group_fruits(px, method="dbscan")


def test_cluster_rect_is_the_union_of_the_member_boxes():
    boxes = np.array([[10, 20, 30, 40], [25, 10, 50, 35], [100, 100, 120, 130]], float)
    assert cluster_rects(boxes, np.array([0, 0, 1])).tolist() == [
        [10.0, 10.0, 50.0, 40.0], [100.0, 100.0, 120.0, 130.0]]  # fmt: skip
    assert cluster_rects(np.zeros((0, 4)), np.zeros(0, np.int64)).shape == (0, 4)
