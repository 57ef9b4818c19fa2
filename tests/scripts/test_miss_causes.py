"""scripts/starbl_miss_causes.py: every missed pickable bunch gets one cause, every false target
one kind; constant second looks make the answer known."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from pickpoint.cli import main
from pickpoint.models.second_look import build_net
from pickpoint.models.second_look_runtime import attach_second_look, make_state
from pickpoint.pipeline.weights import default_weights

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.fixture(scope="module")
def script():
    sys.path.insert(0, str(SCRIPTS))
    try:
        import starbl_miss_causes

        yield starbl_miss_causes
    finally:
        sys.path.remove(str(SCRIPTS))


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("mc") / "set"
    assert main(["synth", "--out", str(out), "--n", "8", "--seed", "5", "--size", "640x480",
                 "--split", "4:4:0", "--quiet"]) == 0  # fmt: skip
    return str(out / "data.yaml")


def _look(tmp_path, logits, min_score, name):
    """A second look whose network ignores its input: constant class logits, no offset."""
    net = build_net(4, 64)
    with torch.no_grad():
        net.head[-1].weight.zero_()
        net.head[-1].bias.copy_(torch.tensor([*logits, 0.0, 0.0]))
    state = make_state(net, 4, 64, min_score, "classify", "constant", "none")
    return str(attach_second_look(default_weights(), tmp_path / name, state))


def test_a_look_that_calls_everything_non_pickable_misses_every_bunch_that_way(
    script, tiny_set, tmp_path
):
    # classify: every target non-pickable with probability e^2 / (e^2 + 2) = 0.787 >= 0.5
    w = _look(tmp_path, [0.0, 2.0, 0.0], 0.5, "np.pt")
    r = script.causes(w, tiny_set, "val")
    assert r["pickable_bunches"] > 0 and r["false_pickable"] == {}
    assert sum(r["missed"].values()) == r["pickable_bunches"]
    assert set(r["missed"]) <= {"called non-pickable", "no candidate", "grouped away"}
    assert r["missed"].get("called non-pickable", 0) > 0


def test_a_threshold_no_score_reaches_leaves_every_miss_under_it(script, tiny_set, tmp_path):
    # classify: pickable with probability e^1 / (e^1 + 2) = 0.576 < 0.9 everywhere
    w = _look(tmp_path, [1.0, 0.0, 0.0], 0.9, "hi.pt")
    r = script.causes(w, tiny_set, "val")
    assert r["false_pickable"] == {}
    assert sum(r["missed"].values()) == r["pickable_bunches"]
    assert r["missed"].get("score under threshold", 0) > 0
    assert "called non-pickable" not in r["missed"]
    # and at a threshold every score passes, no miss is a score or a class call
    w = _look(tmp_path, [1.0, 0.0, 0.0], 0.5, "lo.pt")
    r = script.causes(w, tiny_set, "val")
    assert not {"score under threshold", "called non-pickable"} & set(r["missed"])
