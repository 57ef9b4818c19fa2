import json

import pytest

from pickpoint.cli import main
from pickpoint.eval.experiments import ABLATION_GRID
from pickpoint.eval.report import aggregate


def test_ablation_grid_is_seed000_table1():
    names = [r.name for r in ABLATION_GRID]
    assert names == ["Baseline", "+D", "+S", "+C", "+L", "+D+S", "+S+C", "+D+C", "+D+S+C",
                     "Full (StarBL-YOLO)"]  # fmt: skip
    by = {r.name: r for r in ABLATION_GRID}
    assert by["+D"].channels == 4 and by["+S"].channels == 3 and by["+L"].kpt_loss == "l1"
    assert (by["Full (StarBL-YOLO)"].model, by["Full (StarBL-YOLO)"].kpt_loss) == (
        "starbl-yolo",
        "l1",
    )


def test_aggregate_mean_and_std_over_seeds():
    recs = [{"row": "A", "seed": s, "p_map50": v, **dict.fromkeys(
        ["p_map50_95", "np_map50", "np_map50_95", "pp_map50", "pp_map50_95", "rmse_px", "r2",
         "params_m", "gflops"], 1.0)} for s, v in ((0, 0.5), (1, 0.7))]  # fmt: skip
    (a,) = aggregate(recs)
    assert a["p_map50"] == pytest.approx(0.6) and a["p_map50_std"] == pytest.approx(0.1)


@pytest.mark.slow
def test_compare_runner_writes_every_table_and_plot(tmp_path, capsys):
    data = tmp_path / "ds"
    assert main(["synth", "--out", str(data), "--n", "4", "--seed", "0", "--size", "160x120",
                 "--split", "2:1:1"]) == 0  # fmt: skip
    out = tmp_path / "exp"
    code = main(["experiment", "compare", "--models", "yolov8n-pose-rgbd", "starbl-yolo",
                 "--data", str(data / "data.yaml"), "--epochs", "1", "--imgsz", "64",
                 "--batch", "2", "--out", str(out)])  # fmt: skip
    assert code == 0
    for name in ("table.md", "table.csv", "report.md", "pr_curves.png", "error_histogram.png",
                 "overlay_0.png"):  # fmt: skip
        assert (out / name).is_file(), name
    md = (out / "table.md").read_text()
    assert "| starbl-yolo |" in md and "PP-mAP50-95" in md
    rec = json.loads((out / "runs" / "starbl_yolo-s0" / "metrics.json").read_text())
    assert rec["params_m"] == pytest.approx(2.72, abs=0.01)
    assert "![pr_curves](pr_curves.png)" in (out / "report.md").read_text()
    # Resumable: a second call reuses metrics.json instead of training again.
    assert main(["experiment", "compare", "--models", "yolov8n-pose-rgbd", "starbl-yolo",
                 "--data", str(data / "data.yaml"), "--epochs", "1", "--imgsz", "64",
                 "--batch", "2", "--out", str(out)]) == 0  # fmt: skip
    # ... but not under other settings, which would mix schedules in one table.
    code = main(["experiment", "compare", "--models", "starbl-yolo", "--data",
                 str(data / "data.yaml"), "--epochs", "2", "--imgsz", "64", "--batch", "2",
                 "--out", str(out)])  # fmt: skip
    assert code == 2 and "other settings" in capsys.readouterr().err
