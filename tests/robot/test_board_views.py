"""Synthetic board views: poses like an arm's, a renderer with exact truth, reproducible sets."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from pickpoint.errors import ConfigError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.robot.calibration.board import DEFAULT_BOARD, CircleBoard
from pickpoint.robot.calibration.board_views import (
    DEFAULT_TRUE_INTRINSICS,
    render_view,
    sample_camera_poses,
    write_view_set,
)
from pickpoint.robot.calibration.intrinsics import detect_board

TRUE = DEFAULT_TRUE_INTRINSICS


def project(board: CircleBoard, intr: Intrinsics, T: np.ndarray, dist: bool = True) -> np.ndarray:
    d = np.array(intr.distortion) if dist else np.zeros(5)
    rvec = cv2.Rodrigues(T[:3, :3])[0]
    return cv2.projectPoints(board.object_points(), rvec, T[:3, 3], intr.K, d)[0].reshape(-1, 2)


def fronto_parallel(board: CircleBoard, distance: float) -> np.ndarray:
    """Board centred on the optical axis, rows along image x, ``distance`` metres away."""
    ew, eh = board.pattern_extent_m
    T = np.eye(4)
    T[:3, 3] = [-ew / 2, -eh / 2, distance]
    return T


def test_default_true_intrinsics_are_a_realistic_640x480_camera():
    assert TRUE.size == (640, 480)
    assert TRUE.fx == pytest.approx(615, abs=1) and TRUE.fy == pytest.approx(615, abs=1)
    assert (TRUE.cx, TRUE.cy) == (322.4, 238.9)
    assert TRUE.distortion[:2] == (0.08, -0.15) and TRUE.distortion[4] == 0.0


@pytest.mark.parametrize(
    "board",
    [
        DEFAULT_BOARD,
        CircleBoard(rows=6, cols=8, spacing_m=0.02, diameter_m=0.008, asymmetric=False),
    ],
    ids=["asymmetric", "symmetric"],
)
def test_object_point_order_is_find_circles_grid_order(board):
    """Fronto-parallel view: OpenCV's detected centres are the projected object points."""
    T = fronto_parallel(board, 0.4)
    img = render_view(board, TRUE, T, rng=np.random.default_rng(1))
    centres = detect_board(img, board)
    assert centres is not None
    err = np.linalg.norm(centres - project(board, TRUE, T), axis=1)
    assert err.max() < 0.3


def test_renderer_applies_the_lens_distortion():
    """Board near an image corner: centres follow the distorted, not the pinhole projection."""
    strong = Intrinsics(600, 600, 320, 240, 640, 480, (-0.25, 0.08, 0.0, 0.0, 0.0))
    T = fronto_parallel(DEFAULT_BOARD, 0.55)
    T[:2, 3] += [-0.17, -0.11]  # board towards the top-left corner
    img = render_view(DEFAULT_BOARD, strong, T, rng=np.random.default_rng(2), supersample=2)
    centres = detect_board(img, DEFAULT_BOARD)
    assert centres is not None
    with_dist = np.linalg.norm(centres - project(DEFAULT_BOARD, strong, T), axis=1)
    pinhole = np.linalg.norm(centres - project(DEFAULT_BOARD, strong, T, dist=False), axis=1)
    assert with_dist.max() < 0.3
    assert pinhole.max() > 5.0


def test_render_image_levels_noise_light_and_blur():
    T = fronto_parallel(DEFAULT_BOARD, 0.4)
    clean = render_view(DEFAULT_BOARD, TRUE, T, rng=np.random.default_rng(0), noise_sigma=0.0)
    assert clean.shape == (480, 640, 3) and clean.dtype == np.uint8
    # paper between circles at the image centre: 0.86/0.85/0.82 reflectance x 255
    paper = project(DEFAULT_BOARD, TRUE, T)[[0, 1]].mean(0)  # between two circles of a row
    u, v = np.round(paper).astype(int)
    np.testing.assert_allclose(clean[v, u], [219, 217, 209], atol=2)
    noisy = render_view(DEFAULT_BOARD, TRUE, T, rng=np.random.default_rng(0), noise_sigma=2.0)
    diff = noisy.astype(float) - clean
    assert diff.std() == pytest.approx(2.0, rel=0.1)  # same rng state: same clutter, + noise
    lit = render_view(
        DEFAULT_BOARD, TRUE, T, rng=np.random.default_rng(0), noise_sigma=0, light_gradient=0.3
    )
    assert np.abs(lit.astype(float) - clean).max() > 30
    blurred = render_view(
        DEFAULT_BOARD, TRUE, T, rng=np.random.default_rng(0), noise_sigma=0, blur_sigma_px=1.5
    )
    row = int(round(project(DEFAULT_BOARD, TRUE, T)[5, 1]))  # through a row of circles
    sharp_edge = np.abs(np.diff(clean[row, :, 0].astype(float))).max()
    assert np.abs(np.diff(blurred[row, :, 0].astype(float))).max() < 0.7 * sharp_edge
    with pytest.raises(ConfigError, match="noise_sigma"):
        render_view(DEFAULT_BOARD, TRUE, T, noise_sigma=-1.0)
    with pytest.raises(ConfigError, match="supersample"):
        render_view(DEFAULT_BOARD, TRUE, T, supersample=0)


def test_poses_look_like_an_arm_and_cover_the_image():
    rng = np.random.default_rng(0)
    poses = sample_camera_poses(DEFAULT_BOARD, 30, rng)
    assert len(poses) == 30
    cells = np.zeros((6, 8), bool)
    tilts, dists = [], []
    ew, eh = DEFAULT_BOARD.pattern_extent_m
    for T in poses:
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        uv = project(DEFAULT_BOARD, TRUE, T)
        assert np.all(uv >= 0) and np.all(uv <= [639, 479])
        cells[(uv[:, 1] * 6 / 480).astype(int), (uv[:, 0] * 8 / 640).astype(int)] = True
        centre = T[:3, :3] @ [ew / 2, eh / 2, 0] + T[:3, 3]
        dists.append(np.linalg.norm(centre))
        tilts.append(np.degrees(np.arccos(abs(T[2, 2]))))
        assert T[2, 2] > 0  # board z points away from the camera: its printed side is seen
    assert cells.mean() >= 0.9 and cells[[0, 0, -1, -1], [0, -1, 0, -1]].sum() >= 3
    assert 0.22 < min(dists) and max(dists) < 0.75 and max(dists) - min(dists) > 0.2
    assert max(tilts) > 30
    again = sample_camera_poses(DEFAULT_BOARD, 30, np.random.default_rng(0))
    assert all(np.array_equal(a, b) for a, b in zip(poses, again, strict=True))


def test_poses_refuse_a_board_that_cannot_fit():
    with pytest.raises(ConfigError, match="no camera pose with the whole"):
        sample_camera_poses(
            DEFAULT_BOARD, 1, np.random.default_rng(0), distance_m=(0.06, 0.07), max_tries=50
        )
    with pytest.raises(ConfigError, match="tilt_deg"):
        sample_camera_poses(DEFAULT_BOARD, 1, np.random.default_rng(0), tilt_deg=(40, 10))


def test_view_set_is_reproducible_and_holds_the_truth(tmp_path):
    a = write_view_set(tmp_path / "a", DEFAULT_BOARD, n=2, seed=7, supersample=2)
    b = write_view_set(tmp_path / "b", DEFAULT_BOARD, n=2, seed=7, supersample=2)
    c = write_view_set(tmp_path / "c", DEFAULT_BOARD, n=2, seed=8, supersample=2)
    names = sorted(p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file())
    assert names == ["board.yaml", "images/view_000.png", "images/view_001.png", "truth.json"]
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "images/view_000.png").read_bytes() != (c / "images/view_000.png").read_bytes()
    with pytest.raises(ConfigError, match=r"already holds 1 other files \(view_001\.png\)"):
        write_view_set(a, DEFAULT_BOARD, n=1, seed=7)  # a smaller set would mix two runs
    truth = json.loads((a / "truth.json").read_text())
    assert Intrinsics.from_dict(truth["intrinsics"]) == TRUE
    assert truth["render"]["seed"] == 7 and truth["render"]["supersample"] == 2
    assert CircleBoard.load(a / "board.yaml") == DEFAULT_BOARD
    T = np.array(truth["views"]["view_001"]["T_camera_board"])
    bgr = cv2.imread(str(a / "images/view_001.png"))
    centres = detect_board(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), DEFAULT_BOARD)
    assert centres is not None
    assert np.linalg.norm(centres - project(DEFAULT_BOARD, TRUE, T), axis=1).max() < 0.3
