"""Augmentations move keypoints exactly with the pixels."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pickpoint.data.augment import (
    Sample,
    affine,
    augment_x5,
    augment_x7,
    brightness,
    gaussian_noise,
    hflip,
    occlusion,
)
from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.errors import DTypeError, ShapeError

H, W = 96, 128


def _blob_sample(x: float, y: float) -> Sample:
    """A Gaussian blob centred at label point (x, y) (corner-origin), in colour and depth."""
    u, v = x - 0.5, y - 0.5
    yy, xx = np.mgrid[0:H, 0:W]
    g = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 2.5**2))
    col = np.repeat((g * 250).astype(np.uint8)[..., None], 3, axis=2)
    col[..., 2] = np.arange(W, dtype=np.uint8)[None, :]  # asymmetric channel content
    depth = (500 + g * 300).astype(np.uint16)
    ann = ImageAnn(
        "s.png", W, H, [ObjectAnn(0, (x - 10, y - 10, x + 10, y + 10), np.array([[x, y, 2.0]]))]
    )
    return Sample(col, depth, ann)


def _centroid(img: np.ndarray) -> tuple[float, float]:
    w = img.astype(np.float64)
    w = np.where(w > 0.2 * w.max(), w, 0)
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    return (xx * w).sum() / w.sum() + 0.5, (yy * w).sum() / w.sum() + 0.5


def test_hflip_moves_keypoints_with_pixels() -> None:
    s = _blob_sample(40.3, 30.7)
    f = hflip(s, [0])
    kx, ky, v = f.ann.objects[0].keypoints[0]
    assert (kx, ky, v) == pytest.approx((W - 40.3, 30.7, 2.0))
    cx, cy = _centroid(f.color[..., 0])
    assert abs(cx - kx) < 0.05 and abs(cy - ky) < 0.05
    dx, dy = _centroid(f.depth.astype(np.float64) - 500)
    assert abs(dx - kx) < 0.05 and abs(dy - ky) < 0.05  # depth flipped too
    np.testing.assert_array_equal(f.color, s.color[:, ::-1])
    assert f.ann.objects[0].box == pytest.approx((W - 50.3, 20.7, W - 30.3, 40.7))
    np.testing.assert_array_equal(hflip(f, [0]).color, s.color)


@pytest.mark.parametrize(
    "angle,scale,shift", [(0, 1, (7.25, -3.5)), (12, 1.1, (3, 2)), (-25, 0.9, (-4, 5))]
)
def test_affine_moves_keypoints_with_pixels(angle: float, scale: float, shift: tuple) -> None:
    s = _blob_sample(60.4, 45.2)
    m = cv2.getRotationMatrix2D(((W - 1) / 2, (H - 1) / 2), angle, scale)
    m[:, 2] += shift
    a = affine(s, m)
    kx, ky, _ = a.ann.objects[0].keypoints[0]
    cx, cy = _centroid(a.color[..., 0])
    # bilinear resampling + uint8 rounding blur the centroid by a few hundredths of a pixel;
    # a half-pixel convention slip would be off by ~0.5 px
    assert abs(cx - kx) < 0.1 and abs(cy - ky) < 0.1
    # depth uses nearest-neighbour: no invented depths
    assert set(np.unique(a.depth)) <= set(np.unique(s.depth)) | {0}


def test_photometric_changes_leave_depth_and_labels() -> None:
    s = _blob_sample(30, 30)
    rng = np.random.default_rng(0)
    for t in (brightness(s, 1.3), gaussian_noise(s, rng, 10.0)):
        np.testing.assert_array_equal(t.depth, s.depth)
        np.testing.assert_array_equal(t.ann.objects[0].keypoints, s.ann.objects[0].keypoints)
        assert not np.array_equal(t.color, s.color)
    d = gaussian_noise(s, rng, 0.0, depth_sigma_mm=3.0)
    assert 0 < np.abs(d.depth.astype(int) - s.depth).mean() < 6


def test_occlusion_marks_covered_keypoints_occluded() -> None:
    s = _blob_sample(64.5, 48.5)  # the centre of pixel (row 48, column 64)
    rng = np.random.default_rng(5)
    occluded = 0
    for _ in range(40):
        o = occlusion(s, rng, n=(1, 1), size=(0.3, 0.6))
        covered = not np.array_equal(o.color[48, 64], s.color[48, 64])
        v = o.ann.objects[0].keypoints[0, 2]
        assert v == (1 if covered else 2)
        occluded += covered
    assert 0 < occluded < 40


def test_x5_and_x7_sets() -> None:
    s = _blob_sample(50, 40)
    rng = np.random.default_rng(0)
    x5 = augment_x5(s, rng, [0])
    assert [n for n, _ in x5] == ["orig", "flip", "bright", "noise", "bright_noise"]
    x7 = augment_x7(s, rng)
    assert [n for n, _ in x7] == [
        "orig",
        "affine",
        "blur_noise",
        "occlusion",
        "bright",
        "combo1",
        "combo2",
    ]
    for _, t in x5 + x7:
        assert t.color.shape == s.color.shape and t.depth.dtype == np.uint16


def test_bad_samples() -> None:
    s = _blob_sample(10, 10)
    with pytest.raises(ShapeError, match="Sample.color"):
        Sample(s.color[..., :2], s.depth, s.ann)
    with pytest.raises(DTypeError, match="uint16"):
        Sample(s.color, s.depth.astype(np.float32), s.ann)
    with pytest.raises(ShapeError, match="Sample.depth"):
        Sample(s.color, s.depth[:-1], s.ann)
    with pytest.raises(ShapeError, match="2x3"):
        affine(s, np.eye(3))


def test_hidden_picking_point_makes_bunch_non_pickable() -> None:
    from pickpoint.data.augment import enforce_pickability

    s = _blob_sample(64.5, 48.5)
    covered = Sample(s.color, s.depth, ImageAnn("s.png", W, H, [
        ObjectAnn(0, (50, 40, 80, 60), np.array([[64.5, 48.5, 1.0]])),  # pickable, now hidden
        ObjectAnn(0, (10, 10, 30, 30), np.array([[20.0, 20.0, 2.0]])),  # still visible
        ObjectAnn(1, (90, 10, 120, 30), np.array([[0.0, 0.0, 0.0]])),  # non-pickable already
    ]))  # fmt: skip
    out = enforce_pickability(covered, (0, 1))
    assert [o.cls for o in out.ann.objects] == [1, 0, 1]
    np.testing.assert_array_equal(out.ann.objects[0].keypoints, [[0, 0, 0]])
    kept = enforce_pickability(covered, (0, 1), keep_occluded=True)
    np.testing.assert_array_equal(kept.ann.objects[0].keypoints, [[64.5, 48.5, 1.0]])
    rng = np.random.default_rng(3)
    for _, t in augment_x7(s, rng, pickable_rule=(0, 1)):
        for o in t.ann.objects:
            assert o.cls == 1 or o.keypoints[0, 2] == 2
