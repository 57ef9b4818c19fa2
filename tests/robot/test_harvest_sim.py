"""The closed harvest loop in simulation (pickpoint.robot.sim.harvest_sim; docs/robot.md,
"The closed loop (harvest-sim)")."""

from __future__ import annotations

import argparse
import re

import pytest

pytest.importorskip("mujoco")

from pickpoint.errors import ConfigError  # noqa: E402
from pickpoint.robot.harvest.log import HarvestLog  # noqa: E402
from pickpoint.robot.sim.harvest_sim import run_harvest_sim  # noqa: E402

N = 4


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    return run_harvest_sim(tmp_path_factory.mktemp("a"), runs=1, acquisitions=N, progress=False,
                           strip=True)  # fmt: skip


def test_strip_shows_the_camera_view_and_every_step_of_the_first_success(sim):
    import cv2

    from pickpoint.robot.sim.strip import PANEL

    img = cv2.imread(str(sim["db"].parent / "strip.png"))
    assert img is not None and img.shape[1] == 4 * PANEL[0] and img.shape[0] % PANEL[1] == 0
    with HarvestLog(sim["db"], create=False) as log:
        first = next(r for r in log.attempts(1) if r.success)
    assert first.attempt == 1  # one attempt: pregrasp open approach grip twist check retreat
    panels = 2 + 7  # camera view, start, one per step
    rows = img.shape[0] // PANEL[1]
    assert rows == -(-panels // 4)
    last = img[(rows - 1) * PANEL[1] :, (panels - 1) % 4 * PANEL[0] :][:, : PANEL[0]]
    assert last.std() > 5  # a picture, not the blank filler
    filler = img[(rows - 1) * PANEL[1] :, -PANEL[0] :]
    assert (filler == 255).all()


def test_log_holds_one_session_of_three_frames(sim):
    with HarvestLog(sim["db"], create=False) as log:
        (s,) = log.sessions()
        assert s.method == "oracle" and s.ended_utc is not None
        assert len(log.frames(s.id)) == N
        rows = log.attempt_rows(s.id)
    by_target: dict[int, list] = {}
    for a in rows:
        by_target.setdefault(a.target_row, []).append(a.record)
    assert 1 <= len(by_target) <= N  # one target per acquisition at most
    for recs in by_target.values():
        assert [r.attempt for r in recs] in ([1], [1, 2])
        if len(recs) == 2:
            assert not recs[0].success
        for r in recs:
            assert r.max_force_n <= 10.5 and all(f <= 10.5 for f in r.forces_n)


def test_table_md_counts_match_the_db(sim):
    text = sim["table_md"].read_text(encoding="utf-8")
    m = re.search(r"^\| 1 \| (\d+) \| (\d+) \| (\d+) \| ", text, re.M)
    assert m, text
    fruits, first, within = map(int, m.groups())
    with HarvestLog(sim["db"], create=False) as log:
        (s,) = log.sessions()
        recs = log.attempts(s.id)
    assert first == sum(r.success and r.attempt == 1 for r in recs)
    assert within == sum(r.success for r in recs)
    assert fruits == sum(r.attempt == 1 for r in recs)
    run = sim["per_run"][0]
    assert (run["fruits_with_picking_action"], run["successes_1st_attempt"],
            run["successes_within_two"]) == (fruits, first, within)  # fmt: skip


def test_same_seed_same_counts(sim, tmp_path):
    again = run_harvest_sim(tmp_path / "b", runs=1, acquisitions=N, progress=False)
    assert again["per_run"] == sim["per_run"]
    with HarvestLog(sim["db"], create=False) as a, HarvestLog(again["db"], create=False) as b:
        assert a.attempts(1) == b.attempts(1)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"method": "starbl"}, "cutting end effector"),
        ({"approach": "zigzag"}, "approach 'zigzag'"),
        ({"runs": 0}, r"runs must be an int in \[1, 1000\]"),
        ({"seed": -1}, "seed must be an int >= 0"),
    ],
)
def test_bad_arguments_are_refused_before_anything_is_written(tmp_path, kwargs, message):
    with pytest.raises(ConfigError, match=message):
        run_harvest_sim(tmp_path, **{"runs": 1, "acquisitions": 1, "progress": False, **kwargs})
    assert not (tmp_path / "harvest.db").exists()


def test_cli_registers_harvest_sim():
    from pickpoint.robot.sim.commands import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["harvest-sim", "--out", "x", "--runs", "2", "--quiet"])
    assert (args.runs, args.acquisitions, args.method, args.seed, args.quiet) == (
        2, 80, "oracle", 0, True)  # fmt: skip


def test_loop_perception_maps_the_detector_result_to_base_frame_targets():
    import numpy as np

    from pickpoint.data.synth import SceneGenerator, SynthParams
    from pickpoint.robot.sim.acquisition import T_BASE_CAMERA
    from pickpoint.robot.sim.perceive import LoopPerception

    frame = SceneGenerator(SynthParams(), 0).frame(3)
    perceive = LoopPerception("ctd", T_BASE_CAMERA)
    targets = perceive(frame)
    r = perceive.last_result
    finite = [i for i in range(len(r)) if np.all(np.isfinite(r.xyz_camera[i]))]
    assert len(targets) == len(finite) >= 5
    for t in targets:
        i = t.target_id
        want = T_BASE_CAMERA[:3, :3] @ r.xyz_camera[i] + T_BASE_CAMERA[:3, 3]
        assert t.point_base_m == pytest.approx(want)
        assert t.diameter_m == pytest.approx(float(r.attributes["diameter_m"][i]))
        assert t.exposed == bool(r.attributes["x_fully_exposed"][i] > 0.5)
    with pytest.raises(ConfigError, match="no perception in the loop"):
        LoopPerception("starbl", T_BASE_CAMERA)


def test_ctd_in_the_loop_runs_and_counts(tmp_path):
    res = run_harvest_sim(tmp_path, runs=1, acquisitions=4, method="ctd", progress=False)
    run = res["per_run"][0]
    acted = run["fruits_with_picking_action"]
    assert acted + run["no_target"] + run["blocked"] == 4
    with HarvestLog(res["db"], create=False) as log:
        (s,) = log.sessions()
        assert s.method == "ctd" and len(log.frames(s.id)) == 4
        assert sum(r.attempt == 1 for r in log.attempts(s.id)) == acted
    text = res["table_md"].read_text(encoding="utf-8")
    assert "shipped YOLOv7-tiny-CTD" in text and "missed detection" in text


def test_a_target_without_a_diameter_is_logged_with_null(tmp_path):
    import math

    from pickpoint.robot.harvest.interfaces import PickTarget
    from pickpoint.robot.harvest.log_schema import TargetRow
    from pickpoint.robot.sim.harvest_sim import target_row

    t = PickTarget(3, "fruit", [0.5, 0.0, 0.3], [1.0, 0.0, 0.0], score=0.7)
    assert math.isnan(t.diameter_m)
    row = target_row(3, t, TargetRow)
    assert row.diameter_m is None and row.point_base_m == (0.5, 0.0, 0.3)
    with HarvestLog(tmp_path / "x.db") as log:
        sid = log.start_session("ctd")
        frame = log.add_frame(sid, "f0", 0.0)
        log.add_targets(frame, [row])
        assert log.targets(frame)[0]["diameter_m"] is None
