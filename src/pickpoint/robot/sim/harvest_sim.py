"""The closed harvest loop in simulation: seed 002 §3.4 Table 4 on synthetic scenes.

``pickpoint harvest-sim`` (docs/robot.md, "The closed loop (harvest-sim)"). Seed 002 §3.4 ran
five runs of 80 image acquisitions; for each acquisition the robot picked one fruit (the closest
fully exposed one, §2.4), with a second try "with the same positioning coordinates" after a
first failure, and counted fruits with a picking action, successes on the 1st attempt, on the
2nd attempt (cumulative) and the success rate. :func:`run_harvest_sim` does the same:

1. **Scene**: one fruit-task frame per acquisition from
   :class:`~pickpoint.data.synth.SceneGenerator` (default :class:`SynthParams`, generator seed
   ``seed``, frame index ``run * FRAME_STRIDE + acquisition``: every (run, acquisition) is its
   own ``numpy.random.default_rng([seed, index])`` stream), seen from the fixed viewing pose
   :data:`~pickpoint.robot.sim.acquisition.T_BASE_CAMERA`.
2. **Perceive, choose, build, pick**: :func:`~pickpoint.robot.sim.acquisition.run_acquisition`
   - targets from the ground truth (``oracle``) or from the shipped detector on the rendered
   frame (``ctd``, :mod:`~pickpoint.robot.sim.perceive`); the approach (``clearance``: ours,
   ``straight``: the seed as written); the MuJoCo world of the same scene; one or two attempts.
   World seeds come from ``SeedSequence([seed, run, acquisition])``.
3. **Re-perceive**: the next acquisition is a new view (a new frame), as in seed 002, where the
   platform takes a new image after each pick; the retry of a failed first attempt uses the
   same coordinates (§3.4), not a new image.
4. **Log**: ``out_dir/harvest.db`` (:class:`~pickpoint.robot.harvest.log.HarvestLog`), one
   session per run, every frame with ``T_BASE_CAMERA``, its candidate targets and the attempts;
   ``out_dir/table.md`` (:mod:`~pickpoint.robot.sim.harvest_table`) and ``summary.json``.

Deterministic by ``seed`` (MuJoCo is deterministic on one machine).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.robot.sim.acquisition import APPROACHES, T_BASE_CAMERA

__all__ = ["FRAME_STRIDE", "METHODS", "T_BASE_CAMERA", "run_harvest_sim"]

#: Target sources: the ground truth, and the detectors that run in the loop.
METHODS = ("oracle", "ctd")
#: Frame index of (run r, acquisition k) = r * FRAME_STRIDE + k.
FRAME_STRIDE = 10_000
#: Per-run counters of summary.json, beside Table 4's columns.
COUNTERS = ("fruits_with_picking_action", "successes_1st_attempt", "successes_within_two",
            "no_target", "blocked", "missed_detection", "acquisitions_with_truth",
            "wrong_target", "grasped_other")  # fmt: skip


def _check(runs: int, acquisitions: int, method: str, seed: int, approach: str) -> None:
    if method not in METHODS:
        raise ConfigError(
            f"harvest-sim: method {method!r} is not available; choose one of "
            f"{', '.join(METHODS)} (starbl's bunches need a cutting end effector in the "
            "simulator, which is not built: docs/robot.md)"
        )
    if approach not in APPROACHES:
        raise ConfigError(f"harvest-sim: approach {approach!r} is not one of "
                          f"{', '.join(APPROACHES)}")  # fmt: skip
    for name, v, hi in (("runs", runs, 1000), ("acquisitions", acquisitions, FRAME_STRIDE)):
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= hi:
            raise ConfigError(f"harvest-sim: {name} must be an int in [1, {hi}], got {v!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"harvest-sim: seed must be an int >= 0, got {seed!r}")


def _world_seed(seed: int, run: int, k: int) -> int:
    return int(np.random.SeedSequence([seed, run, k]).generate_state(1)[0])


def _count(stats: Counter, res: dict[str, Any], method: str) -> None:
    recs = res["records"]
    stats["acquisitions_with_truth"] += res["truth_exposed_in_reach"] > 0
    if res["chosen"] is None:
        stats["blocked" if res["blocked"] else "no_target"] += 1
        exposed = any(t.exposed for t in res["candidates"])
        if method != "oracle" and res["truth_exposed_in_reach"] > 0 and not exposed:
            stats["missed_detection"] += 1
        return
    stats["wrong_target"] += res["target_fruit"] != "ripe"
    stats["grasped_other"] += res["grasped"] == "other"
    if recs:
        stats["fruits_with_picking_action"] += 1
        ok = [x.attempt for x in recs if x.success]
        stats["successes_1st_attempt"] += ok == [1]
        stats["successes_within_two"] += bool(ok)


def target_row(i: int, t, row_type):
    """The log row of candidate ``i`` (a PickTarget): an unknown diameter (NaN, e.g. a detection
    without depth across the fruit) is logged as NULL."""
    d = float(t.diameter_m)
    return row_type(i, t.kind, float(t.score), tuple(float(v) for v in t.point_base_m),
                    None if np.isnan(d) else d)  # fmt: skip


def _line(r: int, runs: int, k: int, n: int, res: dict[str, Any]) -> str:
    recs = res["records"]
    how = ("blocked" if res["blocked"] else "no target") if not recs else " ".join(
        "ok" if x.success else str(x.cause) for x in recs)  # fmt: skip
    return (f"run {r + 1}/{runs} acquisition {k + 1}/{n}: {res['truth']} ripe, "
            f"{res['targets']} targets, {len(res['candidates'])} in reach: {how}")  # fmt: skip


def run_harvest_sim(
    out_dir: str | Path,
    runs: int = 5,
    acquisitions: int = 80,
    method: str = "oracle",
    seed: int = 0,
    progress: bool = True,
    approach: str = "clearance",
    weights: str | Path | None = None,
    verbose: bool = False,
    strip: bool = False,
) -> dict[str, Any]:
    """Run the closed loop (module docstring) and write ``harvest.db``, ``table.md`` and
    ``summary.json`` into ``out_dir``.

    Returns ``{"db", "table_md", "table"`` (:func:`sessions_table`), ``"method", "approach",
    "runs", "acquisitions", "seed"``, the summed :data:`COUNTERS`, ``"per_run"`` (the counters
    per run with its ``"session"``), ``"perception_s", "wall_s"}``. ``out_dir`` must not hold a
    ``harvest.db`` already (ConfigError): a rerun would mix sessions. ``progress``: a bar on a
    terminal; ``verbose``: one line per acquisition; ``strip``: also write ``strip.png``, the
    first acquisition with a success replayed with pictures (:mod:`~pickpoint.robot.sim.strip`;
    the replay is deterministic, so it is the same cycle).
    """
    _check(runs, acquisitions, method, seed, approach)
    from pickpoint.data.synth import SceneGenerator, SynthParams
    from pickpoint.progress import progress as bar_of
    from pickpoint.progress import write
    from pickpoint.robot.harvest.log import HarvestLog
    from pickpoint.robot.harvest.log_schema import TargetRow
    from pickpoint.robot.harvest.picking import PickConfig
    from pickpoint.robot.sim.acquisition import run_acquisition
    from pickpoint.robot.sim.harvest_table import table_markdown

    out = Path(out_dir)
    db = out / "harvest.db"
    if db.exists():
        raise ConfigError(f"harvest-sim: {db} exists; give a new --out folder")
    perceive = None
    if method != "oracle":
        from pickpoint.robot.sim.perceive import LoopPerception

        perceive = LoopPerception(method, T_BASE_CAMERA, weights)
    out.mkdir(parents=True, exist_ok=True)
    params, config = SynthParams(), PickConfig()
    gen = SceneGenerator(params, seed)
    t0 = time.perf_counter()
    per_run: list[dict[str, Any]] = []
    bar = bar_of(runs * acquisitions, "harvest-sim", enabled=progress, unit="acquisition")
    with HarvestLog(db) as log:
        for r in range(runs):
            sid = log.start_session(
                method, seed=seed,
                config={"run": r, "acquisitions": acquisitions, "frame_stride": FRAME_STRIDE,
                        "approach": approach, "T_base_camera": T_BASE_CAMERA.tolist()},
                note=f"harvest-sim run {r + 1} of {runs}",
            )  # fmt: skip
            stats: Counter[str] = Counter({c: 0 for c in COUNTERS})
            first_success = None
            for k in range(acquisitions):
                frame = gen.frame(r * FRAME_STRIDE + k)
                res = run_acquisition(frame, params, _world_seed(seed, r, k), config, method,
                                      approach, perceive)  # fmt: skip
                row = log.add_frame(sid, frame.frame_id, float(k), T_BASE_CAMERA)
                trows = log.add_targets(
                    row, [target_row(i, t, TargetRow) for i, t in enumerate(res["candidates"])]
                )
                for rec in res["records"]:
                    log.add_attempt(sid, rec, target_row=trows[res["chosen"]])
                _count(stats, res, method)
                if strip and first_success is None and any(x.success for x in res["records"]):
                    first_success = (r, k)
                    from pickpoint.robot.sim.strip import render_strip

                    render_strip(out / "strip.png", {
                        "seed": seed, "frame_index": r * FRAME_STRIDE + k,
                        "world_seed": _world_seed(seed, r, k), "method": method,
                        "approach": approach, "weights": None if weights is None else str(weights),
                        "causes": [x.cause for x in res["records"]]})  # fmt: skip
                    strip = False
                bar.update()
                if verbose:
                    write(_line(r, runs, k, acquisitions, res))
            log.end_session(sid)
            per_run.append({"session": sid, **stats})
        bar.close()
        wall = time.perf_counter() - t0
        totals = {c: sum(p[c] for p in per_run) for c in COUNTERS}
        meta = {"method": method, "approach": approach, "runs": runs,
                "acquisitions": acquisitions, "seed": seed, **totals,
                "perception_s": perceive.seconds if perceive else 0.0}  # fmt: skip
        text, table = table_markdown(log, wall, meta)
    (out / "table.md").write_text(text, encoding="utf-8")
    summary = {**meta, "per_run": per_run, "wall_s": wall}
    (out / "summary.json").write_text(
        json.dumps(summary, indent=2, default=float), encoding="utf-8"
    )
    return {"db": db, "table_md": out / "table.md", "table": table, **summary}
