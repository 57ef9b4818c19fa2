"""Exact-truth hand-eye data: robot poses, board poses and touched points (seed 002 §2.3).

Seed 002 §2.3 mounts the RGB-D camera on the cobot's end (eye-in-hand), lays a circle board on
the ground or the AGV platform, and moves the camera "to different viewing angles and
distances". :func:`synthetic_hand_eye_pairs` builds such a calibration motion with known
``T_gripper_camera`` and ``T_base_board``; :func:`synthetic_nine_points` builds the data of the
section's "9-point method" (:mod:`pickpoint.robot.calibration.nine_point`). Both add noise of a
stated size to what a real cell would measure, so tests and the accuracy bars of
``docs/hand-eye.md`` can compare an estimate with the truth.

Noise model (docs/hand-eye.md, docs/decisions.md): ``*_noise_mm`` and
``*_noise_deg`` are the standard deviations **per axis** of a translation offset and of a
rotation vector; robot pose noise is applied in the base frame (translation) and the gripper frame
(rotation), camera noise in the camera frame. Units: metres, radians inside; mm/degrees only in the
noise arguments. Randomness comes only from ``rng`` (a seed or a ``numpy.random.Generator``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from pickpoint.rgbd.camera import Intrinsics

__all__ = [
    "DEFAULT_INTRINSICS",
    "DEFAULT_T_BASE_BOARD",
    "DEFAULT_T_GRIPPER_CAMERA",
    "SyntheticHandEye",
    "SyntheticNinePoint",
    "make_transform",
    "synthetic_hand_eye_pairs",
    "synthetic_nine_points",
]


def make_transform(rotvec: np.ndarray | list[float], t: np.ndarray | list[float]) -> np.ndarray:
    """(4, 4) rigid transform from a rotation vector (rad) and a translation (m)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.asarray(rotvec, dtype=np.float64)).as_matrix()
    T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T


#: A realistic eye-in-hand mount: the camera 8.3 cm off the flange (3.5 cm sideways, 6.5 cm
#: across, 4 cm along the tool axis), turned 90° about the tool axis and tilted a few degrees.
DEFAULT_T_GRIPPER_CAMERA = make_transform([0.05, -0.04, np.pi / 2], [0.035, -0.065, 0.04])
#: The board on the AGV platform 0.5 m in front of the base, 5 cm below it, face up (the board
#: frame's z points into the board, as OpenCV's board frames do, so z_board = -z_base), yawed 10°.
DEFAULT_T_BASE_BOARD = make_transform([0.0, 0.0, 0.0], [0.5, 0.05, -0.05]) @ make_transform(
    Rotation.from_euler("xz", [180.0, 10.0], degrees=True).as_rotvec(), [0.0, 0.0, 0.0]
)


#: Middle of a 0.2 m x 0.15 m board in its own frame (whose origin is a corner), metres.
_BOARD_CENTRE = np.array([0.1, 0.075, 0.0])


def _generator(rng: np.random.Generator | int) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _noise(rng: np.random.Generator, mm: float, deg: float) -> np.ndarray:
    """Random (4, 4) with per-axis translation sigma ``mm`` and rotation-vector sigma ``deg``."""
    rv = np.deg2rad(deg) * rng.standard_normal(3) if deg > 0 else np.zeros(3)
    t = 1e-3 * mm * rng.standard_normal(3) if mm > 0 else np.zeros(3)
    return make_transform(rv, t)


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray, roll_rad: float) -> np.ndarray:
    """T_base_camera of an optical frame (z forward, y down) at ``eye`` looking at ``target``."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)  # image right; y = z x x points image-down, away from ``up``
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1) @ Rotation.from_rotvec([0, 0, roll_rad]).as_matrix()
    T[:3, 3] = eye
    return T


@dataclass(frozen=True)
class SyntheticHandEye:
    """One synthetic eye-in-hand calibration run.

    Attributes:
        names: view names ``view_000``, ``view_001``, ... (image file stems).
        T_base_gripper: (n, 4, 4) robot poses as the robot reports them (with robot noise).
        T_base_gripper_true: (n, 4, 4) the poses the flange really had.
        T_camera_board: (n, 4, 4) board poses as the camera measures them (exact unless camera
            noise was asked for).
        T_camera_board_true: (n, 4, 4) exact board poses in the camera.
        T_gripper_camera_true: (4, 4) the true hand-eye transform.
        T_base_board_true: (4, 4) the true board pose in the base.
    """

    names: list[str]
    T_base_gripper: np.ndarray
    T_base_gripper_true: np.ndarray
    T_camera_board: np.ndarray
    T_camera_board_true: np.ndarray
    T_gripper_camera_true: np.ndarray
    T_base_board_true: np.ndarray


def synthetic_hand_eye_pairs(
    n: int = 15,
    rng: np.random.Generator | int = 0,
    T_gripper_camera_true: np.ndarray | None = None,
    T_base_board_true: np.ndarray | None = None,
    robot_noise_mm: float = 0.5,
    robot_noise_deg: float = 0.1,
    camera_noise_mm: float = 0.0,
    camera_noise_deg: float = 0.0,
    distance_m: tuple[float, float] = (0.25, 0.6),
    max_tilt_deg: float = 40.0,
    max_roll_deg: float = 60.0,
) -> SyntheticHandEye:
    """A calibration motion: ``n`` camera poses around a fixed board, with exact truth.

    Each view puts the camera ``distance_m`` from a point within 3 cm of the board centre, tilted
    up to ``max_tilt_deg`` from the board normal in a random direction and rolled up to
    ``max_roll_deg`` about its optical axis; so relative motions rotate by tens of degrees about
    varied axes, as a real calibration motion should (docs/hand-eye.md, "Recording").

    Args:
        n: number of views (>= 1).
        rng: seed or generator; the only source of randomness.
        T_gripper_camera_true: (4, 4) hand-eye truth; default :data:`DEFAULT_T_GRIPPER_CAMERA`.
        T_base_board_true: (4, 4) board pose; default :data:`DEFAULT_T_BASE_BOARD`.
        robot_noise_mm, robot_noise_deg: per-axis sigma of the reported robot poses' error.
        camera_noise_mm, camera_noise_deg: per-axis sigma of the measured board poses' error.
        distance_m: (min, max) camera-to-board distance, metres.
        max_tilt_deg, max_roll_deg: bounds of the viewing directions.

    Returns:
        A :class:`SyntheticHandEye`.

    Example:
        >>> data = synthetic_hand_eye_pairs(15, rng=0)
        >>> data.T_base_gripper.shape, data.names[3]
        ((15, 4, 4), 'view_003')
    """
    gen = _generator(rng)
    X = DEFAULT_T_GRIPPER_CAMERA if T_gripper_camera_true is None else T_gripper_camera_true
    W = DEFAULT_T_BASE_BOARD if T_base_board_true is None else T_base_board_true
    X, W = np.asarray(X, dtype=np.float64), np.asarray(W, dtype=np.float64)
    normal = -W[:3, 2]  # the board's front side (its z points into the board)
    side = W[:3, 0]
    centre = W[:3, :3] @ _BOARD_CENTRE + W[:3, 3]
    gripper, gripper_true, board, board_true = [], [], [], []
    for _ in range(n):
        tilt = np.deg2rad(max_tilt_deg) * np.sqrt(gen.uniform(0.05, 1.0))
        azimuth = gen.uniform(0.0, 2.0 * np.pi)
        axis = Rotation.from_rotvec(normal * azimuth).apply(side)
        direction = Rotation.from_rotvec(axis * tilt).apply(normal)
        target = centre + W[:3, :3] @ np.r_[gen.uniform(-0.03, 0.03, 2), 0.0]
        eye = target + gen.uniform(*distance_m) * direction
        roll = np.deg2rad(gen.uniform(-max_roll_deg, max_roll_deg))
        T_base_camera = _look_at(eye, target, up=-side, roll_rad=roll)
        G = T_base_camera @ np.linalg.inv(X)
        C = np.linalg.inv(T_base_camera) @ W
        gripper_true.append(G)
        board_true.append(C)
        G_obs = _noise(gen, robot_noise_mm, 0.0) @ G @ _noise(gen, 0.0, robot_noise_deg)
        gripper.append(G_obs)
        board.append(_noise(gen, camera_noise_mm, camera_noise_deg) @ C)
    return SyntheticHandEye(
        names=[f"view_{i:03d}" for i in range(n)],
        T_base_gripper=np.array(gripper).reshape(n, 4, 4),
        T_base_gripper_true=np.array(gripper_true).reshape(n, 4, 4),
        T_camera_board=np.array(board).reshape(n, 4, 4),
        T_camera_board_true=np.array(board_true).reshape(n, 4, 4),
        T_gripper_camera_true=X.copy(),
        T_base_board_true=W.copy(),
    )


#: Camera of the synthetic nine-point data (a 640x480 RGB-D camera, about 56° x 44° field).
DEFAULT_INTRINSICS = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)


@dataclass(frozen=True)
class SyntheticNinePoint:
    """Synthetic data of the nine-point method (one observation pose, touched points).

    Attributes:
        names: point names ``p1`` ... ``pn``.
        points_base_true: (n, 3) true points in the base frame, metres.
        points_base: (n, 3) where the robot's tool tip reported them (touch noise).
        points_camera_true: (n, 3) true points in the camera at the observation pose.
        points_camera: (n, 3) back-projected from ``pixels`` and ``depths_m`` (camera noise).
        pixels: (n, 2) observed pixel centres (u, v), pixel noise included.
        depths_m: (n,) observed depths along the optical axis, depth noise included.
        intrinsics: the camera the pixels belong to.
        T_base_gripper_obs: (4, 4) reported observation pose (robot noise).
        T_base_gripper_obs_true: (4, 4) true observation pose.
        T_gripper_camera_true: (4, 4) true hand-eye transform.
    """

    names: list[str]
    points_base_true: np.ndarray
    points_base: np.ndarray
    points_camera_true: np.ndarray
    points_camera: np.ndarray
    pixels: np.ndarray
    depths_m: np.ndarray
    intrinsics: Intrinsics
    T_base_gripper_obs: np.ndarray
    T_base_gripper_obs_true: np.ndarray
    T_gripper_camera_true: np.ndarray

    @property
    def T_base_camera_true(self) -> np.ndarray:  # noqa: N802 - T_<to>_<from> naming
        """(4, 4) true camera pose at the observation pose."""
        return self.T_base_gripper_obs_true @ self.T_gripper_camera_true


def synthetic_nine_points(
    rng: np.random.Generator | int = 0,
    grid: int = 3,
    spacing_m: float = 0.15,
    height_m: float = 0.5,
    T_gripper_camera_true: np.ndarray | None = None,
    T_base_board_true: np.ndarray | None = None,
    touch_noise_mm: float = 0.5,
    depth_noise_mm: float = 1.0,
    pixel_noise_px: float = 0.3,
    robot_noise_mm: float = 0.5,
    robot_noise_deg: float = 0.1,
    intrinsics: Intrinsics | None = None,
) -> SyntheticNinePoint:
    """A ``grid`` x ``grid`` set of points on the board, touched by the tool and seen by the camera.

    The camera looks straight down at the grid centre from ``height_m`` (rolled by a random
    angle), which fixes ``T_base_gripper_obs``; the points lie ``spacing_m`` apart on the board
    plane. The robot reports each touched point with per-axis noise ``touch_noise_mm``; the camera
    sees each at a pixel with per-axis noise ``pixel_noise_px`` and a depth with noise
    ``depth_noise_mm``, back-projected to ``points_camera``; the observation pose carries robot
    noise as in :func:`synthetic_hand_eye_pairs`.

    Example:
        >>> data = synthetic_nine_points(rng=0)
        >>> data.points_base.shape, data.names[0]
        ((9, 3), 'p1')
    """
    from pickpoint.rgbd.geometry import back_project, project, transform_points

    gen = _generator(rng)
    X = DEFAULT_T_GRIPPER_CAMERA if T_gripper_camera_true is None else T_gripper_camera_true
    W = DEFAULT_T_BASE_BOARD if T_base_board_true is None else T_base_board_true
    X, W = np.asarray(X, dtype=np.float64), np.asarray(W, dtype=np.float64)
    K = DEFAULT_INTRINSICS if intrinsics is None else intrinsics
    offsets = (np.arange(grid) - (grid - 1) / 2.0) * spacing_m
    gx, gy = np.meshgrid(offsets, offsets)
    local = np.stack([gx.ravel(), gy.ravel(), np.zeros(grid * grid)], axis=1) + _BOARD_CENTRE
    pts_base = transform_points(W, local)
    centre = pts_base.mean(axis=0)
    eye = centre - height_m * W[:3, 2]
    roll = gen.uniform(-np.pi, np.pi)
    T_base_camera = _look_at(eye, centre, up=-W[:3, 0], roll_rad=roll)
    G = T_base_camera @ np.linalg.inv(X)
    pts_cam = transform_points(np.linalg.inv(T_base_camera), pts_base)
    uv = project(pts_cam, K) + pixel_noise_px * gen.standard_normal((len(pts_cam), 2))
    depth = pts_cam[:, 2] + 1e-3 * depth_noise_mm * gen.standard_normal(len(pts_cam))
    touched = pts_base + 1e-3 * touch_noise_mm * gen.standard_normal(pts_base.shape)
    G_obs = _noise(gen, robot_noise_mm, 0.0) @ G @ _noise(gen, 0.0, robot_noise_deg)
    return SyntheticNinePoint(
        names=[f"p{i + 1}" for i in range(len(pts_base))],
        points_base_true=pts_base,
        points_base=touched,
        points_camera_true=pts_cam,
        points_camera=back_project(uv, depth, K),
        pixels=uv,
        depths_m=depth,
        intrinsics=K,
        T_base_gripper_obs=G_obs,
        T_base_gripper_obs_true=G,
        T_gripper_camera_true=X.copy(),
    )
