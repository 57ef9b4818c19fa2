"""Harvest-order strategies: which pickable target the arm goes for first.

Each strategy takes the candidates' data and returns the candidate indices in picking order.
``nearest`` (default) picks the closest point to the camera first, the natural choice for an
eye-in-hand camera that moves towards its target; ``top_down`` picks the highest point in the
base frame first (fruit falling from a cut does not hit bunches still to pick); ``left_to_right``
sweeps the image.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["STRATEGIES", "order_targets"]


def _nearest(xyz_cam: np.ndarray, xyz_base: np.ndarray, pick_xy: np.ndarray) -> np.ndarray:
    return np.argsort(np.linalg.norm(xyz_cam, axis=1), kind="stable")


def _top_down(xyz_cam: np.ndarray, xyz_base: np.ndarray, pick_xy: np.ndarray) -> np.ndarray:
    return np.argsort(-xyz_base[:, 2], kind="stable")  # base z up: highest first


def _left_to_right(xyz_cam: np.ndarray, xyz_base: np.ndarray, pick_xy: np.ndarray) -> np.ndarray:
    return np.argsort(pick_xy[:, 0], kind="stable")


#: name -> ``f(xyz_camera (K, 3), xyz_base (K, 3), pick_xy (K, 2)) -> (K,) order``.
STRATEGIES: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]] = {
    "nearest": _nearest,
    "top_down": _top_down,
    "left_to_right": _left_to_right,
}


def order_targets(
    candidates: np.ndarray,
    xyz_cam: np.ndarray,
    xyz_base: np.ndarray,
    pick_xy: np.ndarray,
    strategy: str = "nearest",
) -> np.ndarray:
    """Harvest order for N targets: (N,) int64, 0..k-1 on ``candidates`` (bool), -1 elsewhere."""
    order = np.full(candidates.shape[0], -1, dtype=np.int64)
    idx = np.flatnonzero(candidates)
    if idx.size:
        ranked = STRATEGIES[strategy](xyz_cam[idx], xyz_base[idx], pick_xy[idx])
        order[idx[ranked]] = np.arange(idx.size)
    return order
