import cv2
import numpy as np
import pytest

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.rgbd import (
    LabThresholds,
    depth_mask,
    lab_mask,
    merge_patches,
    rgb_to_lab,
    roi_mask,
    roi_patches,
)


def _rgb_of_lab(L, a, b):
    lab = np.array([[[L, a, b]]], np.float32)
    rgb = cv2.cvtColor(lab, cv2.COLOR_Lab2RGB)
    return np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)[0, 0]


# (L, a, b) of test patches and whether each lies inside the paper's thresholds.
PATCHES = [
    ((50, 45, 30), True),  # ripe red
    ((40, 30, 20), True),  # dark red
    ((60, 25, 40), True),  # orange-red
    ((50, -30, 30), False),  # leaf green: a out of range
    ((85, 12, 15), False),  # too bright: L out of range
    ((20, 35, 20), False),  # too dark
    ((60, 20, 58), False),  # b too high (yellow-orange)
    ((50, 40, 0), False),  # b too low
]


def test_rgb_to_lab_undoes_opencv_8bit_scaling():
    for (L, a, b), _ in PATCHES:
        got = rgb_to_lab(_rgb_of_lab(L, a, b)[None, None])[0, 0]
        np.testing.assert_allclose(got, [L, a, b], atol=1.5)


def test_lab_thresholds_select_exactly_the_patches_inside():
    img = np.zeros((20, 20 * len(PATCHES), 3), np.uint8)
    expect = np.zeros(img.shape[:2], bool)
    for i, (lab, inside) in enumerate(PATCHES):
        img[:, 20 * i : 20 * (i + 1)] = _rgb_of_lab(*lab)
        expect[:, 20 * i : 20 * (i + 1)] = inside
    np.testing.assert_array_equal(lab_mask(img), expect)


def test_depth_mask_bounds_are_inclusive():
    d = np.array([[0, 299, 300, 1000, 1001]], np.uint16)
    assert depth_mask(d).tolist() == [[False, False, True, True, False]]


def test_roi_is_intersection_then_morphology():
    img = np.zeros((40, 40, 3), np.uint8)
    img[5:35, 5:35] = _rgb_of_lab(50, 45, 30)
    depth = np.full((40, 40), 600, np.uint16)
    depth[:, 20:] = 1500  # right half beyond the working distance
    depth[10, 10] = 0  # a one-pixel hole, closed by morphology
    img[30, 2] = _rgb_of_lab(50, 45, 30)  # an isolated speck, removed by opening
    m = roi_mask(img, depth, kernel=3)
    assert m[10, 10] and not m[30, 2] and not m[:, 20:].any()
    assert m[6:34, 6:19].all()
    raw = roi_mask(img, depth, kernel=0)
    assert not raw[10, 10] and raw[30, 2]
    with pytest.raises(ShapeError, match="register"):
        roi_mask(img, depth[:, :30])


def test_patch_grid_applies_sp_threshold():
    m = np.zeros((100, 150), bool)
    m[0:3, 0:3] = True  # 9 px: below S_p = 10
    m[0:4, 60:63] = True  # 12 px: kept
    m[95:100, 140:150] = True  # 50 px in the clipped bottom-right patch
    rects = roi_patches(m, patch=50, min_pixels=10)
    assert rects.tolist() == [[50, 0, 100, 50], [100, 50, 150, 100]]
    assert roi_patches(m, patch=50, min_pixels=9).tolist()[0] == [0, 0, 50, 50]
    with pytest.raises(ConfigError):
        roi_patches(m, patch=0)


def test_merge_adjacent_and_border_patches():
    rects = np.array([[50, 50, 100, 100], [100, 50, 150, 100], [300, 300, 350, 350]])
    merged = merge_patches(rects, (400, 400), gap=0, border=0)
    assert merged.tolist() == [[50, 50, 150, 100], [300, 300, 350, 350]]
    # 40 px gap merges with gap=40 but not with gap=20.
    far = np.array([[0, 100, 50, 150], [90, 100, 140, 150]])
    assert len(merge_patches(far, (400, 400), gap=20)) == 2
    assert merge_patches(far, (400, 400), gap=40).tolist() == [[0, 100, 140, 150]]
    # Border snapping: 350 is 50 px from the edge of a 400 px image.
    assert merge_patches(rects[2:], (400, 400), border=60).tolist() == [[300, 300, 400, 400]]
    assert merge_patches(np.zeros((0, 4)), (10, 10)).shape == (0, 4)


def test_bad_thresholds():
    with pytest.raises(ConfigError, match="L"):
        LabThresholds(L=(70, 30))
    with pytest.raises(ConfigError, match="a"):
        LabThresholds(a=(0, 200))
