"""The closed harvest loop in simulation: seed 002 §3.4 Table 4 on synthetic scenes.

``pickpoint harvest-sim`` (docs/robot.md, "The closed loop (harvest-sim)"). Seed 002 §3.4 ran
five runs of 80 image acquisitions; for each acquisition the robot picked one fruit (the closest
fully exposed one, §2.4), with a second try "with the same positioning coordinates" after a
first failure, and counted fruits with a picking action, successes on the 1st attempt, on the
2nd attempt (cumulative) and the success rate. :func:`run_harvest_sim` does the same:

1. **Scene**: one fruit-task frame per acquisition from
   :class:`~pickpoint.data.synth.SceneGenerator` (default :class:`SynthParams`, generator seed
   ``seed``, frame index ``run * 10_000 + acquisition``: every (run, acquisition) is its own
   ``numpy.random.default_rng([seed, index])`` stream). Its ripe *labelled* fruits
   (:func:`~pickpoint.data.fruit_task.fruit_targets`) are the fruits of the world.
2. **Camera pose**: a fixed eye-in-hand viewing pose :data:`T_BASE_CAMERA`: camera centre at
   base (0.10, 0, 0.30) m, optical axis (camera z) along base +x, camera x along base -y,
   camera y (image down) along base -z. The synthetic vine stands 0.4-0.7 m deep, so the fruits
   land 0.5-0.8 m in front of the base, inside the arm's reach shell (0.3-0.9 m).
3. **World**: a :class:`~pickpoint.robot.sim.HarvestWorld` with those fruits (sphere radius
   from the label, detachment thresholds from the world's seeded defaults: world seed
   drawn from ``SeedSequence([seed, run, acquisition])``; nothing is tuned here).
4. **Targets** (``method="oracle"``): :meth:`PickTarget.from_camera` built from the TRUE fruit
   centres and diameters (``exposed`` = the label's ``fully_exposed``), so that perception
   errors are out of the picture and only the mechanics count. Targets whose pre-grasp, grasp
   or pull-end pose is outside the arm's workspace are not candidates.
   :func:`~pickpoint.robot.harvest.picking.choose_target` takes the closest exposed one;
   :meth:`PickPlanner.pick` makes one or two attempts on it (one target per acquisition).
5. **Log**: ``out_dir/harvest.db`` (:class:`~pickpoint.robot.harvest.log.HarvestLog`), one
   session per run (``method="oracle"``), every frame with ``T_BASE_CAMERA``, its candidate
   targets and the attempts. An acquisition without a reachable exposed ripe fruit is a frame
   with no attempt. ``out_dir/table.md``: Table 4 per run, mean ± std, failure causes, max finger
   force, simulated time per cycle, wall time (:mod:`pickpoint.robot.harvest.report`).

Perception in the loop (``ctd``, ``starbl``: detections from the rendered frame instead of
the labels) is not built yet: any other method raises ConfigError. Deterministic by ``seed``
(MuJoCo is deterministic on one machine).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError

__all__ = ["FRAME_STRIDE", "METHODS", "T_BASE_CAMERA", "run_harvest_sim"]

#: Methods :func:`run_harvest_sim` runs (perception in the loop is not built yet).
METHODS = ("oracle",)
#: Frame index of (run r, acquisition k) = r * FRAME_STRIDE + k.
FRAME_STRIDE = 10_000

#: The fixed eye-in-hand viewing pose (base <- camera): see the module docstring, step 2.
T_BASE_CAMERA = np.array(
    [
        [0.0, 0.0, 1.0, 0.10],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 0.30],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def _check(runs: int, acquisitions: int, method: str, seed: int) -> None:
    if method not in METHODS:
        raise ConfigError(
            f"harvest-sim: method {method!r} is not available: perception in the loop (ctd, "
            "starbl) is not built yet; only 'oracle' (ground-truth targets) runs"
        )
    for name, v, hi in (("runs", runs, 1000), ("acquisitions", acquisitions, FRAME_STRIDE)):
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= hi:
            raise ConfigError(f"harvest-sim: {name} must be an int in [1, {hi}], got {v!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"harvest-sim: seed must be an int >= 0, got {seed!r}")


def _world_seed(seed: int, run: int, k: int) -> int:
    return int(np.random.SeedSequence([seed, run, k]).generate_state(1)[0])


def _to_base(p_cam) -> np.ndarray:
    return T_BASE_CAMERA[:3, :3] @ np.asarray(p_cam, dtype=np.float64) + T_BASE_CAMERA[:3, 3]


def _in_reach(arm, target, config) -> bool:
    from pickpoint.robot.harvest.picking import grasp_pose, pre_grasp_pose, pull_pose

    T = grasp_pose(target)
    poses = (pre_grasp_pose(target, config), T, pull_pose(T, config.twist_deg, config.pull_m))
    return all(arm.workspace_contains(P) for P in poses)


def _acquisition(frame, params, world_seed: int, config) -> dict[str, Any]:
    """Build the world of one frame and pick its chosen target: a dict with the candidates,
    the chosen index (or None) and the attempt records."""
    from pickpoint.data.fruit_task import fruit_targets
    from pickpoint.robot.harvest.interfaces import PickTarget
    from pickpoint.robot.harvest.picking import choose_target
    from pickpoint.robot.harvest.planner import PickPlanner
    from pickpoint.robot.sim import HarvestWorld, MujocoArm, MujocoGripper, SimFruit

    ripe = [t for t in fruit_targets(frame, params) if t.labelled]
    centres = [_to_base(t.fruit.center_xyz_m) for t in ripe]
    out: dict[str, Any] = {"fruits": len(ripe), "candidates": [], "chosen": None, "records": []}
    if not ripe:
        return out
    world = HarvestWorld(
        [
            SimFruit(tuple(c), radius_m=float(t.fruit.radius_m))
            for c, t in zip(centres, ripe, strict=True)
        ],
        seed=world_seed,
    )
    arm, gripper = MujocoArm(world), MujocoGripper(world)
    targets = [
        PickTarget.from_camera(
            i,
            "fruit",
            world.fruit_pose(i)[:3, 3],
            T_BASE_CAMERA,
            diameter_m=2.0 * float(t.fruit.radius_m),
            exposed=bool(t.fully_exposed),
            score=1.0,
        )  # fmt: skip
        for i, t in enumerate(ripe)
    ]
    cands = [t for t in targets if _in_reach(arm, t, config)]
    out["candidates"] = cands
    chosen = choose_target(cands, T_BASE_CAMERA)
    if chosen is None:
        return out
    out["chosen"] = cands.index(chosen)
    out["records"] = PickPlanner(arm, gripper, config).pick(chosen)
    out["sim_time_s"] = world.time_s
    return out


def _table_md(log, wall_s: float, meta: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    from pickpoint.robot.harvest.report import sessions_table, to_markdown

    table = sessions_table(log)
    s = table["summary"]
    rows = table["rows"]
    cycles = [r["mean_cycle_time_s"] for r in rows if r["mean_cycle_time_s"] is not None]
    unpicked: Counter[str] = Counter()
    for r in rows:
        unpicked.update(r["unpicked_by_cause"])
    lines = [
        f"# harvest-sim: seed 002 §3.4 Table 4, method {meta['method']}",
        "",
        f"{meta['runs']} run(s) x {meta['acquisitions']} image acquisitions, seed "
        f"{meta['seed']}; targets from the ground truth (oracle: no perception errors).",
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
    lines += [
        "",
        f"- Success rate with two attempts, mean ± std over runs: {spread} %; pooled "
        f"{s['pooled_success_rate_pct'] or 0.0:.1f} % ({s['successes_within_two']} of "
        f"{s['fruits_with_picking_action']}; {s['successes_1st_attempt']} on the 1st attempt).",
        f"- Acquisitions without a reachable, fully exposed ripe fruit (frame, no attempt): "
        f"{meta['no_target']} of {meta['runs'] * meta['acquisitions']}.",
        f"- Max finger force: {'–' if fmax is None else f'{fmax:.2f}'} N (cap 10 N).",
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


def run_harvest_sim(
    out_dir: str | Path,
    runs: int = 5,
    acquisitions: int = 80,
    method: str = "oracle",
    seed: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the closed loop (module docstring) and write ``harvest.db`` and ``table.md``.

    Returns ``{"db", "table_md", "table"`` (:func:`sessions_table`), ``"method", "runs",
    "acquisitions", "seed", "no_target"``, ``"per_run"``: per run ``{"session",
    "fruits_with_picking_action", "successes_1st_attempt", "successes_within_two",
    "no_target"}``, ``"wall_s"``}``. ``out_dir`` must not hold a
    ``harvest.db`` already (ConfigError): a rerun would mix sessions.
    """
    _check(runs, acquisitions, method, seed)
    from pickpoint.data.synth import SceneGenerator, SynthParams
    from pickpoint.robot.harvest.log import HarvestLog
    from pickpoint.robot.harvest.log_schema import TargetRow
    from pickpoint.robot.harvest.picking import PickConfig

    out = Path(out_dir)
    db = out / "harvest.db"
    if db.exists():
        raise ConfigError(f"harvest-sim: {db} exists; give a new --out folder")
    out.mkdir(parents=True, exist_ok=True)
    params, config = SynthParams(), PickConfig()
    gen = SceneGenerator(params, seed)
    t0 = time.perf_counter()
    per_run: list[dict[str, Any]] = []
    with HarvestLog(db) as log:
        for r in range(runs):
            sid = log.start_session(
                "oracle", seed=seed,
                config={"run": r, "acquisitions": acquisitions, "frame_stride": FRAME_STRIDE,
                        "T_base_camera": T_BASE_CAMERA.tolist()},
                note=f"harvest-sim run {r + 1} of {runs}",
            )  # fmt: skip
            stats = Counter()
            for k in range(acquisitions):
                index = r * FRAME_STRIDE + k
                frame = gen.frame(index)
                res = _acquisition(frame, params, _world_seed(seed, r, k), config)
                row = log.add_frame(sid, frame.frame_id, float(k), T_BASE_CAMERA)
                trows = log.add_targets(row, [
                    TargetRow(i, "fruit", 1.0, tuple(float(v) for v in t.point_base_m),
                              float(t.diameter_m))
                    for i, t in enumerate(res["candidates"])
                ])  # fmt: skip
                recs = res["records"]
                if res["chosen"] is None:
                    stats["no_target"] += 1
                for rec in recs:
                    log.add_attempt(sid, rec, target_row=trows[res["chosen"]])
                if recs:
                    stats["fruits_with_picking_action"] += 1
                    ok = [x.attempt for x in recs if x.success]
                    stats["successes_1st_attempt"] += ok == [1]
                    stats["successes_within_two"] += bool(ok)
                if progress:
                    how = "no target" if not recs else " ".join(
                        "ok" if x.success else str(x.cause) for x in recs)  # fmt: skip
                    print(f"run {r + 1}/{runs} acquisition {k + 1}/{acquisitions}: "
                          f"{res['fruits']} ripe, {len(res['candidates'])} in reach: {how}",
                          flush=True)  # fmt: skip
            log.end_session(sid)
            per_run.append({"session": sid, "no_target": 0, **stats})
        wall = time.perf_counter() - t0
        meta = {"method": method, "runs": runs, "acquisitions": acquisitions, "seed": seed,
                "no_target": sum(p["no_target"] for p in per_run)}  # fmt: skip
        text, table = _table_md(log, wall, meta)
    (out / "table.md").write_text(text, encoding="utf-8")
    summary = {**meta, "per_run": per_run, "wall_s": wall}
    (out / "summary.json").write_text(
        json.dumps(summary, indent=2, default=float), encoding="utf-8"
    )
    if progress:
        s = table["summary"]
        rate = s["pooled_success_rate_pct"]
        print(f"harvest-sim: {s['successes_within_two']} of {s['fruits_with_picking_action']} "
              f"picked within two attempts ({'–' if rate is None else f'{rate:.1f}'} %), "
              f"{wall:.1f} s wall; wrote {db} and {out / 'table.md'}", flush=True)  # fmt: skip
    return {"db": db, "table_md": out / "table.md", "table": table, **summary}
