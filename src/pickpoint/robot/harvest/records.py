"""Records shared by the planner and the harvest log (seed 002 §2.4, §3.4 Table 4).

One :class:`AttemptRecord` per picking attempt: what the planner did to one target and how it
ended. The planner (:mod:`pickpoint.robot.harvest.planner`) produces them; the harvest log
(:mod:`pickpoint.robot.harvest.log`) stores them; a report counts them into seed 002 Table 4
(fruits with a picking action, successes on the 1st and 2nd attempt, success rate) plus the
failure causes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pickpoint.errors import ConfigError

__all__ = ["FAILURE_CAUSES", "AttemptRecord"]

#: Why an attempt failed; ``None`` in a record means it succeeded.
FAILURE_CAUSES = (
    "missed_detection",  # perception gave no target for a fruit that was there
    "unreachable",  # the pre-grasp or target pose is outside the arm's workspace
    "occluded",  # the approach line is blocked (a leaf, another fruit)
    "too_wide",  # the fruit needs a wider opening than the gripper has
    "collision",  # contact before the target during the approach
    "slip",  # the fingers lost the fruit during the twist / pull
    "force_cap",  # the grip reached the force cap without holding the fruit
    "not_detached",  # twist and pull done, the fruit is still on its pedicel
    "sensor_fault",  # the force sensor saturated or dropped out: aborted safely
    "timeout",  # a step exceeded its time limit
    "obstacle_stop",  # the obstacle monitor stopped the robot mid-attempt
)


@dataclass(frozen=True)
class AttemptRecord:
    """One picking attempt on one target.

    Attributes:
        target_id: the target's index in its perception result (stable across the two attempts:
            seed 002 §2.4 retries "with the same coordinates").
        attempt: 1 or 2.
        success: the fruit was detached and held.
        cause: one of :data:`FAILURE_CAUSES` when ``success`` is False, else None.
        point_base_m: (x, y, z) the target point in the robot base frame, metres.
        max_force_n: largest finger force measured during the attempt, newtons.
        duration_s: wall (or simulated) time of the attempt, seconds.
        forces_n: the finger-force trace of the attempt (one value per control step), newtons.
        note: free text for the log (e.g. which step timed out).
    """

    target_id: int
    attempt: int
    success: bool
    cause: str | None
    point_base_m: tuple[float, float, float]
    max_force_n: float
    duration_s: float
    forces_n: tuple[float, ...] = field(default=(), repr=False)
    note: str = ""

    def __post_init__(self) -> None:
        if self.attempt not in (1, 2):
            raise ConfigError(f"attempt must be 1 or 2, got {self.attempt!r}")
        if self.success and self.cause is not None:
            raise ConfigError(f"a successful attempt has no failure cause, got {self.cause!r}")
        if not self.success and self.cause not in FAILURE_CAUSES:
            raise ConfigError(
                f"failure cause must be one of {', '.join(FAILURE_CAUSES)}, got {self.cause!r}"
            )
