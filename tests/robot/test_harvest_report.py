"""Seed 002 §3.4 Table 4 from a harvest log: hand-computed numbers, plots, ``pickpoint report``."""

from __future__ import annotations

import argparse

import pytest

from pickpoint import cli
from pickpoint.errors import ConfigError
from pickpoint.robot.harvest import report_commands
from pickpoint.robot.harvest.log import HarvestLog
from pickpoint.robot.harvest.records import AttemptRecord
from pickpoint.robot.harvest.report import (
    PLOT_FILES,
    session_table,
    sessions_table,
    to_markdown,
    write_plots,
)

_P = (0.4, 0.0, 0.9)

#: seed 002 §3.4 Table 4: fruits with a picking action, successes on the 1st attempt, successes
#: within two attempts (the paper's cumulative "2nd attempt" column), printed success rate (%).
TABLE_4 = [(77, 56, 62, 81), (78, 57, 63, 81), (78, 60, 65, 83), (72, 61, 63, 87), (71, 61, 61, 86)]


def _ten_targets(log: HarvestLog) -> int:
    """10 targets: 7 picked on the 1st attempt, 2 on the 2nd (after slip, after collision),
    1 never (slip, then not_detached). 1st attempts take 5 s, 2nd attempts 4 s."""
    sid = log.start_session("ctd", model="ctd.pt")
    for k in range(7):
        log.add_attempt(sid, AttemptRecord(k, 1, True, None, _P, 6.0 + k * 0.1, 5.0))
    for k, cause in ((7, "slip"), (8, "collision")):
        log.add_attempt(sid, AttemptRecord(k, 1, False, cause, _P, 8.0, 5.0))
        log.add_attempt(sid, AttemptRecord(k, 2, True, None, _P, 7.0, 4.0))
    log.add_attempt(sid, AttemptRecord(9, 1, False, "slip", _P, 9.5, 5.0))
    log.add_attempt(sid, AttemptRecord(9, 2, False, "not_detached", _P, 9.0, 4.0))
    log.add_obstacle_stop(sid, "stop", "red", "person at 0.7 m")
    log.add_obstacle_stop(sid, "slow", "yellow", "box at 1.5 m")
    return sid


@pytest.fixture()
def log(tmp_path):
    with HarvestLog(tmp_path / "run.db") as log:
        yield log


def test_ten_targets_hand_computed(log):
    t = session_table(log, _ten_targets(log))
    assert t["attempts"] == 13
    assert t["fruits_with_picking_action"] == 10
    assert (t["successes_1st_attempt"], t["successes_2nd_attempt"]) == (7, 2)
    assert t["successes_within_two"] == 9
    assert t["success_rate_pct"] == pytest.approx(90.0)
    # attempt-level: target 9 counts twice (slip, then not_detached); in FAILURE_CAUSES order
    assert t["failed_attempts_by_cause"] == {"collision": 1, "slip": 2, "not_detached": 1}
    assert list(t["failed_attempts_by_cause"]) == ["collision", "slip", "not_detached"]
    assert t["unpicked_by_cause"] == {"not_detached": 1}  # target-level, last attempt's cause
    assert t["max_force_n"] == 9.5
    assert t["picking_time_s"] == pytest.approx(10 * 5.0 + 3 * 4.0)  # 62 s
    assert t["mean_cycle_time_s"] == pytest.approx(6.2)
    assert t["picks_per_minute"] == pytest.approx(9 / (62 / 60))  # 8.71
    assert t["obstacle_stops"] == 1  # "slow" is not a stop


def test_targets_are_target_rows_when_logged(log):
    """The same target_id in two frames is two targets when the attempts carry target rows."""
    sid = log.start_session("ctd")
    rows = []
    for f in range(2):
        frame = log.add_frame(sid, f"f{f}")
        rows += log.add_targets(frame, [{"target_index": 0, "kind": "fruit", "score": 0.9,
                                         "point_base_m": _P}])  # fmt: skip
    log.add_attempt(sid, AttemptRecord(0, 1, True, None, _P, 5.0, 3.0), target_row=rows[0])
    log.add_attempt(sid, AttemptRecord(0, 1, False, "occluded", _P, 0.0, 1.0), target_row=rows[1])
    t = session_table(log, sid)
    assert (t["fruits_with_picking_action"], t["successes_within_two"]) == (2, 1)
    assert t["success_rate_pct"] == pytest.approx(50.0)


def test_empty_session_and_unknown_session(log):
    sid = log.start_session("scm")
    t = session_table(log, sid)
    assert t["fruits_with_picking_action"] == 0 and t["success_rate_pct"] is None
    assert t["picks_per_minute"] is None and t["max_force_n"] is None
    assert "| – |" in to_markdown(t)
    with pytest.raises(ConfigError, match=r"run\.db: no session 5 \(sessions: \[1\]\)"):
        session_table(log, 5)


def _table_4_log(log: HarvestLog) -> None:
    for fruits, first, within_two, _ in TABLE_4:
        sid = log.start_session("ctd", note="seed 002 Table 4")
        for k in range(fruits):
            if k < first:
                log.add_attempt(sid, AttemptRecord(k, 1, True, None, _P, 6.0, 10.0))
                continue
            log.add_attempt(sid, AttemptRecord(k, 1, False, "collision", _P, 4.0, 10.0))
            ok = k < within_two
            log.add_attempt(sid, AttemptRecord(k, 2, ok, None if ok else "slip", _P, 4.0, 10.0))


def test_table_4_of_seed_002_is_reproduced(log):
    _table_4_log(log)
    table = sessions_table(log)
    for row, (fruits, first, within_two, printed) in zip(table["rows"], TABLE_4, strict=True):
        assert row["fruits_with_picking_action"] == fruits
        assert row["successes_1st_attempt"] == first
        assert row["successes_within_two"] == within_two  # Table 4's "2nd attempt" column
        assert row["successes_2nd_attempt"] == within_two - first
        assert row["success_rate_pct"] == pytest.approx(100 * within_two / fruits)
        assert abs(row["success_rate_pct"] - printed) <= 0.5  # run 4: 63/72 = 87.5, printed 87
    s = table["summary"]
    assert (s["sessions"], s["fruits_with_picking_action"], s["successes_within_two"]) == (
        5, 376, 314)  # fmt: skip
    # §4: "In 400 picking attempts ... the average success rate was 83.5%": pooled 314 / 376
    assert s["pooled_success_rate_pct"] == pytest.approx(83.51, abs=0.005)
    rates = [62 / 77, 63 / 78, 65 / 78, 63 / 72, 61 / 71]  # 80.52 80.77 83.33 87.50 85.92 %
    assert s["mean_success_rate_pct"] == pytest.approx(83.61, abs=0.005)
    assert s["mean_success_rate_pct"] == pytest.approx(100 * sum(rates) / 5)
    # deviations -3.09 -2.84 -0.27 +3.89 +2.31: sum of squares 38.15, / (5 - 1), sqrt = 3.09
    assert s["std_success_rate_pct"] == pytest.approx(3.088, abs=0.0005)  # sample std, ddof 1
    assert s["failed_attempts_by_cause"] == {"collision": 376 - 295, "slip": 376 - 314}
    md = to_markdown(table)
    assert "| 4 | ctd | 72 | 61 | 2 | 63 | 87.5 |" in md
    assert "pooled success rate 83.5 %, per-session mean ± std 83.6 ± 3.1 %" in md
    assert "| collision | 81 |" in md


def test_plots_are_written_and_not_empty(log, tmp_path):
    sid = _ten_targets(log)
    paths = write_plots(log, sid, tmp_path / "plots")
    assert [p.name for p in paths] == list(PLOT_FILES)
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    empty = log.start_session("scm")
    assert all(p.stat().st_size > 1000 for p in write_plots(log, empty, tmp_path / "empty"))


def _run(argv):
    parser = argparse.ArgumentParser(prog="pickpoint")
    report_commands.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_report_command_prints_and_writes(tmp_path, capsys):
    db = tmp_path / "run.db"
    with HarvestLog(db) as log:
        _ten_targets(log)
        _ten_targets(log)
    out = tmp_path / "report"
    assert _run(["report", str(db), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| 1 | ctd | 10 | 7 | 2 | 9 | 90.0 | 9.5 | 6.2 | 8.71 |" in text
    assert "pooled success rate 90.0 %, per-session mean ± std 90.0 ± 0.0 %" in text
    assert (out / "table.md").read_text().startswith("| Session | Method |")
    for sid in (1, 2):
        assert all((out / f"session_{sid}" / name).stat().st_size > 5000 for name in PLOT_FILES)
    assert _run(["report", str(db), "--session", "2", "--out", str(tmp_path / "one")]) == 0
    text = capsys.readouterr().out
    assert "| 2 | ctd | 10 |" in text and "| 1 | ctd |" not in text
    assert "Never picked, by the cause of the last attempt: not_detached 1." in text
    assert all((tmp_path / "one" / name).is_file() for name in (*PLOT_FILES, "table.md"))


def test_report_through_the_cli_errors_in_one_line(tmp_path, capsys, monkeypatch):
    modules = (*cli.COMMAND_MODULES, "pickpoint.robot.harvest.report_commands")
    monkeypatch.setattr(cli, "COMMAND_MODULES", tuple(dict.fromkeys(modules)))
    bad = tmp_path / "notes.db"
    bad.write_text("not a database\n" * 100)
    assert cli.main(["report", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"pickpoint report: error: {bad}: not a pickpoint harvest log")
    assert cli.main(["report", str(tmp_path / "none.db")]) == 2
    assert "none.db: no such harvest log" in capsys.readouterr().err
    assert not (tmp_path / "none.db").exists()
    db = tmp_path / "run.db"
    HarvestLog(db).close()
    assert cli.main(["report", str(db), "--session", "3"]) == 2
    assert "no session 3 (sessions: none)" in capsys.readouterr().err
    assert cli.main(["report", str(db)]) == 0
