"""The harvest log's schema, row types and value checks (docs/harvest-log.md).

Kept apart from :class:`~pickpoint.robot.harvest.log.HarvestLog` so the database class reads on
its own; everything here is re-exported by :mod:`pickpoint.robot.harvest.log`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from pickpoint.errors import ConfigError
from pickpoint.robot.harvest.records import AttemptRecord

#: Written in ``schema_version.kind``: tells a harvest log from another database's table.
SCHEMA_KIND = "pickpoint-harvest-log"
#: Version of the schema below; a file with a larger one was written by a newer pickpoint.
SCHEMA_VERSION = 1
#: Commands an obstacle stop may record (the monitor's, :data:`obstacles.monitor.COMMANDS`).
OBSTACLE_COMMANDS = ("go", "slow", "stop")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS schema_version (
    kind TEXT NOT NULL, version INTEGER NOT NULL, created_utc TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
    id INTEGER PRIMARY KEY, started_utc TEXT NOT NULL, ended_utc TEXT, method TEXT NOT NULL,
    model TEXT, seed INTEGER, config_json TEXT NOT NULL, note TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS frames (
    id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id),
    frame_id TEXT NOT NULL, stamp REAL, T_base_camera_json TEXT);
CREATE TABLE IF NOT EXISTS targets (
    id INTEGER PRIMARY KEY, frame_row INTEGER NOT NULL REFERENCES frames(id),
    target_index INTEGER NOT NULL, kind TEXT NOT NULL, score REAL NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL, diameter_m REAL);
CREATE TABLE IF NOT EXISTS attempts (
    id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id),
    target_row INTEGER REFERENCES targets(id), target_index INTEGER NOT NULL,
    attempt INTEGER NOT NULL, success INTEGER NOT NULL, cause TEXT, max_force_n REAL NOT NULL,
    duration_s REAL NOT NULL, forces_json TEXT NOT NULL, note TEXT NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL, logged_utc TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS obstacle_stops (
    id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id),
    stamp REAL, command TEXT NOT NULL, zone TEXT NOT NULL, reason TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS attempts_by_session ON attempts(session_id);
CREATE INDEX IF NOT EXISTS frames_by_session ON frames(session_id);
"""
_TABLES = {"schema_version", "sessions", "frames", "targets", "attempts", "obstacle_stops"}
_ATTEMPT_COLUMNS = (
    "id, target_row, target_index, attempt, success, cause, x, y, z, max_force_n, duration_s,"
    " forces_json, note, logged_utc"
)


@dataclass(frozen=True)
class TargetRow:
    """One target of one frame as logged: ``kind`` (e.g. "fruit", "bunch"), detection ``score``
    in [0, 1], ``point_base_m`` (x, y, z) in the robot base frame (m), ``diameter_m`` or None."""

    target_index: int
    kind: str
    score: float
    point_base_m: tuple[float, float, float]
    diameter_m: float | None = None


@dataclass(frozen=True)
class SessionInfo:
    """One row of ``sessions`` (times are ISO 8601 UTC text; ``ended_utc`` None while open)."""

    id: int
    started_utc: str
    ended_utc: str | None
    method: str
    model: str | None
    seed: int | None
    config: dict
    note: str


@dataclass(frozen=True)
class LoggedAttempt:
    """An attempt as stored: its row ``id``, ``target_row`` (or None), when it was logged."""

    id: int
    target_row: int | None
    logged_utc: str
    record: AttemptRecord


def _utc_now() -> datetime:
    return datetime.now(UTC)


def _finite(value: Any, field: str, minimum: float | None = None) -> float:
    """``value`` as a finite float (``>= minimum`` when given); ConfigError naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{field} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{field} must be finite, got {value!r} (log a sensor dropout as "
                          "cause 'sensor_fault' with the readings that were finite)")  # fmt: skip
    if minimum is not None and value < minimum:
        raise ConfigError(f"{field} must be >= {minimum:g}, got {value!r}")
    return value


def _point(value: Any, field: str) -> tuple[float, float, float]:
    if not isinstance(value, tuple | list) or len(value) != 3:
        raise ConfigError(f"{field} must be (x, y, z) in metres, got {value!r}")
    x, y, z = (_finite(v, f"{field}[{i}]") for i, v in enumerate(value))
    return x, y, z
