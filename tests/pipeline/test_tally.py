"""The per-session yield tally of ``pickpoint detect``: sums, yield.json, summary line."""

from __future__ import annotations

import doctest
import io
import json

import pytest
import torch

from pickpoint.errors import FileFormatError
from pickpoint.pipeline import HarvestResult, PerceptionConfig
from pickpoint.pipeline.commands import print_summary, run_detect
from pickpoint.pipeline.tally import (
    TALLY_SCHEMA,
    YIELD_FILE,
    YieldTally,
    record_yield,
    tally_counts,
    write_tally,
)
from tests.pipeline.conftest import write_pairs

NAMES4 = {0: "tomato_stem", 1: "stem", 2: "tomato", 3: "immature"}


def frames():
    return [
        HarvestResult.empty(frame_id="a", counts={"pickable": 2, "immature": 3}),
        HarvestResult.empty(frame_id="b"),  # a method that counts nothing for this frame
        HarvestResult.empty(frame_id="c", counts={"immature": 4, "pickable": 0}),
        HarvestResult.empty(frame_id="d", counts={"patches": 5}),
    ]


def test_the_docstring_example_holds():
    from pickpoint.pipeline import tally

    result = doctest.testmod(tally, verbose=False)
    assert result.attempted == 4 and result.failed == 0


def test_tally_sums_counts_over_frames_sorted_by_name():
    t = tally_counts(frames())
    assert t == YieldTally(frames=4, frames_counted=3,
                           counts={"immature": 7, "patches": 5, "pickable": 2})  # fmt: skip
    assert list(t.counts) == ["immature", "patches", "pickable"]
    assert t.line() == "yield over 3 frame(s): immature 7, patches 5, pickable 2"
    empty = tally_counts([HarvestResult.empty(), HarvestResult.empty()])
    assert empty == YieldTally(2, 0, {}) and not empty and empty.line() == ""
    assert tally_counts([]) == YieldTally(0, 0, {})


def test_yield_json_is_written_and_a_stale_one_removed_when_nothing_counts(tmp_path):
    path = write_tally(tmp_path, tally_counts(frames()[:3]))
    assert path == tmp_path / YIELD_FILE
    assert json.loads(path.read_text()) == {
        "schema": TALLY_SCHEMA, "frames": 3, "frames_counted": 2,
        "counts": {"immature": 7, "pickable": 2},
    }  # fmt: skip
    assert write_tally(tmp_path, tally_counts([HarvestResult.empty()])) is None
    assert not path.exists()  # the earlier run's tally does not outlive this run
    assert write_tally(tmp_path, YieldTally()) is None and not path.exists()


def test_a_tally_that_cannot_be_written_warns_instead_of_failing_the_run(tmp_path):
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("x")
    said: list[str] = []
    assert record_yield(blocked, frames(), said.append) is None
    assert len(said) == 1 and said[0].startswith("pickpoint detect: warning: ")
    assert "yield.json: cannot write the yield tally" in said[0]
    with pytest.raises(FileFormatError, match="cannot write the yield tally"):
        record_yield(blocked, frames())


def test_summary_prints_the_yield_line_only_when_something_counts(tmp_path):
    out = io.StringIO()
    print_summary(frames(), [], tmp_path, stream=out)
    lines = out.getvalue().splitlines()
    assert lines[-2] == "yield over 3 frame(s): immature 7, patches 5, pickable 2"
    assert lines[-1].startswith("4 frames, 0 targets, 0 failed")
    out = io.StringIO()
    print_summary([HarvestResult.empty(frame_id="x")], [], tmp_path, stream=out)
    assert not any(line.startswith("yield") for line in out.getvalue().splitlines())
    assert len(out.getvalue().splitlines()) == 3  # header, the frame, the total


def test_detect_over_a_folder_writes_the_sum_of_the_frames_counts(tmp_path, toy_rgbd, untrained):
    import pickpoint.models as pm

    folder = write_pairs(tmp_path / "in", ["f0", "f1"], toy_rgbd)
    torch.manual_seed(0)
    model = pm.create("yolo-tmppd", scale="n")
    model.model.names = dict(NAMES4)
    cfg = PerceptionConfig(imgsz=160)
    results, failures = run_detect(folder, tmp_path / "out", model=model, config=cfg,
                                   overlays=False, quiet=True)  # fmt: skip
    assert failures == [] and len(results) == 2
    lines = (tmp_path / "out" / "results.jsonl").read_text().splitlines()
    per_frame = [json.loads(line)["counts"] for line in lines]
    want = {k: sum(c[k] for c in per_frame) for k in ("immature", "pickable")}
    doc = json.loads((tmp_path / "out" / YIELD_FILE).read_text())
    assert doc == {"schema": TALLY_SCHEMA, "frames": 2, "frames_counted": 2, "counts": want}
    # the same folder again with a method that counts nothing: no yield.json is left behind
    run_detect(folder, tmp_path / "out", model=untrained, config=cfg, overlays=False, quiet=True)
    assert not (tmp_path / "out" / YIELD_FILE).exists()
