"""``table.md`` of ``pickpoint harvest-sim``: seed 002 §3.4 Table 4 with our numbers.

Per run: fruits with a picking action, successes on the 1st attempt, on the 2nd attempt
(cumulative, as Table 4 counts) and the success rate with two attempts; then the loop's own
numbers (docs/robot.md, "The closed loop (harvest-sim)"): acquisitions without an attempt and
why, what perception missed or mistook, the failure causes, the finger force, the simulated
cycle time and the wall time. The per-session table is :mod:`pickpoint.robot.harvest.report`'s.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

__all__ = ["table_markdown"]

_SOURCE = {
    "oracle": "targets from the ground truth (oracle: no perception errors)",
    "ctd": "targets from the shipped YOLOv7-tiny-CTD model (seed 002) on the rendered frame",
}


def _pct(a: int, b: int) -> str:
    return "–" if not b else f"{100.0 * a / b:.1f} %"


def _fmax(recs, success: bool) -> str:
    vals = [r.max_force_n for r in recs if r.success == success]
    return f"{max(vals):.2f} N" if vals else "–"


def table_markdown(log, wall_s: float, meta: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """(markdown, :func:`sessions_table` dict) of a finished harvest-sim log. ``meta``: the
    run's ``method, approach, runs, acquisitions, seed`` and the summed per-run counters
    ``no_target, blocked, missed_detection, truth_exposed_in_reach, wrong_target,
    grasped_other``, ``perception_s``."""
    from pickpoint.robot.harvest.report import sessions_table, to_markdown

    table = sessions_table(log)
    s, rows = table["summary"], table["rows"]
    cycles = [r["mean_cycle_time_s"] for r in rows if r["mean_cycle_time_s"] is not None]
    unpicked: Counter[str] = Counter()
    for r in rows:
        unpicked.update(r["unpicked_by_cause"])
    n_acq = meta["runs"] * meta["acquisitions"]
    recs = [a for sess in log.sessions() for a in log.attempts(sess.id)]
    lines = [
        f"# harvest-sim: seed 002 §3.4 Table 4, method {meta['method']}, approach "
        f"{meta['approach']}",
        "",
        f"{meta['runs']} run(s) x {meta['acquisitions']} image acquisitions, seed "
        f"{meta['seed']}; {_SOURCE.get(meta['method'], meta['method'])}.",
        "",
        "| Run | Fruits with picking action | Successes on 1st attempt | Successes on 2nd "
        "attempt (cumulative) | Success rate with two attempts (%) |",
        "|---|---|---|---|---|",
    ]
    for k, r in enumerate(rows, 1):
        rate = "–" if r["success_rate_pct"] is None else f"{r['success_rate_pct']:.1f}"
        cells = (k, r["fruits_with_picking_action"], r["successes_1st_attempt"],
                 r["successes_within_two"], rate)  # fmt: skip
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    mean, std = s["mean_success_rate_pct"], s["std_success_rate_pct"]
    spread = "–" if mean is None else f"{mean:.1f}" + ("" if std is None else f" ± {std:.1f}")
    fmax = s["max_force_n"]
    acted = s["fruits_with_picking_action"]
    lines += [
        "",
        f"- Success rate with two attempts, mean ± std over runs: {spread} %; pooled "
        f"{s['pooled_success_rate_pct'] or 0.0:.1f} % ({s['successes_within_two']} of "
        f"{acted}; {s['successes_1st_attempt']} on the 1st attempt).",
        f"- Acquisitions with a picking action: {acted} of {n_acq} ({_pct(acted, n_acq)}). "
        f"Without one: no reachable, fully exposed target {meta['no_target']}; targets but no "
        f"approach with a margin >= 0 (blocked by the plant) {meta['blocked']}.",
        f"- Harvest yield per acquisition: {s['successes_within_two']} fruits picked in "
        f"{n_acq} acquisitions ({_pct(s['successes_within_two'], n_acq)}); acquisitions that "
        f"had a reachable, fully exposed ripe fruit in the ground truth: "
        f"{meta['acquisitions_with_truth']}.",
    ]
    if meta["method"] != "oracle":
        lines += [
            f"- Perception: acquisitions where the ground truth had a reachable, fully exposed "
            f"ripe fruit but the detector gave no such target (missed detection): "
            f"{meta['missed_detection']}; chosen targets not on a labelled ripe fruit (false "
            f"target): {meta['wrong_target']}; detector time {meta['perception_s']:.1f} s.",
        ]
    lines += [
        f"- Picks that detached a fruit other than a labelled ripe one: {meta['grasped_other']}.",
        f"- Max finger force: {'–' if fmax is None else f'{fmax:.2f}'} N (cap 10 N); on "
        f"successful picks {_fmax(recs, True)}; attempts with a reading above the cap: "
        f"{sum(r.max_force_n > 10.0 for r in recs)} of {len(recs)} "
        f"({', '.join(sorted({str(r.cause) for r in recs if r.max_force_n > 10.0})) or 'none'}).",
        f"- Simulated time per picking cycle (one target, 1-2 attempts): "
        f"{(sum(cycles) / len(cycles)) if cycles else 0.0:.2f} s mean.",
        f"- Never picked, by the cause of the last attempt: "
        f"{', '.join(f'{c} {n}' for c, n in unpicked.items()) or 'none'}.",
        f"- Wall time: {wall_s:.1f} s.",
        "",
        "## Per session (pickpoint report)",
        "",
        to_markdown(table),
    ]
    return "\n".join(lines), table
