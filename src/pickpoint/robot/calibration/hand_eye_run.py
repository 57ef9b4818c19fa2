"""``pickpoint calibrate hand-eye``: images + robot poses -> ``T_gripper_camera`` with a report.

Seed 002 §2.3 mounts the RGB-D camera on the cobot's end (eye-in-hand) and calibrates it with a
plane board of small circles seen from many arm poses. This module joins the parts:

1. every image in a folder is searched for the board (:func:`~.intrinsics.detect_board`); a view
   where it is not found is skipped and reported, never guessed;
2. the board pose in the camera, ``T_camera_board``, comes from the calibrated intrinsics
   (:func:`~.intrinsics.board_pose`, OpenCV ``solvePnP``);
3. the gripper pose of each image, ``T_base_gripper``, comes from the robot's poses file
   (:mod:`.poses`, docs/hand-eye.md), matched to the images by file stem;
4. ``T_gripper_camera`` is solved by every requested OpenCV method (:mod:`.hand_eye`) and the
   consensus method (the one closest to all the others, :func:`consensus_method`) is the result;
   every method's solution and board reprojection are kept in the report, side by side.

Outputs in the run folder: ``hand_eye.yaml`` (``T_gripper_camera`` of the chosen method, the
method, its residuals), ``report.json`` (every method, every view), ``report.md`` and
``views.csv``. ``T_base_camera = T_base_gripper · T_gripper_camera`` for a given arm pose is
written by ``pickpoint calibrate compose`` (:func:`compose_base_camera`).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import CalibrationError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.robot.calibration.board import CircleBoard
from pickpoint.robot.calibration.hand_eye import (
    HAND_EYE_METHODS,
    HandEyeResult,
    reprojection_report,
    solve_hand_eye,
)
from pickpoint.robot.calibration.intrinsics import board_pose, detect_board
from pickpoint.robot.calibration.intrinsics_report import read_images
from pickpoint.robot.calibration.poses import match_poses, read_poses

__all__ = [
    "HandEyeRun",
    "HandEyeView",
    "consensus_method",
    "solve_all_methods",
    "run_hand_eye",
]


@dataclass
class HandEyeView:
    """One image of a hand-eye run: used, or skipped with the reason."""

    name: str
    used: bool
    reason: str = ""
    T_camera_board: np.ndarray | None = None
    centres: np.ndarray | None = None


@dataclass
class HandEyeRun:
    """Every method's result on the same views, and the one chosen.

    Attributes:
        results: method name -> :class:`~.hand_eye.HandEyeResult`.
        reprojection: method name -> board reprojection report (``rms_px`` and per view).
        best: the consensus method (:func:`consensus_method`).
        views: every image, used or skipped.
    """

    results: dict[str, HandEyeResult]
    reprojection: dict[str, dict[str, Any]]
    best: str
    views: list[HandEyeView] = field(default_factory=list)

    @property
    def result(self) -> HandEyeResult:
        """The chosen method's result."""
        return self.results[self.best]

    def to_dict(self) -> dict[str, Any]:
        return {
            "best_method": self.best,
            "T_gripper_camera": self.result.T_gripper_camera.tolist(),
            "methods": {
                m: {**r.to_dict(), "reprojection": self.reprojection[m]}
                for m, r in self.results.items()
            },
            "views": [{"name": v.name, "used": v.used, "reason": v.reason} for v in self.views],
        }


def _check_methods(methods: Sequence[str]) -> list[str]:
    from pickpoint.errors import ConfigError

    methods = list(methods)
    if not methods:
        raise ConfigError(f"no hand-eye method given; choose from {', '.join(HAND_EYE_METHODS)}")
    for m in methods:
        if m not in HAND_EYE_METHODS:
            raise ConfigError(
                f"unknown hand-eye method {m!r}; choose from {', '.join(HAND_EYE_METHODS)}"
            )
    return methods


def solve_all_methods(
    T_base_gripper: np.ndarray,
    T_camera_board: np.ndarray,
    methods: Sequence[str] = HAND_EYE_METHODS,
    names: Sequence[str] | None = None,
    centres: Sequence[np.ndarray] | None = None,
    object_points: np.ndarray | None = None,
    intrinsics: Intrinsics | None = None,
) -> tuple[dict[str, HandEyeResult], dict[str, dict[str, Any]], str]:
    """Solve ``T_gripper_camera`` with each method; choose the consensus (:func:`consensus_method`).

    Args:
        T_base_gripper: (n, 4, 4) gripper poses in the base, metres.
        T_camera_board: (n, 4, 4) board poses in the camera, metres.
        methods: names from :data:`~.hand_eye.HAND_EYE_METHODS`.
        names: view names for the per-view reports.
        centres, object_points, intrinsics: detected board centres per view ((N, 2) pixels),
            the board's (N, 3) points and the camera; when given, each method's board
            reprojection through the whole chain is reported (pixels).

    Returns:
        ``(results, reprojection, best)``.
    """
    methods = _check_methods(methods)
    results: dict[str, HandEyeResult] = {}
    reprojection: dict[str, dict[str, Any]] = {}
    for m in methods:
        res = solve_hand_eye(T_base_gripper, T_camera_board, method=m, names=names)
        results[m] = res
        if centres is not None and object_points is not None and intrinsics is not None:
            reprojection[m] = reprojection_report(
                res, T_base_gripper, list(centres), object_points, intrinsics
            )
        else:
            reprojection[m] = {}
    best = consensus_method({m: r.T_gripper_camera for m, r in results.items()})
    return results, reprojection, best


def consensus_method(solutions: dict[str, np.ndarray]) -> str:
    """The method whose ``T_gripper_camera`` is closest to all the others' (the medoid).

    Distance between two solutions: rotation difference in degrees + translation difference in
    millimetres (1° weighs as 1 mm: at the 0.3-0.6 m of a calibration motion 1° moves the board
    by 5-10 mm, so rotation is, if anything, under-weighted). Why not the lowest board
    reprojection: on the synthetic motions of ``pickpoint calibrate simulate`` Andreff's joint
    linear solve often has the lowest reprojection yet a translation error 2-4x that of the
    other methods (docs/hand-eye.md, "Which method"); the medoid never chose it.
    """
    from pickpoint.robot.calibration.result import compare_transforms

    names = list(solutions)
    if len(names) <= 2:
        return names[0]

    def spread(m: str) -> float:
        return sum(sum(compare_transforms(solutions[m], solutions[o])) for o in names if o != m)

    return min(names, key=spread)


def run_hand_eye(
    images_dir: str | Path,
    poses_path: str | Path,
    intrinsics: Intrinsics,
    board: CircleBoard,
    out_dir: str | Path,
    methods: Sequence[str] = HAND_EYE_METHODS,
) -> HandEyeRun:
    """Calibrate an eye-in-hand camera from a folder of board images and the robot's poses.

    Args:
        images_dir: folder of board images; file stems are the pose names.
        poses_path: robot poses file (CSV/JSON/YAML, docs/hand-eye.md).
        intrinsics: the calibrated camera (``pickpoint calibrate intrinsics``).
        board: the circle board seen in the images.
        out_dir: run folder (created).
        methods: hand-eye methods to solve and compare.

    Raises:
        CalibrationError: image and pose names differ, images of another size than the
            intrinsics, fewer than 3 views with the board found, degenerate motion.
    """
    methods = _check_methods(methods)
    images = [(Path(name).stem, img) for name, img in read_images(images_dir)]
    poses = read_poses(poses_path)
    names = [n for n, _ in images]
    Tbg_list = match_poses(poses, names)
    views: list[HandEyeView] = []
    for name, img in images:
        h, w = img.shape[:2]
        if (w, h) != intrinsics.size:
            raise CalibrationError(
                f"{Path(images_dir) / name}: image is {w}x{h}, the intrinsics are for "
                f"{intrinsics.size[0]}x{intrinsics.size[1]}"
            )
        centres = detect_board(img, board)
        if centres is None:
            views.append(HandEyeView(name, False, "board not found"))
            continue
        views.append(HandEyeView(name, True, "", board_pose(centres, board, intrinsics), centres))
    used = [i for i, v in enumerate(views) if v.used]
    if len(used) < 3:
        skipped = [v.name for v in views if not v.used]
        raise CalibrationError(
            f"{images_dir}: the board was found in {len(used)} of {len(views)} images, hand-eye "
            f"needs at least 3 (not found in: {', '.join(skipped[:10])})"
        )
    Tbg = np.stack([np.asarray(Tbg_list[i], float) for i in used])
    Tcb = np.stack([views[i].T_camera_board for i in used])
    results, reprojection, best = solve_all_methods(
        Tbg,
        Tcb,
        methods,
        names=[views[i].name for i in used],
        centres=[views[i].centres for i in used],
        object_points=board.object_points(),
        intrinsics=intrinsics,
    )
    run = HandEyeRun(results, reprojection, best, views)
    write_hand_eye_run(run, out_dir)
    return run


def write_hand_eye_run(run: HandEyeRun, out_dir: str | Path) -> Path:
    """Write ``hand_eye.yaml``, ``report.json``, ``report.md`` and ``views.csv``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run.result.save(out / "hand_eye.yaml")
    (out / "report.json").write_text(json.dumps(run.to_dict(), indent=2) + "\n")
    (out / "report.md").write_text(hand_eye_markdown(run))
    with open(out / "views.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["name", "used", "reason"])
        for v in run.views:
            writer.writerow([v.name, int(v.used), v.reason])
    return out


def hand_eye_markdown(run: HandEyeRun) -> str:
    """The run as a Markdown report: one row per method, the chosen one marked."""
    lines = [
        "# Hand-eye calibration (eye-in-hand, seed 002 §2.3)",
        "",
        f"Views used: {sum(v.used for v in run.views)} of {len(run.views)}; chosen method: "
        f"**{run.best}** (the consensus: closest to the other methods' solutions).",
        "",
        "| method | reprojection RMS (px) | T_base_board rotation RMS (deg) | "
        "T_base_board translation RMS (mm) |",
        "|---|---|---|---|",
    ]
    for m, r in run.results.items():
        rms = run.reprojection[m].get("rms_px", float("nan"))
        mark = " (chosen)" if m == run.best else ""
        lines.append(
            f"| {m}{mark} | {rms:.3f} | {r.rotation_rms_deg:.3f} | {r.translation_rms_mm:.2f} |"
        )
    T = run.result.T_gripper_camera
    lines += ["", "T_gripper_camera (metres):", "", "```"]
    lines += ["  ".join(f"{v: .6f}" for v in row) for row in T]
    lines += ["```", ""]
    skipped = [v for v in run.views if not v.used]
    if skipped:
        lines += ["Skipped views:", ""] + [f"- {v.name}: {v.reason}" for v in skipped] + [""]
    return "\n".join(lines)


def compose_base_camera(
    T_base_gripper: np.ndarray, T_gripper_camera: np.ndarray, name: str = "T_gripper_camera"
) -> np.ndarray:
    """``T_base_camera = T_base_gripper · T_gripper_camera`` for one arm pose (both validated).

    This is the fixed ``--hand-eye`` transform ``pickpoint detect`` uses for frames taken at that
    arm pose (seed 002 §2.3-2.4: the arm stops at a viewing pose, then detects). ``name`` is
    what ``T_gripper_camera`` is called in errors (e.g. ``"hand_eye.yaml: T_gripper_camera"``).
    """
    from pickpoint.rgbd.transforms import check_rigid_transform
    from pickpoint.robot.calibration.result import T_base_camera

    return T_base_camera(T_base_gripper, check_rigid_transform(T_gripper_camera, name))
