"""Bootstrap intervals of pickable precision / recall (pickpoint.pipeline.evaluate)."""

from __future__ import annotations

import numpy as np
import pytest

from pickpoint.errors import ShapeError
from pickpoint.eval.instances import Instances
from pickpoint.pipeline.evaluate import pickable_intervals, rate_intervals
from tests.pipeline._result_samples import single_point_result


def test_two_opposite_frames_span_zero_to_one():
    # frame A: 1 TP; frame B: 1 FP and 1 FN. Resamples AA (rate 1), AB / BA (0.5), BB (0):
    # the 2.5th percentile is 0, the 97.5th is 1, for both rates.
    ci = rate_intervals(np.array([[1, 0, 0], [0, 1, 1]]))
    assert ci == {"precision": (0.0, 1.0), "recall": (0.0, 1.0)}


def test_identical_frames_and_one_frame_give_the_point_estimate():
    same = rate_intervals(np.array([[3, 1, 2]] * 10))
    assert same == {"precision": (0.75, 0.75), "recall": (0.6, 0.6)}
    assert rate_intervals(np.array([[3, 1, 2]])) == same
    assert rate_intervals(np.zeros((2, 3))) == {"precision": (0.0, 0.0), "recall": (0.0, 0.0)}


def test_a_binomial_proportion_gets_its_binomial_quantiles():
    # 100 frames with one prediction each, 90 of them right: precision 0.9; resampled frames
    # give Binomial(100, 0.9) / 100, whose 2.5 / 97.5 % quantiles are 0.84 and 0.95.
    counts = np.array([[1, 0, 0]] * 90 + [[0, 1, 0]] * 10)
    lo, hi = rate_intervals(counts, n_resamples=4000)["precision"]
    assert 0.83 <= lo <= 0.85 and 0.95 <= hi <= 0.96
    assert rate_intervals(counts, n_resamples=4000) == rate_intervals(counts, n_resamples=4000)
    assert rate_intervals(counts)["recall"] == (1.0, 1.0)  # no FN anywhere


def test_pickable_intervals_count_frames_like_score_results():
    boxes = np.array([[10, 10, 50, 80], [200, 30, 240, 100]], float)
    points = np.array([[[33, 16]], [[220, 33]]], float)
    gt = Instances(boxes, np.array([0, 0]), None, points, np.ones((2, 1), bool))
    empty = Instances(np.zeros((0, 4)), np.zeros(0, int))
    # the sample result matches both bunches of gt (2 TP); on an empty frame its two targets
    # are false positives (2 FP): per-frame counts [[2, 0, 0], [0, 2, 0]]
    ci = pickable_intervals([single_point_result()] * 2, [gt, empty])
    assert ci == rate_intervals(np.array([[2, 0, 0], [0, 2, 0]]))
    assert ci["precision"] == (0.0, 1.0)
    with pytest.raises(ShapeError, match="2 results for 1 ground-truth frames"):
        pickable_intervals([single_point_result()] * 2, [gt])
