"""Synthetic eye-in-hand recordings: board images along an arm motion, with the robot's poses.

What a user records for seed 002 §2.3 (an arm moving the camera over a fixed board) is a folder
of images and a poses file; this module renders exactly that from a known truth, so
``pickpoint calibrate intrinsics`` and ``hand-eye`` can be run, and checked, on it:

* the motion and the robot's noisy poses come from
  :func:`~.synthetic_poses.synthetic_hand_eye_pairs` (the true ``T_gripper_camera`` and
  ``T_base_board``);
* each image is rendered by :func:`~.board_views.render_view` with the true camera;
* poses whose board leaves the image are not recorded (an operator would not record them): the
  generator draws further poses until ``n`` are in view.

Layout written by :func:`write_arm_view_set`: ``images/view_000.png`` ..., ``poses.csv`` (the
robot's reported poses, docs/hand-eye.md), ``board.yaml``, ``rig.yaml`` (the true camera) and
``truth.json`` (true intrinsics, ``T_gripper_camera``, ``T_base_board``, per-view true
``T_base_gripper`` and ``T_camera_board``, noise levels).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.rgbd.camera import CameraRig, Intrinsics
from pickpoint.robot.calibration.board import DEFAULT_BOARD, CircleBoard
from pickpoint.robot.calibration.board_views import DEFAULT_TRUE_INTRINSICS, render_view
from pickpoint.robot.calibration.synthetic_poses import synthetic_hand_eye_pairs

__all__ = ["ArmViews", "arm_views", "board_in_view", "board_shift", "write_arm_view_set"]

#: Board-frame centre the synthetic motion aims at (:mod:`.synthetic_poses`), metres.
_SYNTH_BOARD_CENTRE = np.array([0.1, 0.075, 0.0])


def board_shift(board: CircleBoard) -> np.ndarray:
    """(4, 4) ``T_synth_board``: the rendered board's frame in the synthetic motion's board
    frame, so that the arm aims at the middle of ``board``'s circle pattern."""
    w, h = board.pattern_extent_m
    S = np.eye(4)
    S[:3, 3] = _SYNTH_BOARD_CENTRE - np.array([w / 2, h / 2, 0.0])
    return S


def board_in_view(
    board: CircleBoard, intrinsics: Intrinsics, T_camera_board: np.ndarray, border_px: float = 8.0
) -> bool:
    """True when the printed board faces the camera and its four corners project inside the
    image by ``border_px`` (through the lens distortion)."""
    import cv2

    w, h = board.size_m
    pad = board.diameter_m / 2 + board.margin_m
    x0, y0, x1, y1 = -pad, -pad, w - pad, h - pad
    corners = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], np.float64)
    R, t = T_camera_board[:3, :3], T_camera_board[:3, 3]
    if np.any((corners @ R.T + t)[:, 2] <= 0.05) or (R[:, 2] @ t) <= 0:
        return False  # behind the camera, or the board seen from its back
    dist = np.asarray(intrinsics.distortion, np.float64)
    uv, _ = cv2.projectPoints(corners, cv2.Rodrigues(R)[0], t, intrinsics.K, dist)
    uv = uv.reshape(-1, 2)
    W, H = intrinsics.size
    return bool(np.all((uv >= border_px) & (uv <= np.array([W, H]) - 1 - border_px)))


@dataclass
class ArmViews:
    """``n`` recorded views of an arm motion.

    Attributes:
        names: ``view_000`` ...
        images: (H, W, 3) uint8 RGB per view.
        T_base_gripper: (n, 4, 4) poses as the robot reports them (robot noise), metres.
        T_base_gripper_true, T_camera_board_true: (n, 4, 4) exact poses; ``T_camera_board_true``
            is in ``board``'s own frame (the one :meth:`CircleBoard.object_points` uses).
        T_gripper_camera_true, T_base_board_true: (4, 4) the truth to recover.
        intrinsics: the true camera.
    """

    names: list[str]
    images: list[np.ndarray]
    T_base_gripper: np.ndarray
    T_base_gripper_true: np.ndarray
    T_camera_board_true: np.ndarray
    T_gripper_camera_true: np.ndarray
    T_base_board_true: np.ndarray
    intrinsics: Intrinsics


def arm_views(
    n: int = 15,
    seed: int = 0,
    board: CircleBoard = DEFAULT_BOARD,
    intrinsics: Intrinsics = DEFAULT_TRUE_INTRINSICS,
    robot_noise_mm: float = 0.5,
    robot_noise_deg: float = 0.1,
    noise_sigma: float = 2.0,
    render: bool = True,
) -> ArmViews:
    """Render ``n`` in-view board images along a synthetic calibration motion.

    Args:
        n: views to record (>= 1).
        seed: the one seed of the motion, the robot noise and the image noise.
        board, intrinsics: the truth seen.
        robot_noise_mm, robot_noise_deg: per-axis sigma of the robot's reported pose error.
        noise_sigma: image noise, grey levels.
        render: False skips the images (poses only).
    """
    from pickpoint.errors import ConfigError

    if n < 1:
        raise ConfigError(f"arm views: n must be >= 1, got {n}")
    data = synthetic_hand_eye_pairs(
        8 * n, rng=seed, robot_noise_mm=robot_noise_mm, robot_noise_deg=robot_noise_deg
    )
    S = board_shift(board)
    Tcb = data.T_camera_board_true @ S
    keep = [k for k in range(len(Tcb)) if board_in_view(board, intrinsics, Tcb[k])][:n]
    if len(keep) < n:
        raise ConfigError(
            f"arm views: only {len(keep)} of {8 * n} sampled poses keep the board in view; "
            "use a larger image or a smaller board"
        )
    rng = np.random.default_rng(seed + 7919)
    images = [render_view(board, intrinsics, Tcb[k], rng, noise_sigma=noise_sigma)
              for k in keep] if render else []  # fmt: skip
    return ArmViews(
        names=[f"view_{i:03d}" for i in range(n)],
        images=images,
        T_base_gripper=data.T_base_gripper[keep],
        T_base_gripper_true=data.T_base_gripper_true[keep],
        T_camera_board_true=Tcb[keep],
        T_gripper_camera_true=data.T_gripper_camera_true,
        T_base_board_true=data.T_base_board_true @ S,
        intrinsics=intrinsics,
    )


def write_arm_view_set(
    folder: str | Path, n: int = 15, seed: int = 0, board: CircleBoard = DEFAULT_BOARD, **kw: Any
) -> Path:
    """Write :func:`arm_views` as a recording a user would make (layout in the module doc)."""
    import cv2

    from pickpoint.files import mark_incomplete
    from pickpoint.robot.calibration.poses import write_poses

    folder = Path(folder)
    marker = mark_incomplete(folder, f"pickpoint synthetic arm recording, seed {seed}")
    views = arm_views(n, seed, board, **kw)
    (folder / "images").mkdir(parents=True, exist_ok=True)
    for name, img in zip(views.names, views.images, strict=True):
        cv2.imwrite(str(folder / "images" / f"{name}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    write_poses(folder / "poses.csv", dict(zip(views.names, views.T_base_gripper, strict=True)))
    board.save(folder / "board.yaml")
    CameraRig.from_intrinsics(views.intrinsics).save(folder / "rig.yaml")
    truth = {
        "intrinsics": views.intrinsics.to_dict(),
        "T_gripper_camera": views.T_gripper_camera_true.tolist(),
        "T_base_board": views.T_base_board_true.tolist(),
        "noise": {k: kw.get(k, d) for k, d in (("robot_noise_mm", 0.5),
                  ("robot_noise_deg", 0.1), ("noise_sigma", 2.0))},
        "views": {
            name: {"T_base_gripper": G.tolist(), "T_camera_board": C.tolist()}
            for name, G, C in zip(views.names, views.T_base_gripper_true,
                                  views.T_camera_board_true, strict=True)
        },
    }  # fmt: skip
    (folder / "truth.json").write_text(json.dumps(truth, indent=2) + "\n", encoding="utf-8")
    marker.unlink()
    return folder
