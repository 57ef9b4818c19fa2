"""How many observation poses would the nine-point method need? (docs/hand-eye.md, Accuracy)

Seed 002 §2.3's nine-point method observes the touched points from one arm pose, so that pose's
robot error (0.1° per axis) enters ``T_gripper_camera`` whole. This script averages the
nine-point solution over k observation poses (rotations with ``Rotation.mean``, translations
arithmetically) at the default synthetic noise and prints mean and max errors over 40
repetitions. Run: ``.venv/bin/python scripts/nine_point_poses.py``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from pickpoint.robot.calibration.hand_eye import compare_transforms
from pickpoint.robot.calibration.nine_point import nine_point_hand_eye
from pickpoint.robot.calibration.synthetic_poses import synthetic_nine_points


def main(repetitions: int = 40) -> None:
    print("| observation poses | rotation mean / max (deg) | translation mean / max (mm) |")
    print("|---|---|---|")
    for k in (1, 2, 4, 6):
        rot, trans = [], []
        for s in range(repetitions):
            solutions = []
            for j in range(k):
                d = synthetic_nine_points(rng=1000 * s + j)
                res = nine_point_hand_eye(d.points_base, d.points_camera, d.T_base_gripper_obs)
                solutions.append(res.T_gripper_camera)
            Xs = np.array(solutions)
            X = np.eye(4)
            X[:3, :3] = Rotation.from_matrix(Xs[:, :3, :3]).mean().as_matrix()
            X[:3, 3] = Xs[:, :3, 3].mean(axis=0)
            r, t = compare_transforms(X, d.T_gripper_camera_true)
            rot.append(r)
            trans.append(t)
        print(f"| {k} | {np.mean(rot):.3f} / {np.max(rot):.3f} | "
              f"{np.mean(trans):.2f} / {np.max(trans):.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
