"""The two-finger gripper's shape, shared by the clearance planner and the simulator.

One description of the parallel gripper of seed 002 §2.4 (two fingers closing along the TCP x
axis, approach along z) so that :mod:`pickpoint.robot.harvest.clearance` checks the same boxes
that :mod:`pickpoint.robot.sim.mujoco_world` builds. Metres, in the TCP frame of
:mod:`pickpoint.robot.harvest.interfaces` (origin midway between the finger pads' centres).

* **Pads**: one box per finger, ``pad_half_m = (thickness, width, length) / 2``, centred at
  ``z = pad_z_m``; the inner face of each pad lies at ``x = +-opening / 2``.
* **Palm**: one box of half sizes ``palm_half_m`` centred at ``(0, 0, palm_z_m)``, behind the
  pads; it does not move with the fingers.

The default is our model of a small parallel gripper (75 mm fingers, 80 mm stroke): seed 002
names the gripper type and its force sensors but not its dimensions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pickpoint.errors import ConfigError

__all__ = ["DEFAULT_GRIPPER", "GripperGeometry"]


@dataclass(frozen=True)
class GripperGeometry:
    """Box model of a parallel two-finger gripper (module docstring), metres.

    Attributes:
        pad_half_m: (x thickness, y width, z length) half sizes of one finger pad.
        pad_z_m: z of the pad centres in the TCP frame.
        palm_half_m: (x, y, z) half sizes of the palm box.
        palm_z_m: z of the palm centre in the TCP frame.
        max_width_m: the widest opening between the pad faces.
    """

    pad_half_m: tuple[float, float, float] = (0.004, 0.010, 0.0375)
    pad_z_m: float = -0.0225
    palm_half_m: tuple[float, float, float] = (0.05, 0.015, 0.006)
    palm_z_m: float = -0.066
    max_width_m: float = 0.08

    def __post_init__(self) -> None:
        for name in ("pad_half_m", "palm_half_m"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)) or not np.all(v > 0):
                raise ConfigError(f"GripperGeometry.{name} must be 3 half sizes > 0 m, got {v}")
        if not 0.0 < self.max_width_m < 0.5:
            raise ConfigError(
                f"GripperGeometry.max_width_m must be in (0, 0.5) m, got {self.max_width_m!r}"
            )

    def pad_boxes(self, opening_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """The two pads at ``opening_m`` as ``(centre (3,), half sizes (3,))`` in the TCP
        frame (left pad first, at +x)."""
        px = self.pad_half_m[0]
        half = np.asarray(self.pad_half_m, dtype=np.float64)
        x = opening_m / 2 + px
        return [
            (np.array([x, 0.0, self.pad_z_m]), half),
            (np.array([-x, 0.0, self.pad_z_m]), half),
        ]

    def palm_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The palm as ``(centre (3,), half sizes (3,))`` in the TCP frame."""
        return np.array([0.0, 0.0, self.palm_z_m]), np.asarray(self.palm_half_m, dtype=float)


#: The gripper of the simulator and the default of the clearance planner.
DEFAULT_GRIPPER = GripperGeometry()
