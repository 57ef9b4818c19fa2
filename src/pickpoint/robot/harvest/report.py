"""Seed 002 §3.4 Table 4 from a harvest log, plus failure causes, forces and cycle times.

Table 4 reports, per run of 80 image acquisitions: the number of fruits with a picking action,
successes on the 1st attempt, successes on the 2nd attempt, and the success rate with two
attempts. Its "2nd attempt" column is *cumulative* (run 1: 56 on the 1st, 62 on the 2nd, 62 / 77
= 81 %), so :func:`session_table` gives both the successes made on the 2nd attempt
(``successes_2nd_attempt``, 6 in run 1) and Table 4's column (``successes_within_two``, 62).

Definitions (docs/harvest-log.md):

* one session = one run of Table 4;
* a *target* is an attempt's ``target_row`` when logged, else its ``target_id`` in the session;
  a fruit "with a picking action" is a target with at least one attempt;
* success rate = targets picked within two attempts / fruits with a picking action, in %;
* ``failed_attempts_by_cause`` counts failed **attempts** (a target failing twice counts twice);
  ``unpicked_by_cause`` counts **targets** never picked, by the cause of their last attempt;
* cycle time of a target = the sum of its attempts' ``duration_s``; picks per minute = successes
  / the summed duration of all attempts (picking time, not the session's wall clock, which also
  holds the platform's moves; a simulated log has only simulated time);
* across sessions: the pooled rate (all successes / all fruits, the paper's "average success
  rate was 83.5 %" = 314 / 376 in §4) and the mean ± sample standard deviation of the runs' rates.

Example:
    >>> import tempfile, pathlib
    >>> from pickpoint.robot.harvest.log import HarvestLog
    >>> from pickpoint.robot.harvest.records import AttemptRecord
    >>> log = HarvestLog(pathlib.Path(tempfile.mkdtemp()) / "run.db")
    >>> sid = log.start_session("ctd")
    >>> _ = log.add_attempt(sid, AttemptRecord(0, 1, False, "slip", (0.4, 0.0, 0.9), 7.0, 5.0))
    >>> _ = log.add_attempt(sid, AttemptRecord(0, 2, True, None, (0.4, 0.0, 0.9), 6.0, 4.0))
    >>> t = session_table(log, sid)
    >>> t["successes_2nd_attempt"], t["success_rate_pct"], t["mean_cycle_time_s"]
    (1, 100.0, 9.0)
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

from pickpoint.errors import FileFormatError
from pickpoint.robot.harvest.log import HarvestLog, LoggedAttempt
from pickpoint.robot.harvest.records import FAILURE_CAUSES

__all__ = ["PLOT_FILES", "session_table", "sessions_table", "to_markdown", "write_plots"]

#: The files :func:`write_plots` writes.
PLOT_FILES = ("success_by_attempt.png", "failure_causes.png", "picks_per_minute.png")


def _target_key(a: LoggedAttempt) -> tuple[str, int]:
    return ("row", a.target_row) if a.target_row is not None else ("index", a.record.target_id)


def _by_cause(causes: list[str]) -> dict[str, int]:
    """Counts in :data:`FAILURE_CAUSES` order, causes that never occurred left out."""
    counts = Counter(causes)
    return {c: counts[c] for c in FAILURE_CAUSES if counts[c]}


def session_table(log: HarvestLog, session_id: int) -> dict[str, Any]:
    """Seed 002 Table 4 for one session (one run), with causes, forces and cycle times.

    Returns a dict: ``session, method, model, started_utc, ended_utc, attempts,
    fruits_with_picking_action, successes_1st_attempt, successes_2nd_attempt,
    successes_within_two`` (Table 4's cumulative column), ``success_rate_pct`` (None without
    fruits), ``failed_attempts_by_cause``, ``unpicked_by_cause``, ``max_force_n`` (N),
    ``picking_time_s``, ``mean_cycle_time_s`` (s per target), ``picks_per_minute``,
    ``obstacle_stops`` (events with command "stop").
    """
    info = log.session(session_id)
    rows = log.attempt_rows(session_id)
    per_target: dict[tuple[str, int], list[LoggedAttempt]] = {}
    for a in rows:
        per_target.setdefault(_target_key(a), []).append(a)
    first = sum(1 for t in per_target.values() if any(a.record.success and a.record.attempt == 1
                                                      for a in t))  # fmt: skip
    second = sum(1 for t in per_target.values() if any(a.record.success and a.record.attempt == 2
                                                       for a in t))  # fmt: skip
    unpicked = [t[-1].record.cause for t in per_target.values() if not any(a.record.success
                                                                           for a in t)]  # fmt: skip
    n = len(per_target)
    picking_time = sum(a.record.duration_s for a in rows)
    successes = first + second
    return {
        "session": info.id,
        "method": info.method,
        "model": info.model,
        "started_utc": info.started_utc,
        "ended_utc": info.ended_utc,
        "attempts": len(rows),
        "fruits_with_picking_action": n,
        "successes_1st_attempt": first,
        "successes_2nd_attempt": second,
        "successes_within_two": successes,
        "success_rate_pct": 100.0 * successes / n if n else None,
        "failed_attempts_by_cause": _by_cause([a.record.cause for a in rows if a.record.cause]),
        "unpicked_by_cause": _by_cause([c for c in unpicked if c]),
        "max_force_n": max((a.record.max_force_n for a in rows), default=None),
        "picking_time_s": picking_time,
        "mean_cycle_time_s": picking_time / n if n else None,
        "picks_per_minute": 60.0 * successes / picking_time if picking_time > 0 else None,
        "obstacle_stops": sum(1 for s in log.obstacle_stops(session_id) if s["command"] == "stop"),
    }


def sessions_table(log: HarvestLog) -> dict[str, Any]:
    """Table 4 over every session of the log: ``{"rows": [session_table...], "summary": ...}``.

    ``summary`` holds ``sessions, fruits_with_picking_action, successes_1st_attempt,
    successes_2nd_attempt, successes_within_two, attempts`` (sums), ``failed_attempts_by_cause``
    (sums), ``pooled_success_rate_pct`` (all successes / all fruits), ``mean_success_rate_pct``
    and ``std_success_rate_pct`` (sample standard deviation, ddof = 1, over the sessions that
    have fruits; None with fewer than two) and ``max_force_n``.
    """
    rows = [session_table(log, s.id) for s in log.sessions()]
    sums = {
        k: sum(r[k] for r in rows)
        for k in ("fruits_with_picking_action", "successes_1st_attempt", "successes_2nd_attempt",
                  "successes_within_two", "attempts")
    }  # fmt: skip
    rates = [r["success_rate_pct"] for r in rows if r["success_rate_pct"] is not None]
    mean = sum(rates) / len(rates) if rates else None
    std = None
    if len(rates) >= 2:
        std = math.sqrt(sum((r - mean) ** 2 for r in rates) / (len(rates) - 1))
    causes: Counter[str] = Counter()
    for r in rows:
        causes.update(r["failed_attempts_by_cause"])
    fruits = sums["fruits_with_picking_action"]
    forces = [r["max_force_n"] for r in rows if r["max_force_n"] is not None]
    summary = {
        "sessions": len(rows),
        **sums,
        "pooled_success_rate_pct": 100.0 * sums["successes_within_two"] / fruits
        if fruits
        else None,
        "mean_success_rate_pct": mean,
        "std_success_rate_pct": std,
        "failed_attempts_by_cause": _by_cause(list(causes.elements())),
        "max_force_n": max(forces, default=None),
    }
    return {"rows": rows, "summary": summary}


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


_HEADER = (
    "| Session | Method | Fruits with picking action | Successes on 1st attempt | "
    "Successes on 2nd attempt | Successes within two attempts | Success rate (%) | "
    "Max force (N) | Mean cycle per target (s) | Picks per minute |"
)


def _row(r: dict[str, Any]) -> str:
    cells = [r["session"], r["method"], r["fruits_with_picking_action"],
             r["successes_1st_attempt"], r["successes_2nd_attempt"], r["successes_within_two"],
             _fmt(r["success_rate_pct"]), _fmt(r["max_force_n"]),
             _fmt(r["mean_cycle_time_s"]), _fmt(r["picks_per_minute"], 2)]  # fmt: skip
    return "| " + " | ".join(str(c) for c in cells) + " |"


def to_markdown(table: dict[str, Any]) -> str:
    """A Markdown table of :func:`session_table` (one row) or :func:`sessions_table` (one row per
    session and a summary line), followed by the failed attempts by cause."""
    rows = table["rows"] if "rows" in table else [table]
    lines = [_HEADER, "|" + "---|" * 10, *(_row(r) for r in rows)]
    causes = table.get("failed_attempts_by_cause") or {}
    if "summary" in table:
        s = table["summary"]
        spread = _fmt(s["mean_success_rate_pct"])
        if s["std_success_rate_pct"] is not None:
            spread += f" ± {s['std_success_rate_pct']:.1f}"
        lines += [
            "",
            f"{s['sessions']} session(s): {s['successes_within_two']} of "
            f"{s['fruits_with_picking_action']} fruits picked within two attempts "
            f"({s['successes_1st_attempt']} on the 1st); pooled success rate "
            f"{_fmt(s['pooled_success_rate_pct'])} %, per-session mean ± std {spread} %.",
        ]
        causes = s["failed_attempts_by_cause"]
    else:
        unpicked = table["unpicked_by_cause"]
        listed = ", ".join(f"{c} {k}" for c, k in unpicked.items()) or "none"
        lines += ["", f"Never picked, by the cause of the last attempt: {listed}."]
    lines += ["", "| Failure cause | Failed attempts |", "|---|---|"]
    lines += [f"| {c} | {k} |" for c, k in causes.items()] or ["| (none) | 0 |"]
    return "\n".join(lines) + "\n"


def write_plots(log: HarvestLog, session_id: int, out_dir: str | Path) -> list[Path]:
    """Write :data:`PLOT_FILES` for one session into ``out_dir`` (created); returns the paths.

    * ``success_by_attempt.png``: targets picked on the 1st attempt, on the 2nd, never picked;
    * ``failure_causes.png``: failed attempts by cause;
    * ``picks_per_minute.png``: cumulative successes against cumulative picking time (min).

    Matplotlib draws through its Agg canvas directly (no global backend switch, no display).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileFormatError(f"--out {out}: cannot make the folder ({exc})") from None
    t = session_table(log, session_id)
    title = f"session {session_id} ({t['method']})"
    figures = []

    fig = Figure(figsize=(5, 3.5))
    ax = fig.add_subplot()
    unpicked = t["fruits_with_picking_action"] - t["successes_within_two"]
    values = [t["successes_1st_attempt"], t["successes_2nd_attempt"], unpicked]
    bars = ax.bar(["1st attempt", "2nd attempt", "not picked"], values,
                  color=["tab:green", "tab:olive", "tab:red"])  # fmt: skip
    ax.bar_label(bars)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("targets")
    ax.set_title(f"{title}: success rate {_fmt(t['success_rate_pct'])} %")
    figures.append(fig)

    fig = Figure(figsize=(5, 3.5))
    ax = fig.add_subplot()
    causes = t["failed_attempts_by_cause"]
    bars = ax.barh(list(causes) or ["(none)"], list(causes.values()) or [0], color="tab:red")
    ax.bar_label(bars)
    ax.invert_yaxis()
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("failed attempts")
    ax.set_title(f"{title}: failure causes")
    figures.append(fig)

    fig = Figure(figsize=(5, 3.5))
    ax = fig.add_subplot()
    minutes, picked = [0.0], [0]
    for a in log.attempt_rows(session_id):
        minutes.append(minutes[-1] + a.record.duration_s / 60.0)
        picked.append(picked[-1] + int(a.record.success))
    ax.step(minutes, picked, where="post")
    ax.set_xlabel("picking time (min)")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("cumulative successes")
    ax.set_title(f"{title}: {_fmt(t['picks_per_minute'], 2)} picks/min")
    figures.append(fig)

    paths = []
    for fig, name in zip(figures, PLOT_FILES, strict=True):
        fig.tight_layout()
        FigureCanvasAgg(fig).print_png(str(out / name))
        paths.append(out / name)
    return paths
