"""The harvest log (docs/harvest-log.md): schema, round trips, refusals, the crash guarantee."""

from __future__ import annotations

import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
from datetime import UTC, datetime

import pytest

from pickpoint.errors import CalibrationError, ConfigError, FileFormatError, PickpointError
from pickpoint.robot.harvest.log import SCHEMA_VERSION, HarvestLog, TargetRow
from pickpoint.robot.harvest.records import AttemptRecord


def _rec(target=0, attempt=1, success=True, cause=None, **kw):
    kw.setdefault("point_base_m", (0.41, -0.05, 0.87))
    kw.setdefault("max_force_n", 6.5)
    kw.setdefault("duration_s", 4.25)
    return AttemptRecord(target, attempt, success, cause, **kw)


def test_schema_tables_columns_and_pragmas(tmp_path):
    path = tmp_path / "run.db"
    HarvestLog(path).close()
    HarvestLog(path).close()  # idempotent: reopening adds nothing
    conn = sqlite3.connect(path)
    cols = {t: [r[1] for r in conn.execute(f"PRAGMA table_info({t})")]
            for t in ("sessions", "frames", "targets", "attempts", "obstacle_stops")}  # fmt: skip
    assert cols["sessions"] == ["id", "started_utc", "ended_utc", "method", "model", "seed",
                                "config_json", "note"]  # fmt: skip
    assert cols["frames"] == ["id", "session_id", "frame_id", "stamp", "T_base_camera_json"]
    assert cols["targets"] == ["id", "frame_row", "target_index", "kind", "score", "x", "y", "z",
                               "diameter_m"]  # fmt: skip
    assert cols["attempts"] == ["id", "session_id", "target_row", "target_index", "attempt",
                                "success", "cause", "max_force_n", "duration_s", "forces_json",
                                "note", "x", "y", "z", "logged_utc"]  # fmt: skip
    assert cols["obstacle_stops"] == ["id", "session_id", "stamp", "command", "zone", "reason"]
    assert conn.execute("SELECT kind, version FROM schema_version").fetchall() == [
        ("pickpoint-harvest-log", SCHEMA_VERSION)
    ]
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()


def test_round_trip_of_sessions_frames_targets_attempts_and_stops(tmp_path):
    clock = lambda: datetime(2024, 5, 1, 9, 30, tzinfo=UTC)  # noqa: E731
    T = [[1, 0, 0, 0.1], [0, 1, 0, 0.0], [0, 0, 1, 0.5], [0, 0, 0, 1]]
    with HarvestLog(tmp_path / "run.db", clock=clock) as log:
        sid = log.start_session("ctd", model="ctd.pt", seed=7, config={"depth_max_m": 1.2})
        frame = log.add_frame(sid, "rack3_0001", stamp=12.5, T_base_camera=T)
        rows = log.add_targets(frame, [
            TargetRow(0, "fruit", 0.91, (0.4, 0.0, 0.9), 0.025),
            {"target_index": 1, "kind": "fruit", "score": 0.5, "x": 0.5, "y": 0.1, "z": 0.8},
        ])  # fmt: skip
        first = _rec(0, 1, False, "slip", forces_n=(0.0, 3.5, 7.25), note="lost at twist")
        second = _rec(0, 2, True, None, forces_n=(1.0,))
        log.add_attempt(sid, first, target_row=rows[0])
        log.add_attempt(sid, second, target_row=rows[0])
        log.add_obstacle_stop(sid, "stop", "red", "box at 0.8 m (red zone)", stamp=13.0)
        log.end_session(sid)
    with HarvestLog(tmp_path / "run.db", create=False) as log:
        (s,) = log.sessions()
        assert (s.id, s.method, s.model, s.seed, s.config) == (sid, "ctd", "ctd.pt", 7,
                                                              {"depth_max_m": 1.2})  # fmt: skip
        assert s.started_utc == s.ended_utc == "2024-05-01T09:30:00.000000+00:00"
        assert log.attempts(sid) == [first, second]  # every field, forces and note included
        assert log.attempts(sid)[0].forces_n == (0.0, 3.5, 7.25)
        assert [a.target_row for a in log.attempt_rows(sid)] == [rows[0], rows[0]]
        (f,) = log.frames(sid)
        assert (
            f["frame_id"] == "rack3_0001" and f["stamp"] == 12.5 and f["T_base_camera"][2][3] == 0.5
        )
        t = log.targets(frame)
        assert [(r["x"], r["diameter_m"]) for r in t] == [(0.4, 0.025), (0.5, None)]
        assert log.obstacle_stops(sid)[0]["zone"] == "red"


def test_values_are_checked_before_anything_is_written(tmp_path):
    with HarvestLog(tmp_path / "run.db") as log:
        sid = log.start_session("starbl")
        with pytest.raises(ConfigError, match=r"forces_n\[1\] must be finite, got nan"):
            log.add_attempt(sid, _rec(forces_n=(1.0, math.nan)))
        with pytest.raises(ConfigError, match="max_force_n must be finite, got inf"):
            log.add_attempt(sid, _rec(max_force_n=math.inf))
        with pytest.raises(ConfigError, match="duration_s must be >= 0, got -1.0"):
            log.add_attempt(sid, _rec(duration_s=-1.0))
        with pytest.raises(ConfigError, match=r"point_base_m\[2\] must be finite"):
            log.add_attempt(sid, _rec(point_base_m=(0.1, 0.2, math.nan)))
        with pytest.raises(ConfigError, match="no session 99"):
            log.add_attempt(99, _rec())
        with pytest.raises(ConfigError, match="needs a failed 1st attempt"):
            log.add_attempt(sid, _rec(3, 2))
        log.add_attempt(sid, _rec(4, 1, True))
        with pytest.raises(ConfigError, match="needs a failed 1st attempt"):
            log.add_attempt(sid, _rec(4, 2))
        with pytest.raises(ConfigError, match="attempt 1 on target 4 is already logged"):
            log.add_attempt(sid, _rec(4, 1, False, "slip"))
        frame = log.add_frame(sid, "f0")
        with pytest.raises(ConfigError, match=r"target 0: score must be in \[0, 1\], got 1.5"):
            log.add_targets(frame, [TargetRow(0, "fruit", 1.5, (0, 0, 1))])
        with pytest.raises(CalibrationError, match="frame 'f1': T_base_camera"):
            log.add_frame(sid, "f1", T_base_camera=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                                   [0, 0, 0, 1]])  # fmt: skip
        with pytest.raises(ConfigError, match="obstacle command must be one of go, slow, stop"):
            log.add_obstacle_stop(sid, "halt", "red")
        assert len(log.attempts(sid)) == 1 and len(log.frames(sid)) == 1


def test_obstacle_commands_match_the_monitor():
    from pickpoint.robot.harvest.log import OBSTACLE_COMMANDS
    from pickpoint.robot.obstacles.monitor import COMMANDS

    assert set(OBSTACLE_COMMANDS) == set(COMMANDS)


def test_files_that_are_not_harvest_logs_are_refused_by_name(tmp_path):
    text = tmp_path / "notes.db"
    text.write_text("this is a text file, not a database\n" * 20)
    with pytest.raises(FileFormatError, match=r"notes\.db: not a pickpoint harvest log"):
        HarvestLog(text)
    other = tmp_path / "other.db"
    conn = sqlite3.connect(other)
    conn.execute("CREATE TABLE photos (id INTEGER)")
    conn.commit()
    conn.close()
    with pytest.raises(FileFormatError, match=r"other\.db: .*without a schema_version.*photos"):
        HarvestLog(other)
    newer = tmp_path / "newer.db"
    HarvestLog(newer).close()
    conn = sqlite3.connect(newer)
    conn.execute("UPDATE schema_version SET version=?", (SCHEMA_VERSION + 1,))
    conn.commit()
    conn.close()
    with pytest.raises(FileFormatError, match=rf"newer\.db: .*schema_version {SCHEMA_VERSION + 1}"):
        HarvestLog(newer)
    with pytest.raises(FileFormatError, match=r"missing\.db: no such harvest log"):
        HarvestLog(tmp_path / "missing.db", create=False)
    assert not (tmp_path / "missing.db").exists()
    assert issubclass(FileFormatError, PickpointError)


_CHILD = textwrap.dedent(
    """
    import sys
    from pickpoint.robot.harvest.log import HarvestLog
    from pickpoint.robot.harvest.records import AttemptRecord
    log = HarvestLog(sys.argv[1])
    sid = log.start_session("sim", seed=0)
    k = 0
    while True:
        ok = k % 3 != 0
        forces = tuple(float(i) for i in range(k % 7))
        rec = AttemptRecord(k, 1, ok, None if ok else "slip", (0.0, 0.0, 1.0), float(k), 0.5,
                            forces_n=forces)
        log.add_attempt(sid, rec)
        k += 1
        print(k, flush=True)
    """
)


def test_a_killed_writer_leaves_an_intact_log_with_every_committed_attempt(tmp_path):
    path = tmp_path / "crash.db"
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE,
                             text=True)  # fmt: skip
    try:
        committed = 0
        while committed < 200:
            line = child.stdout.readline()
            assert line, "the writer stopped before 200 attempts"
            committed = int(line)
        os.kill(child.pid, signal.SIGKILL)  # mid-write: the child keeps writing until killed
    finally:
        child.wait(timeout=10)
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    with HarvestLog(path, create=False) as log:
        assert log.integrity_check() == "ok"
        records = log.attempts(log.sessions()[0].id)
    assert len(records) >= 200  # every attempt the child reported committed, maybe one more
    for k, r in enumerate(records):  # and each intact, in order
        assert (r.target_id, r.success, r.max_force_n) == (k, k % 3 != 0, float(k))
        assert r.forces_n == tuple(float(i) for i in range(k % 7))
