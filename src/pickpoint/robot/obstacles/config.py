"""Configuration of the forward obstacle monitor (seed 002 §2.2.1), with the sensor mount.

Seed 002 §2.2.1 fixes the zones (danger/red < 1 m, risk/yellow 1-2 m, safe/green > 2 m) and the
size below which obstacles are ignored (2 cm); §2.1.1 gives the sensor (Litemaze TOF30, colour +
640x480 depth, working distance 3 m, AGV speed capped at 1 m/s). Everything else here (mount,
corridor, thresholds, hysteresis) the paper leaves open; the defaults are pickpoint's choices,
documented in docs/obstacles.md and measured on the synthetic aisle (``aisle_scene``).

Frames: the camera optical frame (x right, y down, z forward) and the AGV frame (x forward along
the track, y left, z up, origin on the floor below the sensor). Distances are metres.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.config_files import check_known_keys, load_config_file
from pickpoint.errors import ConfigError
from pickpoint.rgbd.camera import Intrinsics

__all__ = ["ObstacleConfig", "SensorMount", "tof30_intrinsics"]

#: Largest accepted zone or range distance (m): the seed's sensor works to 3 m (§2.1.1); a value
#: above this is millimetres or centimetres written where metres are expected.
_MAX_RANGE_M = 20.0
#: Largest accepted mount height, object size, corridor or height setting (m), for the same reason.
_MAX_SIZE_M = 5.0


def tof30_intrinsics() -> Intrinsics:
    """Default forward sensor: 640x480 depth (seed 002 §2.1.1, Litemaze TOF30), fx = fy = 460 px.

    The paper gives the resolution only; 460 px is a ~70° horizontal field of view, typical of
    such ToF modules (an assumption, see docs/obstacles.md). Principal point at the centre.
    """
    return Intrinsics(460.0, 460.0, 319.5, 239.5, 640, 480)


@dataclass(frozen=True)
class SensorMount:
    """Pose of the forward sensor on the AGV.

    Attributes:
        height_m: optical centre above the floor (m).
        pitch_deg: downward tilt of the optical axis from horizontal (deg, > 0 looks down).
        roll_deg: rotation about the optical axis (deg, > 0 turns the image clockwise as seen
            from behind the sensor); 0 for a level mount.

    The default 0.35 m / 20° makes the floor visible from 0.32 m ahead with
    :func:`tof30_intrinsics` (the bottom image row looks 47.6° down) and the top row 7.6° above
    the horizon, so a standing person is seen up to 3 m.
    """

    height_m: float = 0.35
    pitch_deg: float = 20.0
    roll_deg: float = 0.0

    @property
    def R_agv_camera(self) -> np.ndarray:  # noqa: N802 - rotation named like T_<to>_<from>
        """(3, 3) float64 rotation taking camera-frame vectors into the AGV frame."""
        p, r = math.radians(self.pitch_deg), math.radians(self.roll_deg)
        # level camera: x_cam = -y_agv, y_cam = -z_agv, z_cam = x_agv; then pitch down, roll
        right = np.array([0.0, -1.0, 0.0])
        down = np.array([-math.sin(p), 0.0, -math.cos(p)])
        fwd = np.array([math.cos(p), 0.0, -math.sin(p)])
        c, s = math.cos(r), math.sin(r)
        right, down = c * right + s * down, -s * right + c * down
        return np.stack([right, down, fwd], axis=1)

    @property
    def T_agv_camera(self) -> np.ndarray:  # noqa: N802
        """(4, 4) float64 pose of the camera in the AGV frame (``T_agv_camera``)."""
        T = np.eye(4)
        T[:3, :3] = self.R_agv_camera
        T[2, 3] = self.height_m
        return T


@dataclass(frozen=True)
class ObstacleConfig:
    """Settings of :func:`~pickpoint.robot.obstacles.detect_obstacles` and the monitor.

    Attributes:
        sensor_height_m, sensor_pitch_deg, sensor_roll_deg: the mount (:class:`SensorMount`);
            the sensor's :class:`~pickpoint.rgbd.Intrinsics` are passed separately.
        min_diameter_m: obstacles smaller than this are ignored (seed 002 §2.2.1: 2 cm).
        red_m: danger zone, closer than this -> stop (seed 002 §2.2.1: 1 m).
        yellow_m: risk zone, ``red_m`` to this -> slow (seed 002 §2.2.1: 2 m); beyond is green.
        max_range_m: nothing farther is considered (seed 002 §2.1.1: TOF30 working distance 3 m).
        corridor_half_width_m: half-width of the swept corridor ahead of the AGV that counts
            (pickpoint: 0.40 m, an AGV about 0.7 m wide plus 5 cm each side).
        lateral_margin_m: components are built this far beyond the corridor, so an object
            sticking into it is measured whole; only objects reaching into the corridor count.
        min_height_m: height above the floor that is obstacle evidence from depth alone.
        colour_min_height_m: lower height accepted where the colour is also salient.
        max_height_m: points higher than this (canopy, wires) are not obstacles to the AGV.
        floor_tolerance_m: points this close to the floor plane sample the floor colours and
            the per-frame floor refit.
        refine_floor: refit the floor plane per frame (absorbs mount pitch/roll/height wobble);
            the mount's plane is used when too few floor points are seen.
        colour_threshold: Lab distance to the nearest dominant floor colour above which a
            pixel is colour-salient (Eq. 1-style threshold on a per-frame floor model).
        colour_l_weight: weight of the L difference in that distance (< 1: shading and
            shadows change L more than they change chroma).
        n_floor_colours: dominant floor/track colours estimated per frame (k-means in Lab).
        depth_noise_rel: range noise of the sensor, sigma as a fraction of depth (ToF: ~1%).
        size_tolerance_px: a component whose measured size is within this many pixel
            footprints of ``min_diameter_m`` still counts (safety first: the sensor cannot
            resolve sizes finer than about one pixel).
        min_pixels: components with fewer pixels are dropped as noise.
        min_valid_fraction: below this fraction of valid depth readings where the corridor's
            floor should be seen (up to ``yellow_m``), the sensor is blind -> stop.
        stop_release_frames: consecutive frames at a safer level before a stop is released.
        slow_release_frames: consecutive clear frames before a slow is released to go.
    """

    sensor_height_m: float = 0.35
    sensor_pitch_deg: float = 20.0
    sensor_roll_deg: float = 0.0
    min_diameter_m: float = 0.02
    red_m: float = 1.0
    yellow_m: float = 2.0
    max_range_m: float = 3.0
    corridor_half_width_m: float = 0.40
    lateral_margin_m: float = 0.15
    min_height_m: float = 0.006
    colour_min_height_m: float = 0.004
    max_height_m: float = 2.0
    floor_tolerance_m: float = 0.02
    refine_floor: bool = True
    colour_threshold: float = 14.0
    colour_l_weight: float = 0.5
    n_floor_colours: int = 3
    depth_noise_rel: float = 0.01
    size_tolerance_px: float = 1.0
    min_pixels: int = 4
    min_valid_fraction: float = 0.5
    stop_release_frames: int = 5
    slow_release_frames: int = 3

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "bool":
                if not isinstance(value, bool):
                    raise self._fail(f.name, "true or false")
            elif f.type == "int":
                if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                    raise self._fail(f.name, "an integer")
                object.__setattr__(self, f.name, int(value))
            else:
                ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
                if not ok or not math.isfinite(float(value)):
                    raise self._fail(f.name, "a finite number")
                object.__setattr__(self, f.name, float(value))
        positive = ("sensor_height_m", "min_diameter_m", "red_m", "corridor_half_width_m",
                    "min_height_m", "colour_min_height_m", "max_height_m", "floor_tolerance_m",
                    "colour_threshold", "colour_l_weight", "depth_noise_rel")  # fmt: skip
        for name in positive:
            if getattr(self, name) <= 0:
                raise self._fail(name, "> 0")
        for name in ("lateral_margin_m", "size_tolerance_px"):
            if getattr(self, name) < 0:
                raise self._fail(name, ">= 0")
        for name in [f.name for f in fields(self) if f.name.endswith("_m")]:
            limit = _MAX_RANGE_M if name in ("red_m", "yellow_m", "max_range_m") else _MAX_SIZE_M
            if getattr(self, name) > limit:
                raise self._fail(
                    name, f"<= {limit:g} m (millimetres or centimetres given where metres are?)"
                )
        if not -89.0 <= self.sensor_pitch_deg <= 89.0:
            raise self._fail("sensor_pitch_deg", "in [-89, 89] degrees")
        if not -45.0 <= self.sensor_roll_deg <= 45.0:
            raise self._fail("sensor_roll_deg", "in [-45, 45] degrees")
        if not self.red_m < self.yellow_m <= self.max_range_m:
            raise ConfigError(
                "ObstacleConfig: need red_m < yellow_m <= max_range_m, got "
                f"{self.red_m}, {self.yellow_m}, {self.max_range_m}"
            )
        if self.colour_min_height_m > self.min_height_m:
            raise self._fail("colour_min_height_m", f"<= min_height_m ({self.min_height_m})")
        if self.max_height_m <= self.min_height_m:
            raise self._fail("max_height_m", f"> min_height_m ({self.min_height_m})")
        if not 0.0 <= self.min_valid_fraction <= 1.0:
            raise self._fail("min_valid_fraction", "in [0, 1]")
        for name, lo in (("n_floor_colours", 1), ("min_pixels", 1), ("stop_release_frames", 1),
                         ("slow_release_frames", 1)):  # fmt: skip
            if getattr(self, name) < lo:
                raise self._fail(name, f">= {lo}")

    def _fail(self, name: str, expected: str) -> ConfigError:
        value = getattr(self, name)
        return ConfigError(f"ObstacleConfig.{name} must be {expected}, got {value!r}")

    @property
    def mount(self) -> SensorMount:
        """The sensor mount these settings describe."""
        return SensorMount(self.sensor_height_m, self.sensor_pitch_deg, self.sensor_roll_deg)

    def zone_of(self, distance_m: float) -> str:
        """``"red"`` (< ``red_m``), ``"yellow"`` (< ``yellow_m``), ``"green"`` (<= range) or
        ``"none"`` (beyond ``max_range_m``) for a forward distance in metres."""
        if distance_m < self.red_m:
            return "red"
        if distance_m < self.yellow_m:
            return "yellow"
        return "green" if distance_m <= self.max_range_m else "none"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ObstacleConfig:
        """Build from a mapping of field names (parsed YAML); unknown keys and bad values raise
        :class:`ConfigError` naming the field."""
        return cls(**check_known_keys(cls, data))

    @classmethod
    def load(cls, path: str | Path) -> ObstacleConfig:
        """Read a YAML (or JSON) file of :class:`ObstacleConfig` fields; errors name the file."""
        return load_config_file(path, cls.from_dict, "obstacle config file", "red_m: 1.0")
