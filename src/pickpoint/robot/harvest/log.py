"""The harvest log: one SQLite database of harvest sessions (seed 002 §3.4; docs/harvest-log.md).

A *session* is one run of the harvest loop (seed 002 §3.4: "five runs ... each with 80 image
acquisitions"). It holds the frames perception saw, the targets found in each frame, every
picking attempt (an :class:`~pickpoint.robot.harvest.records.AttemptRecord`) and the obstacle
monitor's stops. :mod:`pickpoint.robot.harvest.report` counts a session into Table 4.

Crash guarantee: every write method is one transaction, committed before it returns (WAL
journal, ``synchronous=FULL``), so a process killed mid-session loses at most the write in
progress and the file stays a valid database. Plain SQL only (no SQLite-only types or
functions in the schema), so a server database can replace the embedded file.

Example:
    >>> import tempfile, pathlib
    >>> from pickpoint.robot.harvest.records import AttemptRecord
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "run.db"
    >>> with HarvestLog(path) as log:
    ...     sid = log.start_session("ctd", seed=0)
    ...     _ = log.add_attempt(sid, AttemptRecord(0, 1, True, None, (0.4, 0.0, 0.9), 6.5, 4.2))
    ...     log.end_session(sid)
    ...     [r.success for r in log.attempts(sid)]
    [True]
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Callable, Iterable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.robot.harvest.log_schema import (
    _ATTEMPT_COLUMNS,
    _SCHEMA,
    _TABLES,
    OBSTACLE_COMMANDS,
    SCHEMA_KIND,
    SCHEMA_VERSION,
    LoggedAttempt,
    SessionInfo,
    TargetRow,
    _finite,
    _point,
    _utc_now,
)
from pickpoint.robot.harvest.records import AttemptRecord

__all__ = [
    "OBSTACLE_COMMANDS",
    "SCHEMA_KIND",
    "SCHEMA_VERSION",
    "HarvestLog",
    "LoggedAttempt",
    "SessionInfo",
    "TargetRow",
]


class HarvestLog:
    """A harvest-session database at ``path``, created (schema and all) when missing or empty.

    Args:
        path: the ``.db`` file.
        create: make the file when it does not exist; with False a missing file is an error
            (readers such as ``pickpoint report`` must not create empty logs).
        clock: returns the current UTC time (tests pass a fixed clock).

    Raises:
        FileFormatError: the file is not an SQLite database, is one without the harvest-log
            schema, or has a newer ``schema_version`` than this pickpoint reads.
    """

    def __init__(
        self, path: str | Path, create: bool = True, clock: Callable[[], datetime] = _utc_now
    ) -> None:
        self.path = Path(path)
        self._clock = clock
        if not create and not self.path.is_file():
            raise FileFormatError(f"{self.path}: no such harvest log (expected a .db file)")
        try:
            self._conn = sqlite3.connect(self.path, isolation_level=None)
        except sqlite3.Error as exc:
            raise FileFormatError(f"{self.path}: cannot open as SQLite database ({exc})") from None
        try:
            self._open()
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            raise FileFormatError(
                f"{self.path}: not a pickpoint harvest log (expected an SQLite database; {exc})"
            ) from None
        except FileFormatError:
            self._conn.close()
            raise

    def _open(self) -> None:
        conn = self._conn
        conn.execute("PRAGMA foreign_keys=ON")
        names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not names:
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("BEGIN")
            for statement in filter(str.strip, _SCHEMA.split(";")):
                conn.execute(statement)
            conn.execute(
                "INSERT INTO schema_version (kind, version, created_utc) VALUES (?, ?, ?)",
                (SCHEMA_KIND, SCHEMA_VERSION, self._now()),
            )
            conn.execute("COMMIT")
        elif "schema_version" not in names:
            raise FileFormatError(
                f"{self.path}: an SQLite database without a schema_version table (tables: "
                f"{', '.join(sorted(names))}); expected a pickpoint harvest log"
            )
        else:
            rows = conn.execute("SELECT kind, version FROM schema_version").fetchall()
            if len(rows) != 1 or rows[0][0] != SCHEMA_KIND:
                raise FileFormatError(
                    f"{self.path}: schema_version is {rows!r}; expected one row of kind "
                    f"{SCHEMA_KIND!r}"
                )
            version = rows[0][1]
            if not isinstance(version, int) or version > SCHEMA_VERSION:
                raise FileFormatError(
                    f"{self.path}: harvest-log schema_version {version!r} is newer than this "
                    f"pickpoint reads (expected <= {SCHEMA_VERSION}); upgrade pickpoint"
                )
            missing = _TABLES - names
            if missing:
                raise FileFormatError(
                    f"{self.path}: harvest log lacks table(s) {', '.join(sorted(missing))}"
                )
            conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")

    # -- plumbing ---------------------------------------------------------------------------

    def _now(self) -> str:
        return self._clock().astimezone(UTC).isoformat(timespec="microseconds")

    def _write(self, sql: str, params: tuple) -> int:
        """One statement as one committed transaction; returns the new row id."""
        with self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            return int(self._conn.execute(sql, params).lastrowid)

    def _check_session(self, session_id: int) -> None:
        found = self._conn.execute("SELECT 1 FROM sessions WHERE id=?", (session_id,)).fetchone()
        if found is None:
            raise ConfigError(f"{self.path}: no session {session_id!r}")

    def close(self) -> None:
        """Close the connection (every write is already committed)."""
        self._conn.close()

    def __enter__(self) -> HarvestLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def integrity_check(self) -> str:
        """SQLite's ``PRAGMA integrity_check``: ``"ok"`` for an intact file."""
        return "; ".join(r[0] for r in self._conn.execute("PRAGMA integrity_check"))

    # -- writes (one transaction each) ------------------------------------------------------

    def start_session(
        self,
        method: str,
        model: str | None = None,
        seed: int | None = None,
        config: Mapping[str, Any] | None = None,
        note: str = "",
    ) -> int:
        """Open a session (one run of seed 002 §3.4 Table 4) and return its id.

        ``method`` is the perception method (``starbl``, ``ctd``, ``tmppd``, ``scm``...), ``model``
        the weights used, ``config`` any JSON-serialisable settings of the run.
        """
        if not isinstance(method, str) or not method:
            raise ConfigError(f"session method must be a non-empty name, got {method!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ConfigError(f"session seed must be an integer or None, got {seed!r}")
        try:
            config_json = json.dumps(dict(config or {}), sort_keys=True, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"session config must be JSON-serialisable: {exc}") from None
        return self._write(
            "INSERT INTO sessions (started_utc, ended_utc, method, model, seed, config_json, note)"
            " VALUES (?, NULL, ?, ?, ?, ?, ?)",
            (self._now(), method, model, seed, config_json, str(note)),
        )

    def end_session(self, session_id: int) -> None:
        """Mark a session ended now (a session never ended was cut off: it still reports)."""
        self._check_session(session_id)
        self._write("UPDATE sessions SET ended_utc=? WHERE id=?", (self._now(), session_id))

    def add_frame(
        self, session_id: int, frame_id: str, stamp: float | None = None, T_base_camera: Any = None
    ) -> int:
        """Log one perception frame; returns its row (pass it to :meth:`add_targets`).

        ``stamp`` is the frame's time in seconds (source clock), ``T_base_camera`` the 4x4
        camera pose in the base frame used for its targets (validated as a rigid motion).
        """
        self._check_session(session_id)
        stamp = None if stamp is None else _finite(stamp, "frame stamp")
        T_json = None
        if T_base_camera is not None:
            from pickpoint.rgbd.transforms import check_rigid_transform

            T = check_rigid_transform(T_base_camera, f"frame {frame_id!r}: T_base_camera")
            T_json = json.dumps(T.tolist())
        return self._write(
            "INSERT INTO frames (session_id, frame_id, stamp, T_base_camera_json)"
            " VALUES (?, ?, ?, ?)",
            (session_id, str(frame_id), stamp, T_json),
        )

    def add_targets(
        self, frame_row: int, targets: Iterable[TargetRow | Mapping[str, Any]]
    ) -> list[int]:
        """Log a frame's targets (all in one transaction); returns their rows in order.

        Each is a :class:`TargetRow` or a dict with its fields (``point_base_m`` or ``x, y, z``).
        """
        rows = [self._target_values(frame_row, i, t) for i, t in enumerate(targets)]
        if self._conn.execute("SELECT 1 FROM frames WHERE id=?", (frame_row,)).fetchone() is None:
            raise ConfigError(f"{self.path}: no frame row {frame_row!r}")
        sql = (
            "INSERT INTO targets (frame_row, target_index, kind, score, x, y, z, diameter_m)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?)"
        )
        with self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            return [int(self._conn.execute(sql, values).lastrowid) for values in rows]

    @staticmethod
    def _target_values(frame_row: int, i: int, target: Any) -> tuple:
        if isinstance(target, Mapping):
            t = dict(target)
            if "point_base_m" not in t and {"x", "y", "z"} <= t.keys():
                t["point_base_m"] = (t.pop("x"), t.pop("y"), t.pop("z"))
            try:
                target = TargetRow(**t)
            except TypeError as exc:
                fields = ", ".join(TargetRow.__annotations__)
                raise ConfigError(f"target {i}: {exc} (fields: {fields})") from None
        if not isinstance(target, TargetRow):
            raise ConfigError(f"target {i} must be a TargetRow or a dict, got {target!r}")
        if isinstance(target.target_index, bool) or not isinstance(target.target_index, int):
            raise ConfigError(f"target {i}: target_index must be an integer")
        score = _finite(target.score, f"target {i}: score", 0.0)
        if score > 1.0:
            raise ConfigError(f"target {i}: score must be in [0, 1], got {score!r}")
        x, y, z = _point(target.point_base_m, f"target {i}: point_base_m")
        d = target.diameter_m
        d = None if d is None else _finite(d, f"target {i}: diameter_m", 0.0)
        return (frame_row, target.target_index, str(target.kind), score, x, y, z, d)

    def add_attempt(
        self, session_id: int, record: AttemptRecord, target_row: int | None = None
    ) -> int:
        """Log one picking attempt; returns its row.

        Refused (ConfigError): non-finite or negative ``max_force_n``/``duration_s``, non-finite
        forces or point; a 2nd attempt without a failed 1st one on the same target, or a repeat
        of an attempt number (seed 002 §3.4: a 2nd picking only "in the case of the first
        failure"). A target is ``target_row`` when given, else ``target_id`` within the session.
        """
        if not isinstance(record, AttemptRecord):
            raise ConfigError(f"add_attempt needs an AttemptRecord, got {type(record).__name__}")
        what = f"attempt {record.attempt} on target {record.target_id}"
        force = _finite(record.max_force_n, f"{what}: max_force_n", 0.0)
        duration = _finite(record.duration_s, f"{what}: duration_s", 0.0)
        forces = [_finite(f, f"{what}: forces_n[{k}]") for k, f in enumerate(record.forces_n)]
        x, y, z = _point(record.point_base_m, f"{what}: point_base_m")
        self._check_session(session_id)
        key_sql, key = ("target_row=?", target_row) if target_row is not None else (
            "target_row IS NULL AND target_index=?", record.target_id)  # fmt: skip
        with self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            earlier = dict(
                self._conn.execute(
                    f"SELECT attempt, success FROM attempts WHERE session_id=? AND {key_sql}",
                    (session_id, key),
                ).fetchall()
            )
            if record.attempt in earlier:
                raise ConfigError(f"session {session_id}: {what} is already logged")
            if record.attempt == 2 and earlier.get(1, 1) != 0:
                raise ConfigError(
                    f"session {session_id}: {what} needs a failed 1st attempt logged before it "
                    f"(seed 002 §3.4 retries only after a failure), found {earlier or 'none'}"
                )
            cur = self._conn.execute(
                "INSERT INTO attempts (session_id, target_row, target_index, attempt, success,"
                " cause, max_force_n, duration_s, forces_json, note, x, y, z, logged_utc)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (session_id, target_row, record.target_id, record.attempt, int(record.success),
                 record.cause, force, duration, json.dumps(forces), record.note, x, y, z,
                 self._now()),
            )  # fmt: skip
            return int(cur.lastrowid)

    def add_obstacle_stop(
        self, session_id: int, command: str, zone: str, reason: str = "", stamp: float | None = None
    ) -> int:
        """Log an obstacle-monitor event (seed 002 §2.2.1): ``command`` "stop" | "slow" | "go",
        ``zone`` (e.g. "red"), ``reason`` (the monitor's line), ``stamp`` seconds or None."""
        if command not in OBSTACLE_COMMANDS:
            raise ConfigError(
                f"obstacle command must be one of {', '.join(OBSTACLE_COMMANDS)}, got {command!r}"
            )
        self._check_session(session_id)
        stamp = None if stamp is None else _finite(stamp, "obstacle stop stamp")
        return self._write(
            "INSERT INTO obstacle_stops (session_id, stamp, command, zone, reason)"
            " VALUES (?, ?, ?, ?, ?)",
            (session_id, stamp, command, str(zone), str(reason)),
        )

    # -- reads ------------------------------------------------------------------------------

    def sessions(self) -> list[SessionInfo]:
        """Every session, oldest first."""
        rows = self._conn.execute(
            "SELECT id, started_utc, ended_utc, method, model, seed, config_json, note"
            " FROM sessions ORDER BY id"
        ).fetchall()
        return [SessionInfo(*r[:6], config=json.loads(r[6]), note=r[7]) for r in rows]

    def session(self, session_id: int) -> SessionInfo:
        """One session; ConfigError naming the file when there is no such id."""
        found = {s.id: s for s in self.sessions()}
        if session_id in found:
            return found[session_id]
        ids = list(found)
        raise ConfigError(f"{self.path}: no session {session_id!r} (sessions: {ids or 'none'})")

    def attempt_rows(self, session_id: int) -> list[LoggedAttempt]:
        """A session's attempts in logging order, with their row, target row and time."""
        rows = self._conn.execute(
            f"SELECT {_ATTEMPT_COLUMNS} FROM attempts WHERE session_id=? ORDER BY id",
            (session_id,),
        ).fetchall()
        out = []
        for rid, trow, tidx, att, ok, cause, x, y, z, force, dur, forces, note, utc in rows:
            record = AttemptRecord(
                target_id=tidx, attempt=att, success=bool(ok), cause=cause,
                point_base_m=(x, y, z), max_force_n=force, duration_s=dur,
                forces_n=tuple(json.loads(forces)), note=note,
            )  # fmt: skip
            out.append(LoggedAttempt(rid, trow, utc, record))
        return out

    def attempts(self, session_id: int) -> list[AttemptRecord]:
        """A session's attempts as the :class:`AttemptRecord` objects that were logged."""
        return [a.record for a in self.attempt_rows(session_id)]

    def _dicts(self, sql: str, params: tuple) -> list[dict]:
        cur = self._conn.execute(sql, params)
        names = [d[0] for d in cur.description]
        return [dict(zip(names, row, strict=True)) for row in cur.fetchall()]

    def frames(self, session_id: int) -> list[dict]:
        """A session's frames: ``id, frame_id, stamp, T_base_camera`` (4x4 list or None)."""
        rows = self._dicts("SELECT * FROM frames WHERE session_id=? ORDER BY id", (session_id,))
        for r in rows:
            text = r.pop("T_base_camera_json")
            r["T_base_camera"] = json.loads(text) if text else None
        return rows

    def targets(self, frame_row: int) -> list[dict]:
        """A frame's targets: ``id, frame_row, target_index, kind, score, x, y, z, diameter_m``."""
        return self._dicts("SELECT * FROM targets WHERE frame_row=? ORDER BY id", (frame_row,))

    def obstacle_stops(self, session_id: int) -> list[dict]:
        """A session's obstacle events: ``id, session_id, stamp, command, zone, reason``."""
        sql = "SELECT * FROM obstacle_stops WHERE session_id=? ORDER BY id"
        return self._dicts(sql, (session_id,))
