"""``pickpoint calibrate simulate``: the calibration chain on synthetic data against exact truth.

Seed 002 §2.3 gives no accuracy figures for its calibration; this is how pickpoint measures its
own. Per repetition (``seed``):

1. **Intrinsics** - ``views`` board images rendered with a known camera
   (:data:`~.board_views.DEFAULT_TRUE_INTRINSICS`, lens distortion, image noise) from poses an arm
   would take (:func:`~.board_views.sample_camera_poses`), calibrated by
   :func:`~.intrinsics.calibrate_intrinsics`; errors of fx, fy (%), cx, cy (px) and the RMS
   reprojection (px).
2. **Hand-eye, board poses exact** - ``pairs`` robot poses with robot noise (0.5 mm / 0.1° per
   axis by default) and exact board poses (:func:`~.synthetic_poses.synthetic_hand_eye_pairs`);
   every OpenCV method; the error of ``T_gripper_camera`` (degrees, mm). This isolates the
   solvers.
3. **Hand-eye, from images** - the same motion, but each board pose comes from a rendered image
   through detection and ``solvePnP`` with the intrinsics calibrated in step 1: the whole chain a
   user runs. Poses whose board leaves the image are not recorded (an operator would not record
   them); the generator draws more until ``pairs`` are in view (:mod:`.arm_views`).
4. **Nine-point** - nine points touched with 0.5 mm tool noise and seen with 0.3 px / 1 mm
   camera noise at one observation pose with the same robot noise
   (:func:`~.synthetic_poses.synthetic_nine_points`).

The report is ``table.md`` (mean and max over repetitions, with the bars), ``records.json``
(every repetition), and ``command.txt``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.robot.calibration.arm_views import arm_views
from pickpoint.robot.calibration.board import DEFAULT_BOARD, CircleBoard
from pickpoint.robot.calibration.board_views import (
    DEFAULT_TRUE_INTRINSICS,
    render_view,
    sample_camera_poses,
)
from pickpoint.robot.calibration.hand_eye import (
    HAND_EYE_METHODS,
    compare_transforms,
    solve_hand_eye,
)
from pickpoint.robot.calibration.hand_eye_run import consensus_method
from pickpoint.robot.calibration.intrinsics import board_pose, calibrate_intrinsics, detect_board
from pickpoint.robot.calibration.nine_point import nine_point_hand_eye
from pickpoint.robot.calibration.synthetic_poses import synthetic_nine_points

__all__ = ["BARS", "SimulationReport", "run_simulation", "simulate_once"]

#: Row name of the solution ``pickpoint calibrate hand-eye`` keeps (:func:`consensus_method`).
CHOSEN = "chosen (consensus)"

#: The accuracy bars this report is held to (docs/calibration.md, "Accuracy on synthetic data").
BARS = {
    "focal_pct": 0.5,
    "principal_px": 1.0,
    "rms_px": 0.3,
    "rotation_deg": 0.3,
    "translation_mm": 2.0,
}


def _intrinsics_errors(calib, truth) -> dict[str, float]:
    i = calib.intrinsics
    return {
        "fx_pct": 100 * abs(i.fx - truth.fx) / truth.fx,
        "fy_pct": 100 * abs(i.fy - truth.fy) / truth.fy,
        "cx_px": abs(i.cx - truth.cx),
        "cy_px": abs(i.cy - truth.cy),
        "rms_px": float(calib.rms_px),
        "views_used": len(calib.used_views),
    }


def _all_methods(G: np.ndarray, C: np.ndarray, X: np.ndarray) -> dict[str, Any]:
    """Errors of every OpenCV method and of the one ``calibrate hand-eye`` keeps."""
    solutions = {m: solve_hand_eye(G, C, m).T_gripper_camera for m in HAND_EYE_METHODS}
    solutions[CHOSEN] = solutions[consensus_method(solutions)]
    out = {}
    for m, T in solutions.items():
        rot, trans = compare_transforms(T, X)
        out[m] = {"rotation_deg": rot, "translation_mm": trans}
    return out


def simulate_once(
    seed: int,
    views: int = 30,
    pairs: int = 15,
    board: CircleBoard = DEFAULT_BOARD,
    robot_noise_mm: float = 0.5,
    robot_noise_deg: float = 0.1,
    noise_sigma: float = 2.0,
) -> dict[str, Any]:
    """One repetition of the four studies; returns a JSON-safe record of the errors."""
    truth = DEFAULT_TRUE_INTRINSICS
    rng = np.random.default_rng(seed)
    poses = sample_camera_poses(board, views, rng, intrinsics=truth)
    images = [
        (f"view_{k:03d}", render_view(board, truth, T, rng, noise_sigma=noise_sigma))
        for k, T in enumerate(poses)
    ]
    calib = calibrate_intrinsics(images, board)
    record: dict[str, Any] = {"seed": seed, "intrinsics": _intrinsics_errors(calib, truth)}

    arm = arm_views(pairs, seed + 1000, board, truth, robot_noise_mm=robot_noise_mm,
                    robot_noise_deg=robot_noise_deg, noise_sigma=noise_sigma)  # fmt: skip
    G, X = arm.T_base_gripper, arm.T_gripper_camera_true
    record["hand_eye_exact"] = _all_methods(G, arm.T_camera_board_true, X)

    found, Tcb = [], []
    for k, img in enumerate(arm.images):
        centres = detect_board(img, board)
        if centres is not None:
            found.append(k)
            Tcb.append(board_pose(centres, board, calib.intrinsics))
    images_rec: dict[str, Any] = {"pairs": pairs, "board_found": len(found)}
    images_rec.update(_all_methods(G[found], np.stack(Tcb), X))
    record["hand_eye_images"] = images_rec

    nine = synthetic_nine_points(
        rng=seed + 2000, robot_noise_mm=robot_noise_mm, robot_noise_deg=robot_noise_deg
    )
    res = nine_point_hand_eye(nine.points_base, nine.points_camera, nine.T_base_gripper_obs)
    rot, trans = compare_transforms(res.T_gripper_camera, nine.T_gripper_camera_true)
    record["nine_point"] = {
        "rotation_deg": rot,
        "translation_mm": trans,
        "fit_rms_mm": float(res.translation_rms_mm),
    }
    return record


@dataclass
class SimulationReport:
    """Records of every repetition, summarised against :data:`BARS`."""

    records: list[dict[str, Any]]
    settings: dict[str, Any] = field(default_factory=dict)

    def _values(self, *keys: str) -> np.ndarray:
        out = []
        for r in self.records:
            v: Any = r
            for k in keys:
                v = v[k]
            out.append(float(v))
        return np.array(out)

    def rows(self) -> list[dict[str, Any]]:
        """One row per quantity: mean, max, bar, met (the max over repetitions within it)."""
        rows = []
        intr = [
            ("fx_pct", "focal_pct", "fx error (%)"),
            ("fy_pct", "focal_pct", "fy error (%)"),
            ("cx_px", "principal_px", "cx error (px)"),
            ("cy_px", "principal_px", "cy error (px)"),
            ("rms_px", "rms_px", "RMS reprojection (px)"),
        ]
        for key, bar, label in intr:
            v = self._values("intrinsics", key)
            rows.append(
                _row("intrinsics, 30 views" if key == "fx_pct" else "", label, v, BARS[bar])
            )
        studies = [
            ("hand_eye_exact", "hand-eye, board poses exact"),
            ("hand_eye_images", "hand-eye, board poses from images"),
        ]
        for study, title in studies:
            for m in (*HAND_EYE_METHODS, CHOSEN):
                for q, bar, label in (
                    ("rotation_deg", "rotation_deg", "rotation (deg)"),
                    ("translation_mm", "translation_mm", "translation (mm)"),
                ):
                    v = self._values(study, m, q)
                    rows.append(_row(f"{title}: {m}", label, v, BARS[bar]))
        for q, bar, label in (
            ("rotation_deg", "rotation_deg", "rotation (deg)"),
            ("translation_mm", "translation_mm", "translation (mm)"),
        ):
            rows.append(_row("nine-point", label, self._values("nine_point", q), BARS[bar]))
        return rows

    @property
    def all_met(self) -> bool:
        return all(r["met"] for r in self.rows())

    def to_markdown(self) -> str:
        s = self.settings
        lines = [
            "# Calibration accuracy on synthetic data (seed 002 §2.3)",
            "",
            f"{len(self.records)} repetitions (seeds {s.get('seeds')}); {s.get('views')} "
            f"intrinsics views, {s.get('pairs')} hand-eye pose pairs, robot noise "
            f"{s.get('robot_noise_mm')} mm / {s.get('robot_noise_deg')} deg per axis, image "
            f"noise sigma {s.get('noise_sigma')} grey levels. A bar is met when the worst "
            "repetition is within it.",
            "",
            "| study | quantity | mean | max | bar | met |",
            "|---|---|---|---|---|---|",
        ]
        for r in self.rows():
            lines.append(
                f"| {r['study']} | {r['quantity']} | {r['mean']:.3f} | "
                f"{r['max']:.3f} | ≤ {r['bar']:g} | {'yes' if r['met'] else 'no'} |"
            )
        return "\n".join(lines) + "\n"

    def summary(self) -> str:
        met = sum(r["met"] for r in self.rows())
        return f"{met} of {len(self.rows())} bars met over {len(self.records)} repetitions"


def _row(study: str, quantity: str, values: np.ndarray, bar: float) -> dict[str, Any]:
    return {
        "study": study,
        "quantity": quantity,
        "mean": float(values.mean()),
        "max": float(values.max()),
        "bar": bar,
        "met": bool(values.max() <= bar),
    }


def run_simulation(
    out_dir: str | Path | None,
    seeds: int = 10,
    views: int = 30,
    pairs: int = 15,
    quiet: bool = False,
    **kwargs: Any,
) -> SimulationReport:
    """Run :func:`simulate_once` for seeds ``0 .. seeds-1``; write the report to ``out_dir``."""
    from pickpoint.errors import ConfigError

    if seeds < 1 or views < 10 or pairs < 3:  # views: calibrate_intrinsics' min_views
        raise ConfigError(
            f"simulate needs --seeds >= 1, --views >= 10 (the intrinsics need 10 views) and "
            f"--pairs >= 3, got {seeds}, {views}, {pairs}"
        )
    records = []
    for s in range(seeds):
        records.append(simulate_once(s, views=views, pairs=pairs, **kwargs))
        if not quiet:
            print(f"  repetition {s + 1}/{seeds} done", file=sys.stderr, flush=True)
    settings = {
        "seeds": f"0..{seeds - 1}",
        "views": views,
        "pairs": pairs,
        "robot_noise_mm": kwargs.get("robot_noise_mm", 0.5),
        "robot_noise_deg": kwargs.get("robot_noise_deg", 0.1),
        "noise_sigma": kwargs.get("noise_sigma", 2.0),
    }
    report = SimulationReport(records, settings)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.md").write_text(report.to_markdown())
        (out / "records.json").write_text(
            json.dumps({"settings": settings, "rows": report.rows(), "records": records}, indent=2)
            + "\n"
        )
        (out / "command.txt").write_text(
            f"pickpoint calibrate simulate --out {out_dir} --seeds {seeds} --views {views} "
            f"--pairs {pairs}\n"
        )
    return report
