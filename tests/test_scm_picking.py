"""Seed 003 §3.4's picking point on drawn branch masks, with hand-computed answers."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.pipeline.methods import scm_picking
from pickpoint.pipeline.methods.scm_picking import (
    PICK_RULES,
    cut_depth_m,
    harvest_priority,
    picking_point,
    tracked_picking_point,
)

RECT = (8.0, 20.0, 33.0, 35.0)  # columns 8..32, top edge in row 20


def y_mask(size: int = 40) -> np.ndarray:
    """A Y: two 1-px diagonal arms from (10, 20) and (30, 20) meeting at (20, 10), and a
    vertical stalk from there to the top. Pixel (column x, row y) is ``m[y, x]``."""
    m = np.zeros((size, size), bool)
    for d in range(11):
        m[10 + d, 20 - d] = m[10 + d, 20 + d] = True
    m[0:11, 20] = True
    return m


def test_docstring_examples_hold():
    assert doctest.testmod(scm_picking).failed == 0


def test_the_arms_of_a_y_converge_at_the_merge_row():
    p = picking_point(y_mask(), RECT)
    # row 10 holds the single pixel x = 20 where both arms end: its centre is (20.5, 10.5)
    assert p.rule == "converged" and p.row == 10
    assert p.xy.tolist() == [20.5, 10.5]
    # the blue dotted line of Fig. 25a: rows 20..11 measure (20 + d) - (20 - d) = 2 d, then 0
    assert p.rows.tolist() == list(range(20, 9, -1))
    assert p.gaps.tolist() == [2.0 * d for d in range(10, 0, -1)] + [0.0]


def test_two_parallel_branches_that_never_meet_give_the_highest_pixel():
    m = np.zeros((40, 40), bool)
    m[5:40, 12] = True  # its top pixel is (12, 5)
    m[8:40, 28] = True
    p = picking_point(m, RECT)
    assert p.rule == "highest" and p.row == 5 and p.xy.tolist() == [12.5, 5.5]
    assert np.all(p.gaps[p.rows >= 8] == 16.0)  # 28 - 12 while both are there
    assert np.isnan(p.gaps[p.rows < 8]).all()


def test_one_branch_ending_is_no_merge():
    m = np.zeros((40, 40), bool)
    m[15:40, 12] = True  # ends at row 15
    m[0:40, 28] = True  # goes on to the top
    p = picking_point(m, RECT)
    # row 14 has one run at x = 28, which does not touch the left inner point 12: no merge
    assert p.rule == "highest" and p.xy.tolist() == [28.5, 0.5]


def test_one_stalk_straight_above_the_cluster_is_cut_at_its_foot():
    m = np.zeros((40, 40), bool)
    m[0:20, 20] = True  # rows 0..19: the rect's top row 20 is empty, row 19 is the first hit
    p = picking_point(m, RECT)
    assert p.rule == "converged" and p.xy.tolist() == [20.5, 19.5]
    assert p.rows.tolist() == [20, 19] and np.isnan(p.gaps[0]) and p.gaps[1] == 0.0


def test_no_branch_above_the_cluster_or_an_empty_mask_give_none():
    m = np.zeros((40, 40), bool)
    assert picking_point(m, RECT).rule == "none"
    m[:, 2] = True  # a branch, but left of the rectangle's columns
    m[30:40, 20] = True  # and one below its top edge
    p = picking_point(m, RECT)
    assert p.rule == "none" and p.xy is None and p.row == -1
    assert PICK_RULES.index("none") == 0


def test_a_rect_partly_outside_is_clipped_and_one_fully_outside_gives_none():
    p = picking_point(y_mask(), (5.0, 20.0, 60.0, 50.0))  # columns 5..39, rows below 40
    assert p.rule == "converged" and p.xy.tolist() == [20.5, 10.5]
    q = picking_point(y_mask(), (-5.0, 45.0, 25.0, 60.0))  # top edge below the image: row 39
    assert q.rows[0] == 39
    assert picking_point(y_mask(), (50.0, 20.0, 60.0, 30.0)).rule == "none"


def test_bad_rects_and_masks_are_named():
    with pytest.raises(ConfigError, match="degenerate"):
        picking_point(y_mask(), (20.0, 20.0, 20.0, 30.0))
    with pytest.raises(ConfigError, match="finite"):
        picking_point(y_mask(), (math.nan, 20.0, 30.0, 30.0))
    with pytest.raises(ShapeError, match=r"\(H, W\)"):
        picking_point(np.zeros((4, 4, 3), bool), RECT)


def test_max_gap_stops_the_climb_once_the_branch_is_lost():
    m = np.zeros((40, 40), bool)
    for d in range(1, 11):  # the Y's arms without their merge row, then 8 empty rows
        m[10 + d, 20 - d] = m[10 + d, 20 + d] = True
    m[2, 22:31] = True  # an unrelated twig in row 2
    free = picking_point(m, RECT)
    # no gap limit: the twig touches both inner points within the 9 rows climbed: a merge
    assert free.rule == "converged" and free.xy.tolist() == [(22 + 30 + 1) / 2, 2.5]
    capped = picking_point(m, RECT, max_gap_px=3)
    # after 4 empty rows the scan stops: the highest pixel nearest the centre column 20.5
    assert capped.rule == "highest" and capped.xy.tolist() == [22.5, 2.5]


def test_cut_depth_is_a_low_percentile_of_branch_pixels_only():
    depth = np.full((20, 20), 900, np.uint16)
    mask = np.zeros((20, 20), bool)
    mask[:, 10] = True
    depth[:, 10] = np.arange(20) + 500  # 500..519 mm down the branch
    depth[5, 10] = 0  # no reading: ignored
    # window rows 4..12 around (10.5, 8.5): depths 504, (505 missing), 506..512; the 10th
    # percentile (linear) sits 0.7 of the way from 504 to 506 -> 505.4; the median 508.5
    xy = np.array([10.5, 8.5])
    assert cut_depth_m(depth, mask, xy, radius_px=4) == pytest.approx(0.5054)
    assert cut_depth_m(depth, mask, xy, radius_px=4, percentile=50) == pytest.approx(0.5085)
    assert math.isnan(cut_depth_m(depth, mask, np.array([2.5, 8.5]), radius_px=2))
    assert math.isnan(cut_depth_m(depth, mask, np.array([math.nan, 1.0])))


def test_harvest_priority_more_fruits_then_nearer_then_higher():
    counts = np.array([3, 5, 5, 2, 5])
    depth = np.array([0.5, 0.7, 0.6, 0.4, 0.6])
    cut_y = np.array([50.0, 40.0, 80.0, 10.0, 30.0])
    cand = np.array([True, True, True, False, True])
    # 5 fruits: clusters 1, 2, 4; nearer 2 and 4 (0.6 m) before 1; of those 4 is higher
    assert harvest_priority(counts, depth, cut_y, cand).tolist() == [3, 2, 1, -1, 0]
    nan_depth = np.array([0.5, np.nan, 0.6, 0.4, 0.6])
    assert harvest_priority(counts, nan_depth, cut_y, cand).tolist() == [3, 2, 1, -1, 0]
    assert harvest_priority(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, bool)).size == 0


# ---- the tracked scan (pickpoint's) --------------------------------------------------------


def test_tracked_scan_finds_the_fork_where_the_paper_scan_is_misled_by_a_neighbour():
    """The Y of :func:`y_mask` plus a neighbour's stalk at column 30 from the top down to row 12:
    it lies in the rectangle's columns but never reaches its top edge (row 20). The paper's scan
    keeps two runs (our stalk, the neighbour) above the merge, so the inner distance never
    reaches 0 and it falls back to the highest pixel; the tracked scan follows only the arms
    met at the top edge and cuts at their merge, pixel (20, 10) -> (20.5, 10.5)."""
    m = y_mask()
    m[0:13, 30] = True
    assert picking_point(m, RECT).rule == "highest"
    p = tracked_picking_point(m, RECT)
    assert p.rule == "converged" and p.xy.tolist() == [20.5, 10.5] and p.row == 10
    # the runs tracked per row: two arms from the top edge up to row 11, then one
    assert p.gaps[:2].tolist() == [2, 2] and p.gaps[p.rows.tolist().index(10)] == 1


def test_tracked_scan_moves_up_while_touching_sub_branches_are_wider_than_the_stalk():
    """A 2-px stalk (columns 15-16, rows 0-10) whose two 2-px sub-branches leave it at a narrow
    angle: in rows 11-12 they still touch (one run, 4 px), below they part. The single-run
    stretch starts at row 12; its stalk is 2 px wide, so the cut moves up past the 4-px rows to
    row 10, the fork: centre of columns 15-16 -> (16.0, 10.5)."""
    m = np.zeros((30, 32), bool)
    m[0:11, 15:17] = True
    m[11:13, 14:18] = True
    for r in range(13, 25):
        k = (r - 11) // 2
        m[r, 14 - k : 16 - k] = True
        m[r, 16 + k : 18 + k] = True
    p = tracked_picking_point(m, (2.0, 24.0, 30.0, 29.0))
    assert p.rule == "converged" and p.xy.tolist() == [16.0, 10.5]


def test_tracked_scan_stops_at_the_carrier_branch_and_seeds_over_a_gap():
    """A stalk at column 20 (rows 6-19) with a one-row gap at the top edge's row 20 and its
    foot at row 19; a 20-px wide carrier branch in rows 3-5 stops the climb. The seed window
    (rows 17-20) finds the stalk although row 20 is empty; one stalk, no merge: the cut is its
    lowest tracked row, 19 -> (20.5, 19.5). With no branch pixel: rule none."""
    m = np.zeros((40, 40), bool)
    m[6:20, 20] = True
    m[3:6, 10:30] = True
    p = tracked_picking_point(m, RECT)
    assert p.rule == "converged" and p.xy.tolist() == [20.5, 19.5]
    assert p.rows.min() == 6  # the carrier (rows 3-5, 20 px) is not climbed
    assert tracked_picking_point(np.zeros((40, 40), bool), RECT).rule == "none"
    with pytest.raises(ShapeError):
        tracked_picking_point(np.zeros((4, 4, 2), bool), RECT)
