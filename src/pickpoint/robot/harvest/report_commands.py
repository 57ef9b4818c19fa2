"""``pickpoint report SESSION.db [--session N] [--out DIR]``: seed 002 §3.4 Table 4 from a log.

Prints the Markdown table of every session (one row each and a pooled summary) or of one
session; with ``--out`` writes ``table.md`` and the plots of
:func:`pickpoint.robot.harvest.report.write_plots` (with ``--session`` straight into DIR, else
one ``session_<id>/`` folder per session). docs/harvest-log.md describes the log and the table.

Registration is cheap: the log, the report and matplotlib are imported inside the handler.
"""

from __future__ import annotations

import argparse


def _cmd_report(args: argparse.Namespace) -> int:
    from pickpoint.errors import FileFormatError
    from pickpoint.files import check_out_folder
    from pickpoint.robot.harvest.log import HarvestLog
    from pickpoint.robot.harvest.report import (
        session_table,
        sessions_table,
        to_markdown,
        write_plots,
    )

    out = check_out_folder(args.out) if args.out else None
    with HarvestLog(args.db, create=False) as log:
        if args.session is not None:
            log.session(args.session)  # a clear error naming the file and the sessions in it
            text = to_markdown(session_table(log, args.session))
            plots = {args.session: out} if out else {}
        else:
            text = to_markdown(sessions_table(log))
            plots = {s.id: out / f"session_{s.id}" for s in log.sessions()} if out else {}
        print(text, end="")
        for session_id, folder in plots.items():
            write_plots(log, session_id, folder)
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / "table.md").write_text(text, encoding="utf-8")
        except OSError as exc:
            raise FileFormatError(f"--out {out}: cannot write table.md ({exc})") from None
        print(f"wrote {out / 'table.md'} and the plots of {len(plots)} session(s)")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pickpoint report`` to the top-level sub-commands."""
    p = subparsers.add_parser(
        "report",
        help="seed 002 Table 4 (picking success by attempt) from a harvest log",
        description="Seed 002 §3.4 Table 4 from a harvest-log database: fruits with a picking "
        "action, successes on the 1st and 2nd attempt, success rate, failure causes, forces, "
        "cycle times (docs/harvest-log.md).",
    )
    p.add_argument("db", metavar="SESSION.db", help="harvest-log SQLite file")
    p.add_argument("--session", type=int, default=None, help="one session's id (default: all)")
    p.add_argument("--out", default=None, help="folder for table.md and the plots")
    p.set_defaults(func=_cmd_report)
