"""The full seed 002 Table 4 in simulation: 5 runs x 80 acquisitions, oracle and shipped model.

Runs ``pickpoint harvest-sim`` (``run_harvest_sim``) three times - the oracle with our
approach-clearance planner, the shipped YOLOv7-tiny-CTD model with it, and the oracle with the
seed's straight approach - and writes one section of docs/benchmarks.md: the success rate within
two attempts against the bars (oracle >= 95 %, shipped model >= 85 %, seed 002's real robot
83.5 %), the share of acquisitions with a picking action, the finger force, and each run's wall
time against the 30-minute budget on this machine. About an hour on 2 CPU cores; set
``PICKPOINT_BENCH_HARVEST_OUT`` to keep the run folders (default: a temporary folder), or give
finished folders to :func:`write_report`.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from benchmarks._report import machine, write_section

#: (label, method, approach, folder name, bar in %)
RUNS = (
    ("oracle, clearance planner", "oracle", "clearance", "harvest-sim-oracle", 95.0),
    ("shipped CTD model, clearance planner", "ctd", "clearance", "harvest-sim-ctd", 85.0),
    ("oracle, seed's straight approach", "oracle", "straight", "harvest-sim-oracle-straight", None),
)


def write_report(folders: dict[str, Path]) -> str:
    """The docs/benchmarks.md section from finished run folders (``summary.json`` each), keyed
    by the RUNS folder names; returns the text."""
    rows = []
    for label, _method, _approach, name, bar in RUNS:
        if name not in folders:
            continue
        s = json.loads((Path(folders[name]) / "summary.json").read_text(encoding="utf-8"))
        acted, ok = s["fruits_with_picking_action"], s["successes_within_two"]
        n = s["runs"] * s["acquisitions"]
        rate = 100.0 * ok / acted if acted else float("nan")
        verdict = "–" if bar is None else ("met" if rate >= bar else "not met")
        rows.append(
            f"| {label} | {s['runs']} x {s['acquisitions']} | {acted} ({100.0 * acted / n:.0f} %)"
            f" | {ok} | {rate:.1f} % | {'–' if bar is None else f'>= {bar:.0f} %'} {verdict} |"
            f" {s['wall_s'] / 60:.1f} min ({s['wall_s'] / 1800:.2f}x the 30 min budget) |"
        )
    lines = [
        f"Machine: {machine()}. Command: `python -m benchmarks harvest_sim` (each row is "
        "`pickpoint harvest-sim --runs 5 --acquisitions 80 --seed 0 --method M --approach A`). "
        "Reference: seed 002 Table 4 on the real robot, 83.5 % within two attempts (314 of 376).",
        "",
        "| loop | runs x acquisitions | fruits with a picking action | picked within two "
        "attempts | success rate | bar | wall time |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        "Tables, failure causes and forces: docs/results/harvest-sim-*/table.md; docs/robot.md, "
        '"The closed loop (harvest-sim)", discusses them. Wall times are for a machine shared '
        "with other work (the 2 cores were not idle).",
    ]
    text = "\n".join(lines)
    write_section("Harvest loop in simulation (robot)", text)
    return text


def main() -> None:
    from pickpoint.robot.sim.harvest_sim import run_harvest_sim

    root = Path(os.environ.get("PICKPOINT_BENCH_HARVEST_OUT") or tempfile.mkdtemp())
    folders = {}
    for label, method, approach, name, _ in RUNS:
        out = root / name
        print(f"harvest-sim {label} -> {out}", flush=True)
        run_harvest_sim(out, runs=5, acquisitions=80, method=method, approach=approach, seed=0,
                        progress=False)  # fmt: skip
        folders[name] = out
    print(write_report(folders))


if __name__ == "__main__":
    main()
