"""Seed 003 Table 7's runner (pickpoint.eval.seed003_segmentation): verdict rule, resumption."""

from __future__ import annotations

import json

import pytest
import torch

from pickpoint.errors import ConfigError
from pickpoint.eval.seed003_segmentation import (
    NOISE_FLOOR,
    run_segmentation_study,
    segmentation_table,
    verdict,
)


def _rec(variant, miou):
    return {"row": variant, "variant": variant, "miou": miou, "fwiou": 0.9, "iou_branch": 0.5,
            "params_m": 1.0}  # fmt: skip


def test_verdict_compares_resdense_focal_with_the_best_other_row():
    others = [_rec("resnet-ce", 0.70), _rec("resnet-focal", 0.75)]
    v = verdict([*others, _rec("resdense-focal", 0.80)])
    assert v["verdict"] == "supported" and v["best_other"] == "resnet-focal"
    assert v["difference"] == pytest.approx(0.05)
    assert verdict([*others, _rec("resdense-focal", 0.70)])["verdict"] == "not supported"
    close = verdict([*others, _rec("resdense-focal", 0.75 + NOISE_FLOOR / 2)])
    assert close["verdict"] == "not distinguishable at this budget"
    assert verdict(others)["verdict"] == "not measured"


def test_table_puts_the_papers_figures_beside_its_best_row():
    table = segmentation_table([_rec("resnet-ce", 0.7), _rec("resdense-focal", 0.8)])
    assert "| resdense-focal | 1.00 | 0.800 | 0.900 | 0.500 | 0.797 | 0.982 |" in table
    assert "| resnet-ce | 1.00 | 0.700 | 0.900 | 0.500 | - | - |" in table


def test_study_trains_scores_and_reuses_finished_rows(tmp_path):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_seg_train import make_dataset

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        data = make_dataset(tmp_path / "seg", n_train=4, n_val=2, size=64)
        out = tmp_path / "study"
        recs = run_segmentation_study(data, out, ["resnet-focal"], split="val", epochs=1,
                                      imgsz=64, crop=64, batch=2)  # fmt: skip
        assert [r["variant"] for r in recs] == ["resnet-focal"] and recs[0]["images"] == 2
        assert 0.0 <= recs[0]["miou"] <= 1.0 and recs[0]["params_m"] == pytest.approx(12.33, 0.01)
        done = json.loads((out / "runs" / "resnet-focal" / "metrics.json").read_text())
        assert done == recs[0]
        # a finished row is read back, not trained again (its metrics.json is the record)
        (out / "runs" / "resnet-focal" / "weights" / "best.pt").unlink()
        assert run_segmentation_study(data, out, ["resnet-focal"], split="val") == recs
        assert json.loads((out / "verdicts.json").read_text())[0]["verdict"] == "not measured"
        assert "ResNet-Focal" in (out / "table.md").read_text()
        with pytest.raises(ConfigError, match="unknown variants"):
            run_segmentation_study(data, out, ["unet"])
    finally:
        torch.set_num_threads(threads)
