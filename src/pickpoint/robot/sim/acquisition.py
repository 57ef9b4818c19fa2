"""One image acquisition of the simulated harvest: perceive, choose, build the world, pick.

Used by :func:`pickpoint.robot.sim.harvest_sim.run_harvest_sim` (docs/robot.md, "The closed
loop (harvest-sim)"). For one fruit-task frame of :class:`~pickpoint.data.synth.SceneGenerator`
seen from the fixed viewing pose :data:`T_BASE_CAMERA`:

1. **Targets**: ``oracle`` - the ripe labelled fruits with their TRUE centres, diameters and
   ``fully_exposed`` flags (no perception errors); a detector method (``ctd``) - the targets of
   :class:`~pickpoint.pipeline.HarvestPerception` on the rendered frame
   (:mod:`~pickpoint.robot.sim.perceive`). Targets whose pre-grasp, grasp or pull-end pose is
   outside the arm's reach shell are not candidates.
2. **Choice**: the closest fully exposed candidate (seed 002 §2.4). With ``approach="clearance"``
   (ours, :mod:`pickpoint.robot.harvest.clearance`) each of the :data:`MAX_TRIED` closest gets
   the wrist roll and twist sense with the best margin against the depth image's points (the
   other targets are the neighbours that may be pushed aside), from the viewing pose along the
   line of sight; the first with a margin >= 0 is taken, none: no attempt (``blocked``).
   ``approach="straight"`` is the seed as written: horizontal fingers, no check.
3. **World**: :func:`~pickpoint.robot.sim.scene_world.scene_objects` of the same scene within
   0.2 m of the chosen point (every fruit, stems, stalks, leaflets); in oracle mode the target
   point is then the fruit's settled centre in the world.
4. **Pick**: :class:`~pickpoint.robot.harvest.planner.PickPlanner` with
   :class:`~pickpoint.robot.sim.MujocoArm` / :class:`~pickpoint.robot.sim.MujocoGripper`, one
   target, one or two attempts at the same point (seed 002 §3.4); with ``clearance``, a second
   attempt after a collision takes the plan's alternative roll or offset (ours). The world then
   says which fruit, if any, came off.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

__all__ = ["APPROACHES", "T_BASE_CAMERA", "run_acquisition", "truth_targets"]

#: Approach strategies: ours (depth-image clearance) and the seed's straight approach.
APPROACHES = ("clearance", "straight")
#: Exposed candidates planned per acquisition, closest first (the rest wait for the next view).
MAX_TRIED = 5
#: Radius of the world built around the chosen target, metres.
WORLD_RADIUS_M = 0.2

#: The fixed eye-in-hand viewing pose (base <- camera): camera centre at base (0.10, 0, 0.30) m,
#: optical axis (camera z) along base +x, camera x along base -y, image down (camera y) along
#: base -z. The synthetic vine stands 0.4-0.7 m deep, so the fruits land 0.5-0.8 m in front of
#: the base, inside the arm's reach shell (0.3-0.9 m).
T_BASE_CAMERA = np.array(
    [
        [0.0, 0.0, 1.0, 0.10],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 0.30],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def _to_base(p_cam) -> np.ndarray:
    return T_BASE_CAMERA[:3, :3] @ np.asarray(p_cam, dtype=np.float64) + T_BASE_CAMERA[:3, 3]


def truth_targets(frame, params) -> tuple[list[Any], list[Any]]:
    """The oracle's targets: ``(PickTarget list, FruitTarget list)`` of the ripe labelled fruits
    (:func:`~pickpoint.data.fruit_task.fruit_targets`), true centres in the base frame."""
    from pickpoint.data.fruit_task import fruit_targets
    from pickpoint.robot.harvest.interfaces import PickTarget

    ripe = [t for t in fruit_targets(frame, params) if t.labelled]
    targets = [
        PickTarget.from_camera(i, "fruit", _to_base(t.fruit.center_xyz_m), T_BASE_CAMERA,
                               diameter_m=2.0 * float(t.fruit.radius_m),
                               exposed=bool(t.fully_exposed), score=1.0)
        for i, t in enumerate(ripe)
    ]  # fmt: skip
    return targets, ripe


def _in_reach(arm_reach: tuple[float, float], target, config) -> bool:
    from pickpoint.robot.harvest.picking import grasp_pose, pre_grasp_pose, pull_pose, twist_angle

    T = grasp_pose(target)
    ends = (pre_grasp_pose(target, config), T, pull_pose(T, twist_angle(target, config),
                                                          config.pull_m))  # fmt: skip
    return all(arm_reach[0] <= float(np.linalg.norm(P[:3, 3])) <= arm_reach[1] for P in ends)


def _choose(cands, fruits, points, config, approach: str) -> tuple[Any, Any, bool]:
    """``(target with roll/twist, ApproachPlan or None, blocked)``: the closest exposed candidate
    (straight), or the closest whose best approach is clear (clearance). ``fruits``: the known
    fruits as ``(centre (3,), radius)`` in the base frame (the pushable neighbours)."""
    from pickpoint.robot.harvest.clearance import plan_approach

    origin = T_BASE_CAMERA[:3, 3]
    exposed = sorted((t for t in cands if t.exposed),
                     key=lambda t: (float(np.linalg.norm(t.point_base_m - origin)), -t.score,
                                    t.target_id))  # fmt: skip
    if not exposed:
        return None, None, False
    if approach == "straight":
        return exposed[0], None, False
    for t in exposed[:MAX_TRIED]:
        others = tuple(f for f in fruits if np.linalg.norm(f[0] - t.point_base_m) > 1e-3)
        back = float(np.linalg.norm(t.point_base_m - origin))
        plan = plan_approach(t, points, config, neighbours=others, start_back_m=back)
        if plan.margin_m >= 0.0:
            return plan.target, plan, False
    return None, None, True


def _radius(t) -> float:
    return 0.012 if np.isnan(t.diameter_m) else t.diameter_m / 2


def _viewing_hand_pose(target) -> np.ndarray:
    """The hand at the viewing pose: at the camera centre, already turned to the grasp's
    orientation (the eye-in-hand camera looks along the approach line)."""
    from pickpoint.robot.harvest.picking import grasp_pose

    T = grasp_pose(target)
    T[:3, 3] = T_BASE_CAMERA[:3, 3]
    return T


def _match(world, point) -> int | None:
    """Index of the world fruit whose surface holds ``point`` within 1 cm, else None."""
    best, best_d = None, np.inf
    for i, f in enumerate(world.fruits):
        d = float(np.linalg.norm(world.fruit_pose(i)[:3, 3] - point)) - f.radius_m
        if d < best_d:
            best, best_d = i, d
    return best if best_d <= 0.01 else None


def run_acquisition(
    frame, params, world_seed: int, config, method: str = "oracle", approach: str = "clearance",
    perceive=None, reach_m: tuple[float, float] = (0.3, 0.9), recorder=None,
) -> dict[str, Any]:  # fmt: skip
    """One acquisition (module docstring). ``perceive``: a
    :class:`~pickpoint.robot.sim.perceive.LoopPerception` for a detector method. ``recorder``:
    an object with ``attach(world, planner, target)`` called before the pick (e.g.
    :class:`~pickpoint.robot.sim.strip.StripRecorder`).

    Returns a dict: ``truth`` (ripe labelled fruits), ``truth_exposed_in_reach`` (of those,
    fully exposed and in reach), ``targets`` (the method's targets), ``candidates`` (in reach),
    ``chosen`` (index into candidates, or None), ``blocked`` (exposed candidates but none with a
    clear approach), ``plan`` (:class:`ApproachPlan` or None), ``records`` (AttemptRecords),
    ``grasped`` (``"ripe"`` (a labelled ripe fruit), ``"other"`` or ``"none"``: what came off),
    ``target_fruit`` (which world fruit the chosen point lies on: ``"ripe"``, ``"other"``,
    ``"none"``), ``world`` (the HarvestWorld, or None), ``sim_time_s``.
    """
    from pickpoint.robot.harvest.planner import PickPlanner
    from pickpoint.robot.sim import HarvestWorld, MujocoArm, MujocoGripper
    from pickpoint.robot.sim.scene_world import depth_points_base, scene_objects

    truth, ripe = truth_targets(frame, params)
    if method == "oracle":
        targets = truth
    else:
        targets = perceive(frame)
    exposed_in_reach = sum(t.exposed and _in_reach(reach_m, t, config) for t in truth)
    out: dict[str, Any] = {"truth": len(truth), "targets": len(targets), "candidates": [],
                           "chosen": None, "blocked": False, "plan": None, "records": [],
                           "grasped": "none", "target_fruit": "none", "world": None,
                           "truth_exposed_in_reach": exposed_in_reach}  # fmt: skip
    cands = [t for t in targets if _in_reach(reach_m, t, config)]
    out["candidates"] = cands
    if not cands:
        return out
    points = depth_points_base(frame.depth_mm, frame.intrinsics, T_BASE_CAMERA)
    if method == "oracle":  # the ground truth knows every fruit, of any ripeness
        fruits = [(_to_base(f.center_xyz_m), float(f.radius_m)) for f in frame.labels.fruits]
    else:  # the detector knows the ripe ones it found
        fruits = [(t.point_base_m, _radius(t)) for t in targets]
    chosen, plan, blocked = _choose(cands, fruits, points, config, approach)
    out["blocked"], out["plan"] = blocked, plan
    if chosen is None:
        return out
    out["chosen"] = next(i for i, t in enumerate(cands) if t.target_id == chosen.target_id)
    objs = scene_objects(frame, T_BASE_CAMERA, chosen.point_base_m, WORLD_RADIUS_M)
    world = HarvestWorld(objs.fruits, objs.leaves, seed=world_seed, stems=objs.stems,
                         hand_pose=_viewing_hand_pose(chosen))  # fmt: skip
    out["world"] = world
    ripe_inst = {int(t.fruit.inst) for t in ripe}
    on = _match(world, chosen.point_base_m)
    if on is not None:
        out["target_fruit"] = "ripe" if objs.fruit_inst[on] in ripe_inst else "other"
        if method == "oracle":  # the fruit's settled centre: the truth the world holds
            chosen = replace(chosen, point_base_m=world.fruit_pose(on)[:3, 3])
    # the finger-force guard stops a motion at 95 % of the cap (the cap is never passed)
    arm = MujocoArm(world, reach_m=reach_m, finger_guard_n=0.95 * config.force_cap_n)
    gripper = MujocoGripper(world)

    # the planner times its steps on the simulated clock, never the machine's wall clock
    def retarget(t, failed):  # after a collision: the same point, the other way in (ours)
        alt = plan.alternative if plan is not None else None
        if failed.cause != "collision" or alt is None:
            return t
        return replace(alt, point_base_m=t.point_base_m)

    planner = PickPlanner(arm, gripper, config, clock=lambda: world.time_s, retarget=retarget)
    if recorder is not None:
        recorder.attach(world, planner, chosen)
    out["records"] = planner.pick(chosen)
    off = [i for i in range(len(world.fruits)) if not world.fruit_attached(i)]
    if off:
        out["grasped"] = "ripe" if any(objs.fruit_inst[i] in ripe_inst for i in off) else "other"
    out["sim_time_s"] = world.time_s
    return out
