"""``pickpoint experiment nms`` and ``ctd-compare``: argument and dataset checks, one tiny run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pickpoint.cli import main


@pytest.fixture(scope="module")
def fruit_sets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("fruitsets")
    out = {}
    for enc, seed in (("ctd", 1), ("rgb", 1), ("bgrd", 2)):  # bgrd: other frames on purpose
        d = root / enc
        assert main(["synth", "--task", "fruit", "--encoding", enc, "--out", str(d), "--n", "3",
                     "--seed", str(seed), "--size", "160x120", "--split", "1:1:1",
                     "--quiet"]) == 0  # fmt: skip
        out[enc] = d / "data.yaml"
    return out


def test_ctd_compare_refuses_datasets_of_other_frames(fruit_sets, tmp_path, capsys):
    rc = main(["experiment", "ctd-compare", "--data", str(fruit_sets["ctd"]), "--data-rgb",
               str(fruit_sets["rgb"]), "--data-rgbd", str(fruit_sets["bgrd"]), "--epochs", "1",
               "--out", str(tmp_path / "x")])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2
    assert "the bgrd dataset" in err and "does not have the same label files" in err


def test_ctd_compare_needs_all_three_datasets(fruit_sets, capsys):
    rc = main(["experiment", "ctd-compare", "--data", str(fruit_sets["ctd"])])
    assert rc == 2 and "give --data (ctd), --data-rgb and --data-rgbd" in capsys.readouterr().err


def test_nms_needs_a_model(fruit_sets, capsys):
    rc = main(["experiment", "nms", "--data", str(fruit_sets["ctd"])])
    assert rc == 2 and "give the trained model with --model PATH.pt" in capsys.readouterr().err


def test_nms_experiment_scores_every_row_on_the_same_candidates(fruit_sets, tmp_path):
    from pickpoint.pipeline.weights import default_weights

    out = tmp_path / "nms"
    rc = main(["experiment", "nms", "--model", str(default_weights("ctd")), "--data",
               str(fruit_sets["ctd"]), "--imgsz", "160", "--out", str(out)])  # fmt: skip
    assert rc == 0
    records = json.loads((out / "records.json").read_text())
    assert [r["nms"] for r in records[:6]] == ["regular", "weighted", "diou", "ciou", "soft", "cwd"]
    assert len({r["candidates_per_frame"] for r in records}) == 1  # the same candidates
    for r in records:
        assert 0.0 <= r["map50"] <= 1.0 and 0.0 <= r["accuracy"] <= r["recall"] <= 1.0
    assert "| Classness + CWD (CTD) | cwd | replace |" in (out / "table.md").read_text()
