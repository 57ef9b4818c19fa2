"""``pickpoint harvest-sim --out DIR``: the closed harvest loop in simulation (seed 002 Table 4).

Runs :func:`pickpoint.robot.sim.harvest_sim.run_harvest_sim` (docs/robot.md, "The closed loop
(harvest-sim)") and writes ``DIR/harvest.db``, ``DIR/table.md`` and ``DIR/summary.json``.
Registration is cheap: MuJoCo, the scene generator and the log are imported inside the handler.
"""

from __future__ import annotations

import argparse


def _cmd_harvest_sim(args: argparse.Namespace) -> int:
    from pickpoint.robot.sim.harvest_sim import run_harvest_sim

    result = run_harvest_sim(
        args.out,
        runs=args.runs,
        acquisitions=args.acquisitions,
        method=args.method,
        seed=args.seed,
        progress=not args.quiet,
        approach=args.approach,
        weights=args.weights,
        verbose=args.verbose,
        strip=args.strip,
    )
    per_run = result["per_run"]
    fruits = sum(r["fruits_with_picking_action"] for r in per_run)
    first = sum(r["successes_1st_attempt"] for r in per_run)
    within = sum(r["successes_within_two"] for r in per_run)
    rate = 100.0 * within / fruits if fruits else float("nan")
    print(
        f"{len(per_run)} runs: {fruits} fruits with a picking action, {first} picked on the 1st "
        f"attempt, {within} within two ({rate:.1f} %); {result['wall_s']:.0f} s; wrote "
        f"{result['db']} and {result['table_md']}"
    )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pickpoint harvest-sim`` to the top-level sub-commands."""
    p = subparsers.add_parser(
        "harvest-sim",
        help="closed harvest loop in MuJoCo on synthetic scenes (seed 002 Table 4)",
        description="Seed 002 §3.4 Table 4 in simulation: per run, N image acquisitions of "
        "synthetic fruit scenes, one pick (two attempts at most) of the closest fully exposed "
        "ripe fruit per acquisition with the MuJoCo arm and gripper, logged to DIR/harvest.db "
        "and tabulated in DIR/table.md. Targets from the ground truth (oracle) or from the "
        "shipped seed 002 detector on the rendered frame (ctd).",
    )
    p.add_argument("--out", required=True, help="output folder (must not hold a harvest.db)")
    p.add_argument("--runs", type=int, default=5, help="runs (sessions), default 5")
    p.add_argument("--acquisitions", type=int, default=80, help="acquisitions per run (80)")
    p.add_argument(
        "--method",
        default="oracle",
        help="target source: oracle (ground truth) or ctd (the shipped YOLOv7-tiny-CTD model "
        "on the rendered frame); starbl bunches need a cutting end effector, not simulated",
    )
    p.add_argument(
        "--approach",
        default="clearance",
        help="clearance (default: wrist roll, twist sense and grasp offset chosen from the "
        "depth image) or straight (seed 002 as written: horizontal fingers, no check)",
    )
    p.add_argument("--weights", default=None, help="checkpoint for --method ctd (shipped)")
    p.add_argument("--verbose", action="store_true", help="one line per acquisition")
    p.add_argument(
        "--strip",
        action="store_true",
        help="also write DIR/strip.png: pictures of the first successful cycle",
    )
    p.add_argument("--seed", type=int, default=0, help="scene and world seed (0)")
    p.add_argument("--quiet", action="store_true", help="no per-acquisition lines")
    p.set_defaults(func=_cmd_harvest_sim)
