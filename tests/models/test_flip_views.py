"""The mirror view of the second look (pickpoint.models.flip_views): known geometry, fusion."""

from __future__ import annotations

import numpy as np
import pytest

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.models.flip_views import (
    check_tta,
    fuse_views,
    mirror_candidates,
    mirrored,
    two_view_candidates,
)
from pickpoint.models.second_look import Candidates


def _cand(boxes, cls, conf, points, pconf=None):
    # Candidates casts and reshapes its fields itself
    return Candidates(boxes, cls, conf, points, np.ones(len(cls)) if pconf is None else pconf)


def test_mirror_maps_boxes_and_points_across_the_width_and_back():
    c = _cand([[10, 20, 30, 40]], [1], [0.7], [[12, 25]], [0.9])
    m = mirror_candidates(c, 100)
    np.testing.assert_allclose(m.xyxy, [[70, 20, 90, 40]])
    np.testing.assert_allclose(m.point, [[88, 25]])
    assert (m.cls.tolist(), m.conf.tolist()) == ([1], [pytest.approx(0.7)])
    back = mirror_candidates(m, 100)
    np.testing.assert_allclose(back.xyxy, c.xyxy)
    np.testing.assert_allclose(back.point, c.point)


def test_mirrored_image_is_a_contiguous_left_right_copy():
    img = np.arange(2 * 3 * 4, dtype=np.uint8).reshape(2, 3, 4)
    m = mirrored(img)
    assert m.flags["C_CONTIGUOUS"] and m[0, 0].tolist() == img[0, 2].tolist()
    with pytest.raises(ShapeError, match=r"\(H, W, C\) image, got shape \(2, 3\)"):
        mirrored(img[..., 0])


def test_fuse_averages_a_pair_and_halves_the_unpaired():
    a = _cand([[0, 0, 10, 10], [50, 50, 60, 60]], [0, 0], [0.8, 0.3], [[5, 2], [55, 52]],
              [0.6, 0.4])  # fmt: skip
    # b: the first bunch shifted by 1 px (IoU 0.82), and one only the mirror saw
    b = _cand([[1, 0, 11, 10], [80, 0, 90, 10]], [0, 0], [0.6, 0.5], [[7, 2], [85, 2]],
              [0.8, 0.2])  # fmt: skip
    f = fuse_views(a, b)
    assert len(f) == 3
    np.testing.assert_allclose(f.conf, [0.7, 0.25, 0.15], atol=1e-6)  # sorted by score
    np.testing.assert_allclose(f.xyxy[0], [0.5, 0, 10.5, 10])
    np.testing.assert_allclose(f.point[0], [6, 2])
    np.testing.assert_allclose(f.point_conf[0], 0.7, atol=1e-6)
    np.testing.assert_allclose(f.xyxy[1], [80, 0, 90, 10])  # the mirror's own, half score
    np.testing.assert_allclose(f.xyxy[2], [50, 50, 60, 60])


def test_fuse_pairs_only_the_same_class_and_enough_overlap():
    a = _cand([[0, 0, 10, 10]], [0], [0.8], [[5, 5]])
    other_class = _cand([[0, 0, 10, 10]], [1], [0.6], [[5, 5]])
    f = fuse_views(a, other_class)
    np.testing.assert_allclose(sorted(f.conf), [0.3, 0.4], atol=1e-6)
    far = _cand([[5, 0, 15, 10]], [0], [0.6], [[10, 5]])  # IoU 1/3 < 0.55
    assert len(fuse_views(a, far)) == 2
    assert len(fuse_views(a, far, iou=0.3)) == 1
    with pytest.raises(ConfigError, match=r"iou must be in \(0, 1\], got 0"):
        fuse_views(a, far, iou=0)


def test_fuse_pairs_greedily_highest_score_first():
    # two candidates of a overlap the same candidate of b: the higher-scored one gets it
    a = _cand([[0, 0, 10, 10], [0, 0, 10, 11]], [0, 0], [0.4, 0.9], [[5, 5], [5, 5]])
    b = _cand([[0, 0, 10, 10]], [0], [0.5], [[5, 5]])
    f = fuse_views(a, b)
    np.testing.assert_allclose(f.conf, [0.7, 0.2], atol=1e-6)
    np.testing.assert_allclose(f.xyxy[0], [0, 0, 10, 10.5])


def test_fuse_with_an_empty_view_halves_every_score():
    a = _cand([[0, 0, 10, 10]], [0], [0.8], [[5, 5]])
    empty = _cand(np.zeros((0, 4)), np.zeros(0), np.zeros(0), np.zeros((0, 2)))
    assert fuse_views(a, empty).conf.tolist() == [pytest.approx(0.4)]
    assert fuse_views(empty, a).conf.tolist() == [pytest.approx(0.4)]
    assert len(fuse_views(empty, empty)) == 0


class _Boxes:
    def __init__(self, xyxy, cls, conf):
        import torch

        self.xyxy, self.cls, self.conf = (torch.tensor(v, dtype=torch.float32)
                                          for v in (xyxy, cls, conf))  # fmt: skip

    def __len__(self):
        return len(self.xyxy)


class _Kps:
    def __init__(self, xy, conf):
        import torch

        self.xy = torch.tensor(xy, dtype=torch.float32)[:, None]
        self.conf = torch.tensor(conf, dtype=torch.float32)[:, None]


class _Result:
    def __init__(self, xyxy, cls, conf, kxy, kconf):
        self.boxes, self.keypoints = _Boxes(xyxy, cls, conf), _Kps(kxy, kconf)


def test_two_view_candidates_maps_the_mirror_back_before_fusing():
    # one bunch at x 10..30 of a 100-px frame: the mirror sees it at 70..90
    frame = _Result([[10, 0, 30, 20]], [0], [0.9], [[12, 4]], [0.8])
    mirror = _Result([[70, 0, 90, 20]], [0], [0.5], [[86, 4]], [0.6])
    f = two_view_candidates(frame, mirror, 100)
    assert len(f) == 1
    np.testing.assert_allclose(f.xyxy[0], [10, 0, 30, 20])
    np.testing.assert_allclose(f.point[0], [13, 4])  # mean of 12 and 100 - 86
    np.testing.assert_allclose([f.conf[0], f.point_conf[0]], [0.7, 0.7], atol=1e-6)


def test_check_tta_names_the_modes():
    assert check_tta("flip", "x") == "flip"
    with pytest.raises(ConfigError, match=r"x: tta must be one of \['none', 'flip'\], got 'rot'"):
        check_tta("rot", "x")
