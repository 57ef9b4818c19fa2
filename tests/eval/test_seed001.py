"""Seed 001 evaluation: Eq. 1-2 mAP-kp, P/R/F1, Fig. 12 histogram, verdicts, one runner pass.

Every expected number is computed by hand in the comments next to it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.eval import Instances
from pickpoint.eval.coco import oks
from pickpoint.eval.seed001 import (
    HIST_LABELS,
    best_conf,
    coco_sigmas,
    eq1_oks,
    map_kp,
    picking_point_errors,
    prf_by_class,
    tmppd_metrics,
)
from pickpoint.eval.tmppd_claims import verdicts, verdicts_markdown
from pickpoint.eval.tmppd_runs import STUDIES

from ._tomato_data import PICKABLE_PER_IMAGE, write_tomato_dataset

NO = (0.0, 0.0)


def inst(boxes, classes, kpts, vis=None, scores=None):
    return Instances(np.array(boxes, float), np.array(classes), None if scores is None else
                     np.array(scores, float), np.array(kpts, float), vis)  # fmt: skip


def test_eq1_oks_is_the_papers_formula_and_equals_pycocotools_with_mapped_sigmas():
    # box 10 x 10 (s^2 = 100), only p1 labelled at (5, 5); prediction p1 at (8, 9): d^2 = 25
    gt = inst([[0, 0, 10, 10]], [1], [[(5, 5), NO, NO, NO]], [[True, False, False, False]])
    pred = np.array([[(8, 9), (50, 50), (50, 50), (50, 50)]], float)  # p2..p4 ignored (v = 0)
    # exp(-25 / (2 * 100 * 0.25^2)) = exp(-2)
    assert eq1_oks(pred, gt)[0, 0] == pytest.approx(np.exp(-2.0), rel=1e-12)
    assert oks(pred, gt, coco_sigmas())[0, 0] == pytest.approx(np.exp(-2.0), rel=1e-12)
    assert coco_sigmas()[0] == pytest.approx(0.25 / (2 * np.sqrt(0.53)))


def _eq2_case():
    """Tomato GT box 100 x 100 (2 s^2 sigma^2 = 1250) with p2..p4; stem GT 20 x 40 (= 100) with
    p1. Per keypoint offsets d give OKS exp(-d^2 / 1250) resp. exp(-d^2 / 100)."""
    T = [[0, 0, 100, 100]]
    tk = [NO, (50, 10), (50, 50), (50, 90)]
    S = [[40, 0, 60, 40]]
    gt = inst(T + S, [2, 1], [tk, [(50, 5), NO, NO, NO]],
              [[False, True, True, True], [True, False, False, False]])  # fmt: skip

    def off(k, d):
        return [(x + d, y) for x, y in k]

    sk = [(50, 5), NO, NO, NO]
    pred = inst(T * 5 + S * 2, [2, 2, 2, 2, 2, 1, 1],
                [tk, tk, off(tk, 30), off(tk, 20), tk, off(sk, 10), off(sk, 5)],
                scores=[0.9, 0.8, 0.7, 0.6, 0.1, 0.9, 0.5])  # fmt: skip
    return [pred], [gt]


def test_eq2_is_a_share_of_predictions_above_oks_half_not_coco_ap():
    preds, gts = _eq2_case()
    mean, per, n = map_kp(preds, gts, conf=0.25)
    # tomato, conf >= 0.25: exact 1.0, duplicate 1.0, d=30 exp(-0.72)=0.487, d=20 exp(-0.32)=0.726
    #   -> 3 of 4 above 0.5 (the duplicate counts again: no one-to-one matching)
    # stem: d=10 exp(-1)=0.368, d=5 exp(-0.25)=0.779 -> 1 of 2; tomato_stem: no predictions
    assert per[2] == pytest.approx(0.75) and per[1] == pytest.approx(0.5)
    assert np.isnan(per[0]) and n == 6
    assert mean == pytest.approx(0.625)
    rec = tmppd_metrics(preds, gts, [100.0], conf=0.25)
    # COCO AP50 on the same OKS: tomato ranked TP first -> AP 1; stem FP (0.9) then TP (0.5) ->
    # precision 0.5 at recall 1 -> AP 0.5; mean 0.75, not Eq. 2's 0.625
    assert rec["map_kp50"] == pytest.approx(0.625)
    assert rec["coco_kp_ap50"] == pytest.approx(0.75)
    assert rec["map_kp50_tomato"] == pytest.approx(0.75) and rec["n_kp_predictions"] == 6


def test_precision_recall_f1_per_class_and_best_conf():
    gt = inst([[0, 0, 10, 10], [20, 0, 30, 10], [40, 0, 50, 10], [60, 0, 70, 10]], [2, 2, 2, 3],
              [[NO] * 4] * 4)  # fmt: skip
    pred = inst([[0, 0, 10, 10], [20, 0, 30, 10], [100, 100, 110, 110], [60, 0, 70, 10],
                 [80, 0, 90, 10], [40, 0, 50, 10]], [2, 2, 2, 3, 3, 1], [[NO] * 4] * 6,
                scores=[0.9, 0.9, 0.9, 0.9, 0.1, 0.9])  # fmt: skip
    prf = prf_by_class([pred], [gt], conf=0.25)
    # tomato: 2 TP, 1 FP (no overlap), 1 FN (its box was predicted as class 1): P = R = F1 = 2/3
    assert (prf[2]["tp"], prf[2]["fp"], prf[2]["fn"]) == (2, 1, 1)
    assert prf[2]["p"] == pytest.approx(2 / 3) and prf[2]["f1"] == pytest.approx(2 / 3)
    # immature: the 0.1 FP is below the threshold -> P = R = 1; stem: 1 FP, no GT -> P = R = 0
    assert prf[3]["p"] == 1.0 and prf[3]["r"] == 1.0 and prf[1]["p"] == 0.0
    # best conf: one GT; TP at 0.9 and FP at 0.3 -> F1 2/3 up to 0.30, 1 from 0.35 to 0.90
    g1 = inst([[0, 0, 10, 10]], [0], [[NO] * 4])
    p1 = inst([[0, 0, 10, 10], [50, 50, 60, 60]], [0, 0], [[NO] * 4] * 2, scores=[0.9, 0.3])
    assert best_conf([p1], [g1]) == pytest.approx(0.35)


def _p1_case():
    """Image A 160 x 120 (x 640/160 = 4), image B 640 x 480 (x 1); tomato_stem targets only."""
    v = [[True, True, True, True]]
    lab = [[True] * 4] * 3 + [[False, True, True, True]]
    kA = [[(20, 12), NO, NO, NO], [(90, 12), NO, NO, NO], [(20, 72), NO, NO, NO],
          [(140, 72), NO, NO, NO]]  # fmt: skip
    gA = inst([[10, 10, 50, 60], [80, 10, 120, 60], [10, 70, 50, 110], [130, 70, 155, 110]],
              [0, 0, 0, 0], kA, lab)  # fmt: skip
    pA = inst([[10, 10, 50, 60], [80, 10, 120, 60], [10, 70, 50, 110], [130, 70, 155, 110]],
              [0, 0, 0, 0], [[(23, 12), NO, NO, NO], [(96, 20), NO, NO, NO], kA[2][:1] + [NO] * 3,
                             [(150, 72), NO, NO, NO]],
              v * 4, scores=[0.9, 0.9, 0.1, 0.9])  # fmt: skip
    kB = [[(150, 110), NO, NO, NO], [(350, 310), NO, NO, NO], [(520, 110), NO, NO, NO]]
    gB = inst([[100, 100, 200, 200], [300, 300, 400, 400], [500, 100, 600, 200]], [0, 0, 0], kB,
              v * 3)  # fmt: skip
    pB = inst([[100, 100, 200, 200], [300, 300, 400, 400], [500, 100, 600, 200]], [0, 0, 0],
              [[(150, 260), NO, NO, NO], [(350, 310), NO, NO, NO], [(520, 149), NO, NO, NO]],
              [[True] * 4, [False] * 4, [True] * 4], scores=[0.9, 0.9, 0.9])  # fmt: skip
    return [pA, pB], [gA, gB], [160, 640]


def test_fig12_histogram_undetected_bin_share_within_40px_and_640_scaling():
    preds, gts, sides = _p1_case()
    e = picking_point_errors(preds, gts, sides, conf=0.25)
    # A: 3 px x 4 = 12; 10 px (6, 8) x 4 = 40 (not < 40); conf 0.1 -> '-'; p1 unlabelled: ignored
    # B: 150 px -> '>100'; p1 marked invisible -> '-'; 39 px -> '30-40'
    assert sorted(e.error_px.tolist()) == pytest.approx([12, 39, 40, 150])
    hist = dict(zip(HIST_LABELS, e.histogram().tolist(), strict=True))
    assert hist == {**dict.fromkeys(HIST_LABELS, 0), "10-20": 1, "30-40": 1, "40-50": 1,
                    ">100": 1, "-": 2}  # fmt: skip
    assert e.labelled == 6 and e.undetected == 2
    assert e.within(40) == pytest.approx(2 / 6)  # 12 and 39; undetected count as misses
    assert e.median_px == pytest.approx(39.5)
    # the same image A at 320 px long side: x 2 instead of x 4
    e2 = picking_point_errors(preds[:1], gts[:1], [320], conf=0.25)
    assert sorted(e2.error_px.tolist()) == pytest.approx([6, 20])
    # any keypoint confidence: B's point marked invisible (exact, 0 px) counts too; the
    # low-confidence box of A stays unmatched at conf 0.25
    e3 = picking_point_errors(preds, gts, sides, conf=0.25, need_visible=False)
    assert sorted(e3.error_px.tolist()) == pytest.approx([0, 12, 39, 40, 150])
    assert e3.undetected == 1 and e3.within(40) == pytest.approx(3 / 6)


def test_ground_truth_as_predictions_scores_perfectly(tmp_path):
    from pickpoint.eval.dataset import load_split

    split = load_split(write_tomato_dataset(tmp_path, counts=(1, 1, 3)), "test")
    preds = [Instances(g.boxes, g.classes, np.full(len(g), 0.9), g.keypoints)
             for g in split.ground_truth]  # fmt: skip
    rec = tmppd_metrics(preds, split.ground_truth, [160] * 3)
    # 3 images x (2 tomato_stem + 2 stem + 2 tomato) keypoint objects, 2 labelled p1 each
    assert rec["n_kp_predictions"] == 18 and rec["p1_labelled"] == 3 * PICKABLE_PER_IMAGE
    for key in ("map_kp50", "coco_kp_ap50", "p", "r", "f1", "f1_all", "p1_within_40"):
        assert rec[key] == pytest.approx(1.0), key
    assert rec["p1_median_px"] == 0.0 and rec["p1_histogram"][0] == 6 and rec["conf"] == 0.05


def _records(study, values, seeds=(0,)):
    """Hand-made records: key -> dict of metrics (one record per seed, or a list per seed)."""
    names = {r.key: r.name for r in STUDIES[study].rows}
    out = []
    for key, vals in values.items():
        for i, s in enumerate(seeds):
            v = {k: (x[i] if isinstance(x, list) else x) for k, x in vals.items()}
            n = dict.fromkeys(("n_kp_predictions", "p1_labelled", "n_gt_all", "n_gt_pickable"), 400)
            out.append({"row": names[key], "key": key, "seed": s, **n, **v})
    return out


def test_verdicts_state_support_contradiction_noise_and_missing_rows():
    recs = _records("tmppd-ablation", {
        "v8": {"params_m": 11.424, "weights_mb": 22.9, "map_kp50": 0.70},
        "v1": {"params_m": 9.866, "weights_mb": 19.8, "map_kp50": 0.60},
        "v2": {"params_m": 9.911, "weights_mb": 19.9, "map_kp50": 0.70},
        "v3": {"params_m": 10.031, "weights_mb": 20.1, "map_kp50": 0.62},
    })  # fmt: skip
    v = {x.claim: x for x in verdicts("tmppd-ablation", recs)}
    # v2 - v1 = +10 points; noise 2 sqrt(se1^2 + se2^2) with p~ = 241/402, 281/402, n = 400:
    # se1 = 0.02450, se2 = 0.02293 -> 6.71 points
    cbam = v["+CBAM improves mAP-kp over v1"]
    assert cbam.verdict == "supported" and cbam.margin == pytest.approx(6.712, abs=0.005)
    assert cbam.text == ("+CBAM improves mAP-kp over v1: **supported** - YOLO-TMPPD(v2) +DWConv "
                         "+CBAM 70.00 vs YOLO-TMPPD(v1) +DWConv 60.00: +10.00 points (paper "
                         "+3.27), noise ±6.71 points")  # fmt: skip
    assert v["+CARAFE improves mAP-kp over v1"].verdict == "not distinguishable"  # +2 < 6.7
    assert v["+DWConv alone costs some mAP-kp (§3.2)"].verdict == "supported"  # -10 points
    light = v["+DWConv makes YOLOv8s lighter (Table 4, §3.2)"]
    assert light.verdict == "supported" and light.delta == pytest.approx(-1.558)
    gone = v["YOLO-TMPPD beats YOLOv8s by 4.43 points mAP-kp"]
    assert gone.verdict == "not measured" and "no finished row v4" in gone.text
    # contradicted: v4 at 50 % vs v2 at 70 %
    recs += _records("tmppd-ablation", {"v4": {"map_kp50": 0.50, "weights_mb": 20.0}})
    v = {x.claim: x for x in verdicts("tmppd-ablation", recs)}
    assert v["CBAM + CARAFE beat CBAM alone"].verdict == "contradicted"
    assert v["YOLO-TMPPD has smaller weights than YOLOv8s"].verdict == "supported"
    assert "### The paper's claims" in verdicts_markdown(list(v.values()))
    # a row without predictions has no Eq. 2 value: not measured, and it says why
    recs[-1]["map_kp50"] = float("nan")
    v = {x.claim: x for x in verdicts("tmppd-ablation", recs)}
    assert v["CBAM + CARAFE beat CBAM alone"].text == (
        "CBAM + CARAFE beat CBAM alone: not measured (no map_kp50 value for row v4, e.g. no "
        "predictions)"
    )


def test_verdicts_use_seed_spread_as_claim_at_least_and_fps_tolerance():
    # two seeds: v2 at 50 / 90 % (std 0.283, se 0.2) swamps the binomial noise; v1 at 60 % twice
    # pools n = 800: p~ = 481/802, se 0.0173 -> margin 2 hypot(0.2, 0.0173) = 40.15 points, so
    # 10 points of mean difference are not distinguishable
    recs = _records("tmppd-ablation", {"v1": {"map_kp50": 0.60},
                                       "v2": {"map_kp50": [0.5, 0.9]}}, seeds=(0, 1))  # fmt: skip
    cbam = {x.claim: x for x in verdicts("tmppd-ablation", recs)}["+CBAM improves mAP-kp over v1"]
    assert cbam.verdict == "not distinguishable" and cbam.margin == pytest.approx(40.15, abs=0.01)
    recs = _records("tmppd-convs", {"dwconv": {"map_kp50": 0.60, "params_m": 9.866,
                                               "gflops": 25.92},
                                    "ghostconv": {"map_kp50": 0.61, "params_m": 10.653,
                                                  "gflops": 27.83}})  # fmt: skip
    v = {x.claim: x for x in verdicts("tmppd-convs", recs)}
    same = v["DWConv is as accurate as GhostConv (mAP-kp)"]
    assert same.verdict == "not distinguishable" and "(as claimed: no worse)" in same.text
    assert v["DWConv is lighter than GhostConv (GFLOPs)"].delta == pytest.approx(-1.91)
    recs = _records("tmppd-compare", {"tmppd": {"fps_cpu": 100.0, "map_kp50": 0.8},
                                      "v8-pose": {"fps_cpu": 95.0, "map_kp50": 0.7},
                                      "11-pose": {"map_kp50": 0.75}})  # fmt: skip
    v = {x.claim: x for x in verdicts("tmppd-compare", recs)}
    fps = v["TMPPD is 12.7 % faster than YOLOv8s-pose"]
    # +5.26 % against a 10 % x 100 / 95 = 10.53 % tolerance
    assert fps.verdict == "not distinguishable" and fps.delta == pytest.approx(5.263, abs=1e-3)
    best = v["TMPPD has the best mAP-kp of all rows"]
    assert best.b == "11-pose" and best.delta == pytest.approx(5.0)  # vs the best other row


def test_cli_refuses_non_tomato_data_and_unknown_rows(tmp_path, capsys):
    data = write_tomato_dataset(tmp_path / "t", counts=(1, 1, 1))
    base = ["experiment", "tmppd-ablation", "--out", str(tmp_path / "o")]
    assert main([*base, "--data", str(data), "--rows", "v9"]) == 2
    assert "unknown rows ['v9']; rows are ['v8', 'v1', 'v2', 'v3', 'v4']" in capsys.readouterr().err
    bunch = tmp_path / "bunch.yaml"
    text = data.read_text().replace("- 4\n- 3", "- 1\n- 3")  # kpt_shape [1, 3], as seed 000
    bunch.write_text(text.replace("images/", str(tmp_path / "t" / "images") + "/"))
    assert main([*base, "--data", str(bunch)]) == 2
    assert "need the tomato pose data (4 classes, kpt_shape [4, 3])" in capsys.readouterr().err


@pytest.mark.slow
def test_tmppd_runner_end_to_end_two_rows_resumable(tmp_path, capsys):
    data = write_tomato_dataset(tmp_path / "tomato", counts=(4, 2, 2))
    out = tmp_path / "exp"
    argv = ["experiment", "tmppd-convs", "--data", str(data), "--rows", "v8", "dwconv",
            "--epochs", "1", "--imgsz", "64", "--batch", "2", "--fps-runs", "2",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    for name in ("records.json", "table.md", "settings.json", "command.txt", "verdicts.json",
                 "p1_histogram.png"):  # fmt: skip
        assert (out / name).is_file(), name
    recs = {r["key"]: r for r in json.loads((out / "records.json").read_text())}
    assert set(recs) == {"v8", "dwconv"}
    assert recs["v8"]["params_m"] == pytest.approx(11.424, abs=0.001)  # as built, paper 11.42
    assert recs["dwconv"]["gflops"] == pytest.approx(25.92, abs=0.01)  # paper 25.9
    r = recs["v8"]
    # 2 test images x 2 labelled pedicels; every one lands in exactly one Fig. 12 bin
    assert r["p1_labelled"] == 2 * PICKABLE_PER_IMAGE and sum(r["p1_histogram"]) == 4
    assert r["px_scale"] == [4.0]  # 640 / 160
    assert settings_of(out)["epochs"] == 1 and settings_of(out)["study"] == "tmppd-convs"
    v = {x["claim"]: x for x in json.loads((out / "verdicts.json").read_text())}
    assert v["DWConv is lighter than GhostConv (params)"]["verdict"] == "not measured"
    assert v["DWConv shrinks YOLOv8's weights by 3 MB"]["verdict"] == "supported"
    md = (out / "table.md").read_text()
    assert "| YOLO-DWConv | 9.87 (9.87) | 25.9 (25.9) |" in md and "Command: `pickpoint" in md
    assert main(argv) == 0  # resumable: metrics.json reused
    assert "done earlier" in capsys.readouterr().out
    argv[argv.index("--epochs") + 1] = "2"
    assert main(argv) == 2 and "other settings" in capsys.readouterr().err


def settings_of(out):
    return json.loads((out / "settings.json").read_text())
