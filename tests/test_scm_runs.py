"""Seed 003 detection experiments (§3.1, Tables 2-5): claims, statistics, subsets, dispatch.

Training is mocked except in the two slow end-to-end tests at the bottom (1 epoch at 64 px).
"""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from pickpoint.cli import main
from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.eval import scm_runs
from pickpoint.eval.scm_claims import NOT_DISTINGUISHABLE, verdicts
from pickpoint.eval.scm_report import _cell, _stat, portable_command, scm_tables
from pickpoint.eval.scm_runs import STUDIES, ScmSettings
from pickpoint.eval.scm_scoring import f1_optimal_conf, read_subset_tags, subset_indices

NAMES = {"yolo11s": "YOLO11s", "simam": "+SimAM", "simam-cmunext": "+SimAM +CMUNeXt",
         "yolo-scm": "YOLO-SCM"}  # fmt: skip


def rec(key: str, seed: int = 0, n: int = 400, subsets=None, **metrics) -> dict:
    r = {"row": NAMES[key], "key": key, "model": key, "box_loss": "ciou", "seed": seed,
         "n_test_fruits": n, "p": 0.5, "r": 0.5, "f1": 0.5, "map50": 0.5, "map50_95": 0.3,
         "params_m": 9.4, "gflops": 21.4, "coco_ap50": 0.5, "conf": 0.3, **metrics}  # fmt: skip
    if subsets is not None:
        r["subsets"] = subsets
    return r


def by_claim(found):
    return {v.claim: v for v in found}


# ---------------------------------------------------------------- claims on hand-built records


def test_ablation_claims_one_seed_use_the_binomial_floor():
    recs = [rec("yolo11s", map50=0.50), rec("simam", map50=0.60), rec("simam-cmunext",
            map50=0.55), rec("yolo-scm", map50=0.45, map50_95=0.45)]  # fmt: skip
    v = by_claim(verdicts("scm-ablation", recs))
    simam = v["SimAM helps: +SimAM beats YOLO11s (mAP50)"]
    # floor = 2 sqrt(p~a (1 - p~a) / 400 + p~b (1 - p~b) / 400), p~a = 241/402, p~b = 201/402
    assert simam.margin == pytest.approx(7.0007, abs=1e-3)
    assert simam.delta == pytest.approx(10.0) and simam.verdict == "supported"
    cmunext = v["CMUNeXt helps: +SimAM +CMUNeXt beats +SimAM (mAP50)"]
    assert cmunext.delta == pytest.approx(-5.0) and cmunext.verdict == NOT_DISTINGUISHABLE
    assert "one seed" in cmunext.rule
    mpd = v["MPDIoU helps: YOLO-SCM beats +SimAM +CMUNeXt (mAP50)"]
    assert mpd.delta == pytest.approx(-10.0) and mpd.verdict == "not supported"
    box = v["MPDIoU sharpens boxes: YOLO-SCM beats +SimAM +CMUNeXt (mAP50-95)"]
    assert box.delta == pytest.approx(15.0) and box.verdict == "supported"
    assert NOT_DISTINGUISHABLE == "not distinguishable at this budget"


def test_seed_claims_use_the_seed_spread_and_an_f_test_on_the_std():
    scm = [0.60, 0.62, 0.64]  # mean 0.62, sample std 0.02
    base = [0.50, 0.55, 0.60]  # mean 0.55, sample std 0.05
    recs = [rec("yolo-scm", s, 100_000, map50=m, p=m, r=0.7)
            for s, m in zip((0, 42, 100), scm, strict=True)]  # fmt: skip
    recs += [rec("yolo11s", s, 100_000, map50=m, p=m + 0.05, r=0.7)
             for s, m in zip((0, 42, 100), base, strict=True)]  # fmt: skip
    v = by_claim(verdicts("scm-seeds", recs))
    m = v["YOLO-SCM beats YOLO11s (mAP50)"]
    # margin = max(seed spread 5.00, floor 0.44) points
    assert m.delta == pytest.approx(7.0) and m.margin == pytest.approx(5.0)
    assert m.verdict == "supported" and "seed spread 5.00" in m.rule
    p = v["YOLO-SCM beats YOLO11s (P)"]  # 0.62 vs 0.60: 2 points < 5 points spread
    assert p.delta == pytest.approx(2.0) and p.verdict == NOT_DISTINGUISHABLE
    r = v["YOLO-SCM beats YOLO11s (R)"]  # equal, no spread: the floor decides
    assert r.delta == pytest.approx(0.0) and r.verdict == NOT_DISTINGUISHABLE
    std = v["YOLO-SCM's std over seeds is lower than YOLO11s' (mAP50)"]
    # variance ratio (0.05 / 0.02)^2 = 6.25 < F(0.95; 2, 2) = 19: std ratio 4.36 needed
    assert std.delta == pytest.approx(-3.0) and std.margin == pytest.approx(4.3589, abs=1e-4)
    assert std.verdict == NOT_DISTINGUISHABLE
    wide = [rec("yolo-scm", s, map50=m) for s, m in zip((0, 42, 100), scm, strict=True)]
    wide += [rec("yolo11s", s, map50=m)
             for s, m in zip((0, 42, 100), (0.45, 0.55, 0.65), strict=True)]  # fmt: skip
    std = by_claim(verdicts("scm-seeds", wide))["YOLO-SCM's std over seeds is lower than "
                                                 "YOLO11s' (mAP50)"]  # fmt: skip
    assert std.verdict == "supported"  # ratio (0.10 / 0.02)^2 = 25 > 19
    flipped = [dict(r, key="yolo11s" if r["key"] == "yolo-scm" else "yolo-scm") for r in wide]
    std = by_claim(verdicts("scm-seeds", flipped))["YOLO-SCM's std over seeds is lower than "
                                                    "YOLO11s' (mAP50)"]  # fmt: skip
    assert std.verdict == "not supported"


def test_std_claim_needs_two_seeds_and_missing_rows_are_not_measured():
    v = by_claim(verdicts("scm-seeds", [rec("yolo-scm"), rec("yolo11s")]))
    assert v["YOLO-SCM's std over seeds is lower than YOLO11s' (P)"].verdict == "not measured"
    v = by_claim(verdicts("scm-ablation", [rec("yolo11s")]))
    simam = v["SimAM helps: +SimAM beats YOLO11s (mAP50)"]
    assert simam.verdict == "not measured" and "no finished row simam" in simam.text


def _subsets(p: float, r: float, f1: float, fruits: int = 300, flip: str | None = None) -> dict:
    out = {}
    for s in ("all", "low", "strong", "shadow", "fruit", "leaf"):
        q = (1 - p, 1 - r, 1 - f1) if s == flip else (p, r, f1)
        out[s] = {"images": 30, "fruits": fruits, "p": q[0], "r": q[1], "f1": q[2]}
    return out


def test_condition_claims_every_subset():
    good = [rec("yolo-scm", subsets=_subsets(0.8, 0.8, 0.8)),
            rec("yolo11s", subsets=_subsets(0.5, 0.5, 0.5))]  # fmt: skip
    found = verdicts("scm-conditions", good)
    assert len(found) == 5 * 3 + 1
    assert all(v.verdict == "supported" for v in found)
    assert found[-1].claim.startswith("YOLO-SCM beats YOLO11s in every light and occlusion")
    low_f1 = by_claim(found)["YOLO-SCM beats YOLO11s under low light (F1)"]
    assert low_f1.subset == "low" and low_f1.delta == pytest.approx(30.0)
    bad = [rec("yolo-scm", subsets=_subsets(0.8, 0.8, 0.8, flip="shadow")),
           rec("yolo11s", subsets=_subsets(0.5, 0.5, 0.5))]  # fmt: skip
    found = by_claim(verdicts("scm-conditions", bad))
    assert found["YOLO-SCM beats YOLO11s under shadow (R)"].verdict == "not supported"
    every = [v for k, v in found.items() if "every" in k][0]
    assert every.verdict == "not supported" and "3 not supported" in every.text
    empty = [rec("yolo-scm", subsets=_subsets(0.8, 0.8, 0.8, fruits=0)),
             rec("yolo11s", subsets=_subsets(0.5, 0.5, 0.5, fruits=0))]  # fmt: skip
    found = verdicts("scm-conditions", empty)
    assert found[0].verdict == "not measured" and "holds no fruit" in found[0].text


# -------------------------------------------------------------------- mean ± std, f1 conf


def test_mean_and_sample_std():
    m, s = _stat([0.5, 0.6, 0.7])
    assert m == pytest.approx(0.6) and s == pytest.approx(0.1)  # ddof = 1, not 0.0816
    assert _cell([0.5, 0.6, 0.7], 100, 1) == "60.0 ± 10.0"
    assert _cell([0.843], 100, 1, 84.3) == "84.3 (84.3)"  # one seed: no ± part
    assert _cell([None], 100, 1) == "n/a"
    recs = [rec("yolo-scm", s, map50=m) for s, m in zip((0, 42, 100), (0.5, 0.6, 0.7), strict=True)]
    md = scm_tables("scm-seeds", recs, STUDIES["scm-seeds"], ScmSettings())
    assert "| YOLO-SCM | ciou | 0 42 100 |" in md and "60.0 ± 10.0 (81.6)" in md
    assert "### Per seed" in md and "sample std, ddof = 1" in md


def test_f1_optimal_conf_is_the_validators_operating_point():
    px = np.linspace(0, 1, 1000)
    box = types.SimpleNamespace(px=px, f1_curve=np.exp(-(((px - 0.6) / 0.1) ** 2))[None])
    assert f1_optimal_conf(box) == pytest.approx(0.6, abs=0.002)
    empty = types.SimpleNamespace(px=px, f1_curve=np.zeros((1, 1000)))
    assert f1_optimal_conf(empty) == 0.25


# --------------------------------------------------------------------------- subsets


def write_lychee_set(root: Path, tags=None, size: int = 64, seed: int = 0) -> Path:
    """A tiny 1-class detection set with train/val/test PNGs and hand-written lychee JSON."""
    rng = np.random.default_rng(seed)
    tags = tags or [("low", "none"), ("strong", "fruit"), ("shadow", "both"), ("normal", "leaf")]
    counts = {"train": 4, "val": 2, "test": len(tags)}
    for split, n in counts.items():
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            fid = f"{split}_{i:03d}"
            img = rng.integers(0, 90, (size, size, 3), dtype=np.uint8)
            lines = []
            for _ in range(2):
                r = int(rng.integers(size // 10, size // 5))
                cx, cy = (int(v) for v in rng.integers(r, size - r, 2))
                cv2.circle(img, (cx, cy), r, (40, 40, 220), -1)
                d = 2 * r / size
                lines.append(f"0 {cx / size:.6f} {cy / size:.6f} {d:.6f} {d:.6f}")
            assert cv2.imwrite(str(root / "images" / split / f"{fid}.png"), img)
            (root / "labels" / split / f"{fid}.txt").write_text("\n".join(lines) + "\n")
            if split == "test":
                light, occ = tags[i]
                (root / "raw").mkdir(exist_ok=True)
                doc = {"lychee": {"light": light, "occlusion": occ, "cultivar": "x"}}
                (root / "raw" / f"{fid}.json").write_text(json.dumps(doc))
    data = root / "data.yaml"
    data.write_text(yaml.safe_dump({"path": ".", "train": "images/train", "val": "images/val",
                                    "test": "images/test", "names": {0: "lychee"}}))  # fmt: skip
    return data


def test_subsets_from_hand_written_json(tmp_path):
    data = write_lychee_set(tmp_path / "d")
    images = sorted((tmp_path / "d" / "images" / "test").glob("*.png"))
    tags = read_subset_tags(images, data)
    assert tags[2] == {"light": "shadow", "occlusion": "both"}
    idx = subset_indices(tags)
    # "both" counts in both occlusion subsets, "normal" light in no light subset
    assert idx == {"all": [0, 1, 2, 3], "low": [0], "strong": [1], "shadow": [2],
                   "fruit": [1, 2], "leaf": [2, 3]}  # fmt: skip


def test_missing_or_bad_raw_json_is_a_clear_error(tmp_path):
    data = write_lychee_set(tmp_path / "d")
    images = sorted((tmp_path / "d" / "images" / "test").glob("*.png"))
    (tmp_path / "d" / "raw" / "test_001.json").unlink()
    with pytest.raises(FileFormatError, match=r"test_001.json: ground truth of test image "
                       r"test_001 not found \(1 of 4 missing\).*\"lychee\""):  # fmt: skip
        read_subset_tags(images, data)
    (tmp_path / "d" / "raw" / "test_001.json").write_text('{"lychee": {"light": "dim"}}')
    with pytest.raises(FileFormatError, match=r"got light 'dim', occlusion None"):
        read_subset_tags(images, data)


# ------------------------------------------------------------------ dispatch (training mocked)


@pytest.fixture
def fake_runs(monkeypatch):
    """``run_scm`` replaced: records its calls and returns hand-built records."""
    calls = []

    def run_scm(study, rows, data, out, settings, seeds=(0,), reuse=(), log=print, train=True):
        calls.append({"study": study, "rows": [r.key for r in rows], "seeds": list(seeds),
                      "reuse": list(reuse), "train": train, "settings": settings})  # fmt: skip
        subs = _subsets(0.7, 0.6, 0.65) if STUDIES[study].subsets else None
        return [rec(r.key, s, subsets=subs) for r in rows for s in seeds]

    monkeypatch.setattr(scm_runs, "run_scm", run_scm)
    return calls


@pytest.mark.parametrize(("kind", "rows", "seeds"), [
    ("scm-ablation", ["yolo11s", "simam", "simam-cmunext", "yolo-scm"], [0]),
    ("scm-seeds", ["yolo11s", "yolo-scm"], [0, 42, 100]),
    ("scm-conditions", ["yolo11s", "yolo-scm"], [0]),
])  # fmt: skip
def test_each_kind_dispatches_with_its_defaults(kind, rows, seeds, tmp_path, monkeypatch,
                                                fake_runs, capsys):  # fmt: skip
    out = tmp_path / "o"
    argv = ["experiment", kind, "--data", str(tmp_path / "d.yaml"), "--out", str(out)]
    monkeypatch.setattr(sys, "argv", ["pickpoint", *argv])
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 0
    first, report = fake_runs
    assert first["study"] == kind and first["rows"] == rows and first["seeds"] == seeds
    assert first["train"] and not report["train"]
    s = first["settings"]
    assert (s.epochs, s.imgsz, s.batch) == (20, 320, 8)  # the CPU budget
    assert s.train_args()["nbs"] == 8 and s.train_args()["optimizer"] == "SGD"
    for name in ("table.md", "records.json", "verdicts.json", "command.txt", f"{kind}.png"):
        assert (out / name).is_file(), name
    for name in ("table.md", "records.json", "verdicts.json", "command.txt"):
        assert str(tmp_path) not in (out / name).read_text(), name  # no absolute paths
    want = f"pickpoint experiment {kind} --data d.yaml --out o\n"
    assert (out / "command.txt").read_text() == want
    assert "report:" in capsys.readouterr().out


def test_dispatch_options_and_bad_inputs(tmp_path, monkeypatch, fake_runs, capsys):
    base = ["experiment", "scm-conditions", "--data", "d.yaml", "--out", str(tmp_path / "o")]
    monkeypatch.chdir(tmp_path)
    argv = [*base, "--rows", "yolo-scm", "--seeds", "0", "42", "--epochs", "3", "--imgsz", "96",
            "--batch", "2", "--set", "mosaic=0.0", "--reuse", "runs/experiment/scm-seeds",
            "--conf", "0.4"]  # fmt: skip
    assert main(argv) == 0
    first = fake_runs[0]
    assert first["rows"] == ["yolo-scm"] and first["seeds"] == [0, 42]
    assert first["reuse"] == ["runs/experiment/scm-seeds"]
    s = first["settings"]
    assert (s.epochs, s.imgsz, s.batch, s.conf, s.extra) == (3, 96, 2, 0.4, {"mosaic": 0.0})
    fake_runs.clear()
    assert main([*base, "--report-only"]) == 0
    assert [c["train"] for c in fake_runs] == [False]  # only the report pass
    capsys.readouterr()
    assert main([*base, "--rows", "simam"]) == 2  # a row of scm-ablation only
    assert "unknown rows ['simam']; rows are ['yolo11s', 'yolo-scm']" in capsys.readouterr().err
    assert main(["experiment", "scm-seeds", "--data", "d.yaml", "--seeds", "0"]) == 2
    assert "scm-seeds needs two or more seeds" in capsys.readouterr().err


@pytest.mark.parametrize(("kind", "module", "func"), [
    ("scm-grouping", "pickpoint.eval.seed003_grouping", "run_grouping_command"),
    ("scm-framework", "pickpoint.eval.seed003_framework", "run_framework_command"),
])  # fmt: skip
def test_reserved_kinds_call_their_modules(kind, module, func, monkeypatch):
    seen = []
    fake = types.ModuleType(module)
    setattr(fake, func, lambda args: seen.append(args.kind) or 7)
    monkeypatch.setitem(sys.modules, module, fake)
    assert main(["experiment", kind, "--data", "d.yaml"]) == 7
    assert seen == [kind]


def test_runner_refuses_pose_data_and_data_without_test_split(tmp_path):
    data = write_lychee_set(tmp_path / "d")
    doc = yaml.safe_load(data.read_text())
    pose = tmp_path / "d" / "pose.yaml"
    pose.write_text(yaml.safe_dump({**doc, "kpt_shape": [1, 3]}))
    rows = STUDIES["scm-ablation"].rows
    with pytest.raises(ConfigError, match="need a detection dataset"):
        scm_runs.run_scm("scm-ablation", rows, pose, tmp_path / "o", ScmSettings())
    doc.pop("test")
    no_test = tmp_path / "d" / "notest.yaml"
    no_test.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError, match="no 'test' split"):
        scm_runs.run_scm("scm-ablation", rows, no_test, tmp_path / "o", ScmSettings())


def test_reuse_of_finished_runs_and_resume_without_training(tmp_path, monkeypatch):
    """``--reuse``: a finished run of another folder with the same settings is evaluated, not
    trained; a folder of other settings is refused; a run with metrics.json is reused."""
    import pickpoint.eval.experiments as experiments

    data = write_lychee_set(tmp_path / "d")
    settings = ScmSettings(epochs=1, imgsz=64, batch=2)
    seeds_dir = tmp_path / "seeds"
    seeds_dir.mkdir()
    (seeds_dir / "settings.json").write_text(json.dumps({"study": "scm-seeds",
        "train": settings.train_args(), "conf": None, "data": str(data.resolve())}))  # fmt: skip
    last = seeds_dir / "runs" / "yolo_scm-s0" / "weights" / "last.pt"
    last.parent.mkdir(parents=True)
    last.write_bytes(b"finished")
    monkeypatch.setattr(experiments, "_finished", lambda p: Path(p).is_file())

    def no_training(*a, **k):
        raise AssertionError("must not train")

    evaluated = []

    def evaluate_row(weights, data, split, settings, run_dir, subsets=None):
        evaluated.append((Path(weights), subsets))
        return {"p": 0.5, "r": 0.5, "map50": 0.5, "map50_95": 0.3}

    monkeypatch.setattr(scm_runs, "build_row_model", no_training)
    monkeypatch.setattr(scm_runs, "evaluate_row", evaluate_row)
    rows = [STUDIES["scm-conditions"].rows[1]]  # yolo-scm
    out = tmp_path / "cond"
    recs = scm_runs.run_scm("scm-conditions", rows, data, out, settings, reuse=[seeds_dir],
                            log=lambda _: None)  # fmt: skip
    assert recs[0]["trained_in"] == "scm-seeds" and evaluated[0][0] == last.resolve()
    assert evaluated[0][1]["fruit"] == [1, 2]  # the subsets went to the evaluation
    assert (out / "runs" / "yolo_scm-s0" / "metrics.json").is_file()
    again = scm_runs.run_scm("scm-conditions", rows, data, out, settings, reuse=[seeds_dir],
                             log=lambda _: None)  # fmt: skip
    assert again == recs and len(evaluated) == 1  # metrics.json reused
    other = ScmSettings(epochs=2, imgsz=64, batch=2)
    with pytest.raises(ConfigError, match="--reuse .*trained with other settings"):
        scm_runs.run_scm("scm-conditions", rows, data, tmp_path / "c2", other,
                         reuse=[seeds_dir])  # fmt: skip
    with pytest.raises(ConfigError, match="holds runs made with other settings"):
        scm_runs.run_scm("scm-conditions", rows, data, out, other)


def test_portable_command_has_no_absolute_paths(tmp_path):
    inside = tmp_path / "data" / "d.yaml"
    argv = ["experiment", "scm-seeds", "--data", str(inside), f"--out={tmp_path}/o", "--reuse",
            "/elsewhere/runs/x"]  # fmt: skip
    cmd = portable_command(argv, tmp_path)
    assert cmd == ("pickpoint experiment scm-seeds --data data/d.yaml --out=o --reuse "
                   ".../runs/x")  # fmt: skip


# ------------------------------------------------------------------ end to end (real training)


@pytest.mark.slow
def test_ablation_then_conditions_reusing_it(tmp_path, monkeypatch, capsys):
    """Two ablation rows that differ only in the box loss, 1 epoch at 64 px; then
    scm-conditions evaluates the YOLO-SCM run of that folder on the subsets without training."""
    from pickpoint.models import PickpointYOLO

    write_lychee_set(tmp_path / "lychee")
    monkeypatch.chdir(tmp_path)
    budget = ["--epochs", "1", "--imgsz", "64", "--batch", "2", "--set", "mosaic=0.0",
              "--set", "amp=False"]  # fmt: skip
    abl = ["experiment", "scm-ablation", "--data", "lychee/data.yaml", "--rows", "simam-cmunext",
           "yolo-scm", "--out", "abl", *budget]  # fmt: skip
    monkeypatch.setattr(sys, "argv", ["pickpoint", *abl])
    assert main(abl) == 0
    runs = tmp_path / "abl" / "runs"
    ciou = PickpointYOLO(str(runs / "simam_cmunext-s0" / "weights" / "last.pt")).model.yaml
    mpd = PickpointYOLO(str(runs / "yolo_scm-s0" / "weights" / "last.pt")).model.yaml
    assert (ciou["box_loss"], mpd["box_loss"]) == ("ciou", "mpdiou")  # only the loss differs
    assert {k: v for k, v in ciou.items() if k != "box_loss"} == {
        k: v for k, v in mpd.items() if k != "box_loss"}  # fmt: skip
    recs = {r["key"]: r for r in json.loads((tmp_path / "abl" / "records.json").read_text())}
    assert set(recs) == {"simam-cmunext", "yolo-scm"}
    assert recs["yolo-scm"]["gflops"] == pytest.approx(23.16, abs=0.05)  # fused, 640 px
    assert recs["yolo-scm"]["n_test_images"] == 4 and recs["yolo-scm"]["n_test_fruits"] == 8
    assert 0.0 <= recs["yolo-scm"]["map50"] <= 1.0
    md = (tmp_path / "abl" / "table.md").read_text()
    assert "+SimAM +CMUNeXt +MPDIoU (YOLO-SCM)" in md and "(84.3)" in md
    for name in ("table.md", "records.json", "verdicts.json", "command.txt"):
        assert str(tmp_path) not in (tmp_path / "abl" / name).read_text(), name
    assert main(abl) == 0 and "done earlier" in capsys.readouterr().out  # resumable

    cond = ["experiment", "scm-conditions", "--data", "lychee/data.yaml", "--rows", "yolo-scm",
            "--out", "cond", "--reuse", "abl", *budget]  # fmt: skip
    assert main(cond) == 0
    out = capsys.readouterr().out
    assert "trained in" in out and "training" not in out.replace("trained in", "")
    r = json.loads((tmp_path / "cond" / "records.json").read_text())[0]
    assert r["trained_in"] == "scm-ablation" and r["conf"] == r["conf_f1"]
    assert {k: (v["images"], v["fruits"]) for k, v in r["subsets"].items()} == {
        "all": (4, 8), "low": (1, 2), "strong": (1, 2), "shadow": (1, 2), "fruit": (2, 4),
        "leaf": (2, 4)}  # fmt: skip
    for s in r["subsets"].values():
        assert s["tp"] + s["fn"] == s["fruits"]
    v = json.loads((tmp_path / "cond" / "verdicts.json").read_text())
    assert v[0]["verdict"] == "not measured"  # no YOLO11s row in this folder
