import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


def separation(a, b):
    """Chebyshev distance between the pixels of two rectangles, minus 1 (merge_patches' docs)."""
    dx = max(0, b[0] - a[2] + 1, a[0] - b[2] + 1)
    dy = max(0, b[1] - a[3] + 1, a[1] - b[3] + 1)
    return max(dx, dy) - 1


@pytest.mark.parametrize("gap", range(6))
@pytest.mark.parametrize("direction", [(1, 0), (0, 1), (1, 1), (-1, 1), (1, -1)])
def test_merge_is_exact_for_every_gap(gap, direction):
    """Patches exactly ``gap`` apart merge, ``gap + 1`` apart do not; diagonals included."""
    a = np.array([40, 40, 50, 50])
    for sep, merged in ((gap, True), (gap + 1, False)):
        shift = np.array(direction) * (10 + sep)  # 10 px patches: sep empty pixels between
        b = a + np.r_[shift, shift]
        assert separation(a, b) == sep
        out = merge_patches(np.stack([a, b]), (120, 120), gap=gap)
        assert (len(out) == 1) is merged, (gap, direction, sep, out.tolist())


def test_merge_separation_is_the_larger_axis_gap():
    """Offset diagonally by (gap, gap - 1): the separation is gap, so it merges at gap only."""
    a = np.array([0, 0, 10, 10])
    b = np.array([13, 12, 20, 20])  # 3 empty columns, 2 empty rows: separation 3
    assert separation(a, b) == 3
    assert len(merge_patches(np.stack([a, b]), (32, 32), gap=2)) == 2
    assert merge_patches(np.stack([a, b]), (32, 32), gap=3).tolist() == [[0, 0, 20, 20]]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 50), st.integers(0, 50), st.integers(1, 12), st.integers(1, 12)),
        min_size=1,
        max_size=7,
    ),
    st.integers(0, 6),
)
def test_merge_equals_single_linkage_on_separation(rects, gap):
    patches = np.array([(x, y, x + w, y + h) for x, y, w, h in rects])
    n = len(patches)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if separation(patches[i], patches[j]) <= gap:
                parent[find(i)] = find(j)
    groups = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(patches[i])
    expected = sorted(
        (min(p[0] for p in g), min(p[1] for p in g), max(p[2] for p in g), max(p[3] for p in g))
        for g in groups.values()
    )
    got = sorted(map(tuple, merge_patches(patches, (64, 64), gap=gap).tolist()))
    assert got == expected


def test_merge_refuses_patches_outside_the_image():
    with pytest.raises(
        ShapeError, match=r"patch \[90, 0, 110, 10\] is empty or outside the 100x50"
    ):
        merge_patches(np.array([[0, 0, 10, 10], [90, 0, 110, 10]]), (100, 50))
    with pytest.raises(ShapeError, match="empty or outside"):
        merge_patches(np.array([[5, 5, 5, 9]]), (100, 50))
