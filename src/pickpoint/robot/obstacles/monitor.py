"""The obstacle monitor: one stop/slow/go command per forward frame (seed 002 §2.2.1).

Seed 002 §2.2.1: "If an obstacle of a diameter greater than a given size (2 cm) is detected in
the red or yellow zone, the robot immediately stops or slows down, respectively. Otherwise, it
continues moving at the current speed." Per frame the raw level is the most severe zone of the
counted obstacles (:func:`~pickpoint.robot.obstacles.detect.detect_obstacles`): red -> stop,
yellow -> slow, none or green -> go. On top, pickpoint adds:

- **Blind state.** A frame with too few valid depth readings where the corridor's floor should
  be seen (``valid_fraction < min_valid_fraction``) is "stop", reason "sensor blind" - never go.
- **Hysteresis.** Escalation (go -> slow -> stop) is immediate, in the frame that sees it.
  De-escalation waits: a stop is released after ``stop_release_frames`` consecutive frames
  whose raw level is below stop, a slow after ``slow_release_frames`` consecutive go frames;
  the level then drops to the most severe raw level among those frames. So a zone flickering
  between two levels over consecutive frames holds the more severe one.
"""

from __future__ import annotations

import numbers
import time
from dataclasses import dataclass, field

import numpy as np

from pickpoint.errors import ConfigError, DTypeError, ShapeError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.robot.obstacles.config import ObstacleConfig
from pickpoint.robot.obstacles.detect import (
    Obstacle,
    ObstacleDetection,
    check_frame,
    detect_obstacles,
)

__all__ = ["COMMANDS", "ObstacleDecision", "ObstacleMonitor"]

COMMANDS = ("go", "slow", "stop")  #: commands by severity
_ZONE_LEVEL = {"red": 2, "yellow": 1, "green": 0}


@dataclass(frozen=True)
class ObstacleDecision:
    """What the AGV should do after one frame.

    Attributes:
        command: "stop" | "slow" | "go", after hysteresis.
        zone: the most severe zone of this frame's obstacles ("red" | "yellow" | "green"),
            "none" without obstacles, "unknown" when blind.
        reason: one line for the log and the operator (what caused or holds the command).
        obstacles: this frame's counted obstacles, nearest first.
        blind: the depth frame had too few valid readings.
        latency_s: wall time of :meth:`ObstacleMonitor.update` for this frame (s).
        raw_command: this frame's command before hysteresis.
        timestamp: the frame's capture time as given to ``update`` (s), or None.
    """

    command: str
    zone: str
    reason: str
    obstacles: tuple[Obstacle, ...]
    blind: bool
    latency_s: float
    raw_command: str = "go"
    timestamp: float | None = None
    valid_fraction: float = field(default=1.0, repr=False)


class ObstacleMonitor:
    """Stateful stop/slow/go monitor for the AGV's forward sensor.

    Args:
        config: :class:`ObstacleConfig` (defaults from seed 002 §2.2.1).
        intrinsics: the sensor's intrinsics; every frame must be this size.

    Example:
        >>> from pickpoint.robot.obstacles import render_aisle, tof30_intrinsics
        >>> monitor = ObstacleMonitor(ObstacleConfig(), tof30_intrinsics())
        >>> color, depth, truth = render_aisle(np.random.default_rng(0))
        >>> monitor.update(color, depth).command in ("stop", "slow", "go")
        True
    """

    def __init__(self, config: ObstacleConfig | None, intrinsics: Intrinsics) -> None:
        if config is not None and not isinstance(config, ObstacleConfig):
            raise ConfigError(f"config must be an ObstacleConfig, got {type(config).__name__}")
        if not isinstance(intrinsics, Intrinsics):
            raise ShapeError(
                f"intrinsics must be pickpoint.rgbd.Intrinsics, got {type(intrinsics).__name__}"
            )
        self.config = config or ObstacleConfig()
        self.intrinsics = intrinsics
        self.last_detection: ObstacleDetection | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the history: the next frame's raw level is taken as is."""
        self._level = 0
        self._held: list[int] = []
        self.last_detection = None

    @property
    def command(self) -> str:
        """The current command ("go" before the first frame)."""
        return COMMANDS[self._level]

    def update(
        self, color: np.ndarray, depth_mm: np.ndarray, timestamp: float | None = None
    ) -> ObstacleDecision:
        """Process one registered frame: (H, W, 3) uint8 RGB and (H, W) uint16 mm depth.

        Raises:
            ShapeError, DTypeError: wrong shapes or dtypes, colour/depth or intrinsics size
                mismatch (nothing is guessed; the monitor's state is unchanged).
        """
        t0 = time.perf_counter()
        check_frame(color, depth_mm, self.intrinsics)
        if timestamp is not None:
            if isinstance(timestamp, bool) or not isinstance(timestamp, numbers.Real):
                raise DTypeError(
                    f"timestamp must be a number of seconds or None, got {timestamp!r}"
                )
            timestamp = float(timestamp)
        det = detect_obstacles(color, depth_mm, self.intrinsics, self.config)
        self.last_detection = det
        if det.blind:
            raw, zone = 2, "unknown"
            cause = (
                f"sensor blind: {100 * det.valid_fraction:.0f}% valid depth where the corridor "
                f"floor should be seen (need {100 * self.config.min_valid_fraction:.0f}%)"
            )
        else:
            raw = max((_ZONE_LEVEL[o.zone] for o in det.obstacles), default=0)
            zone = "none"
            if det.obstacles:
                worst = max(det.obstacles, key=lambda o: (_ZONE_LEVEL[o.zone], -o.distance_m))
                zone = worst.zone
                cause = (
                    f"obstacle {100 * worst.diameter_m:.0f} cm at {worst.distance_m:.2f} m "
                    f"({worst.zone} zone)"
                )
            else:
                cause = "corridor clear"
        reason = self._step(raw, cause)
        return ObstacleDecision(
            command=COMMANDS[self._level],
            zone=zone,
            reason=reason,
            obstacles=det.obstacles,
            blind=det.blind,
            latency_s=time.perf_counter() - t0,
            raw_command=COMMANDS[raw],
            timestamp=timestamp,
            valid_fraction=det.valid_fraction,
        )

    def _step(self, raw: int, cause: str) -> str:
        """Apply the hysteresis rule (module docstring) to this frame's raw level."""
        if raw >= self._level:
            self._level, self._held = raw, []
            return cause
        self._held.append(raw)
        need = (
            self.config.stop_release_frames if self._level == 2 else self.config.slow_release_frames
        )
        if len(self._held) >= need:
            old = COMMANDS[self._level]
            self._level, self._held = max(self._held), []
            return f"{cause}; {old} released after {need} frames"
        return f"{cause}; holding {COMMANDS[self._level]} ({len(self._held)}/{need} frames)"
