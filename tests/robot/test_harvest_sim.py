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

N = 3


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    return run_harvest_sim(tmp_path_factory.mktemp("a"), runs=1, acquisitions=N, progress=False)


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


def test_perception_methods_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="perception in the loop"):
        run_harvest_sim(tmp_path, runs=1, acquisitions=1, method="ctd", progress=False)
    assert not (tmp_path / "harvest.db").exists()


def test_cli_registers_harvest_sim():
    from pickpoint.robot.sim.commands import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["harvest-sim", "--out", "x", "--runs", "2", "--quiet"])
    assert (args.runs, args.acquisitions, args.method, args.seed, args.quiet) == (
        2, 80, "oracle", 0, True)  # fmt: skip
