"""Training the second look: labels, the operating-point sweep, learning, the command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.errors import ConfigError
from pickpoint.eval.instances import Instances
from pickpoint.eval.second_look_train import (
    FrameCandidates,
    choose_min_score,
    class_ids,
    collect,
    label_candidates,
    outputs_of,
    train,
)
from pickpoint.models.second_look import Candidates
from pickpoint.pipeline.weights import default_weights


def _gt():
    """One pickable bunch with a visible point at (15, 2), one non-pickable bunch."""
    return Instances(
        np.array([[0, 0, 30, 30], [100, 100, 140, 150]], float), np.array([0, 1]), None,
        np.array([[[15, 2]], [[120, 101]]], float), np.array([[True], [False]]),
    )  # fmt: skip


def _cands():
    return Candidates(
        [[1, 0, 30, 31], [101, 100, 141, 150], [60, 60, 80, 80]], [0, 0, 1], [0.9, 0.6, 0.3],
        [[12, 6], [118, 102], [70, 61]], [0.9, 0.8, 0.7],
    )  # fmt: skip


def test_label_candidates_hand_built():
    label, offset = label_candidates(_cands(), _gt())
    assert label.tolist() == [0, 1, 2]
    np.testing.assert_allclose(offset[0], [3, -4])
    assert np.isnan(offset[1:]).all()  # no visible pickable point behind the others


def _swapped(inst):
    """The same instances with class ids 0 and 1 exchanged (a data set listing 'non-pickable'
    first)."""
    return Instances(inst.boxes, 1 - inst.classes, inst.scores, inst.keypoints, inst.visible)


def test_label_candidates_follow_the_pickable_id_not_class_0():
    label, offset = label_candidates(_cands(), _swapped(_gt()), pickable_id=1)
    assert label.tolist() == [0, 1, 2]  # the network's order: pickable, non-pickable, none
    np.testing.assert_allclose(offset[0], [3, -4])
    label, _ = label_candidates(_cands(), _swapped(_gt()))  # class 0 taken as pickable: wrong
    assert label.tolist() == [1, 0, 2]


def test_class_ids_from_names_and_refusals():
    assert class_ids({0: "non-pickable", 1: "pickable"}, "d.yaml") == (1, 0)
    assert class_ids({0: "pickable", 1: "other"}, "d.yaml") == (0, 1)
    with pytest.raises(ConfigError, match=r"d.yaml: .*two classes.*'pickable'.*\{0: 'ripe'"):
        class_ids({0: "ripe", 1: "unripe"}, "d.yaml")
    with pytest.raises(ConfigError, match="two classes"):
        class_ids({0: "pickable", 1: "non-pickable", 2: "leaf"}, "d.yaml")


def _frame(crops=None):
    cand = _cands()
    label, offset = label_candidates(cand, _gt())
    crops = np.zeros((3, 4, 16, 16), np.uint8) if crops is None else crops
    return FrameCandidates(cand, crops, np.zeros((3, 7), np.float32), label, offset, _gt())


def test_choose_min_score_hand_computed():
    fr = _frame()
    # second look: cand 0 pickable 0.88, cand 1 pickable 0.6 (wrong: it is non-pickable),
    # cand 2 no bunch; offsets move cand 0 onto the label (+3, -4 px = 3/16, -4/16)
    logits = np.log(np.array([[0.88, 0.06, 0.06], [0.6, 0.2, 0.2], [0.1, 0.1, 0.8]]))
    out = np.concatenate([logits, [[3 / 16, -4 / 16], [0, 0], [0, 0]]], 1).astype(np.float32)
    best, rows = choose_min_score([out], [fr], decision="classify", thresholds=(0.5, 0.7))
    by = {r["min_score"]: r for r in rows}
    assert by[0.5]["P"] == 0.5 and by[0.5]["R"] == 1.0  # cand 1 is a false pickable
    assert by[0.7]["P"] == 1.0 and by[0.7]["R"] == 1.0 and best == 0.7
    assert by[0.7]["median_px"] == pytest.approx(0.0, abs=1e-5)
    # points only: the detector's own classes and scores (cand 1 pickable at 0.6)
    _, rows = choose_min_score([out], [fr], decision="points", thresholds=(0.5, 0.7))
    by = {r["min_score"]: r for r in rows}
    assert by[0.5]["P"] == 0.5 and by[0.7]["P"] == 1.0


def test_choose_min_score_same_answer_with_swapped_class_ids():
    logits = np.log(np.array([[0.88, 0.06, 0.06], [0.6, 0.2, 0.2], [0.1, 0.1, 0.8]]))
    out = np.concatenate([logits, [[3 / 16, -4 / 16], [0, 0], [0, 0]]], 1).astype(np.float32)
    fr = _frame()
    cand = _cands()
    swapped_cand = Candidates(cand.xyxy, 1 - cand.cls, cand.conf, cand.point, cand.point_conf)
    label, offset = label_candidates(swapped_cand, _swapped(_gt()), pickable_id=1)
    fr2 = FrameCandidates(swapped_cand, fr.crops, fr.feats, label, offset, _swapped(_gt()))
    for d in ("classify", "points", "merge"):
        a = choose_min_score([out], [fr], decision=d, thresholds=(0.5, 0.7))
        b = choose_min_score([out], [fr2], decision=d, thresholds=(0.5, 0.7), ids=(1, 0))
        assert a == b


def test_train_learns_a_separable_rule():
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(24):
        crops = rng.integers(0, 40, (3, 4, 48, 48), np.uint8)
        # pickable: a bright square in the middle; non-pickable: a bright band across (both
        # inside the 32 px window wherever the +-8 px jitter puts it)
        crops[0, :, 20:28, 20:28] = 250
        crops[1, :, 22:26, :] = 250
        frames.append(_frame(crops))
    net = train(frames, 32, jitter=8, epochs=12, batch=16, lr=3e-3, log=lambda s: None)
    outs = outputs_of(net, frames, 32, jitter=8)
    pred = np.concatenate([o[:, :3].argmax(1) for o in outs])
    want = np.concatenate([f.label for f in frames])
    assert (pred == want).mean() >= 0.9


def test_train_refuses_a_split_without_pickable_candidates():
    fr = _frame()
    fr.label[:] = 1
    with pytest.raises(ConfigError, match="no candidate overlaps a pickable bunch"):
        train([fr], 16, jitter=0, epochs=1, log=lambda s: None)


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("sl") / "set"
    assert main(["synth", "--out", str(out), "--n", "12", "--seed", "5", "--size", "640x480",
                 "--split", "6:3:3", "--quiet"]) == 0  # fmt: skip
    return out / "data.yaml"


def test_command_writes_a_checkpoint_the_pipeline_uses(tiny_set, tmp_path):
    from pickpoint.pipeline import HarvestPerception
    from pickpoint.pipeline.weights import default_weights

    out = tmp_path / "with-look.pt"
    args = ["second-look", "--detector", str(default_weights()), "--data", str(tiny_set),
            "--out", str(out), "--epochs", "1"]  # fmt: skip
    assert main(args) == 0
    report = json.loads(out.with_suffix(".second-look.json").read_text())
    assert set(report["sweeps"]) == {"detector", "points", "classify", "merge"}
    f1 = report["best_f1"]
    best = max(f1[d] for d in ("points", "classify", "merge"))
    assert f1[report["decision"]] == best  # the best way, the simplest of a tie
    assert [d for d in ("points", "classify", "merge") if f1[d] == best][0] == report["decision"]
    hp = HarvestPerception(str(out), backend="torch")
    assert hp.method.second_look is not None
    assert hp.method.second_look.min_score == report["min_score"]


def test_recalibrate_keeps_the_network_and_chooses_again(tiny_set, tmp_path, capsys):
    import torch

    from pickpoint.models.checkpoints import load_checkpoint_dict
    from pickpoint.models.second_look import CHECKPOINT_KEY, read_state

    trained = tmp_path / "with-look.pt"
    assert main(["second-look", "--detector", str(default_weights()), "--data", str(tiny_set),
                 "--out", str(trained), "--epochs", "1"]) == 0  # fmt: skip
    again = tmp_path / "again.pt"
    assert main(["second-look", "--detector", str(trained), "--data", str(tiny_set),
                 "--calib-split", "test", "--out", str(again), "--recalibrate"]) == 0  # fmt: skip
    report = json.loads(again.with_suffix(".second-look.json").read_text())
    first = json.loads(trained.with_suffix(".second-look.json").read_text())
    assert report["was"] == {"decision": first["decision"], "min_score": first["min_score"],
                             "tta": "none"}  # fmt: skip
    assert report["tta"] == "none"  # kept from the checkpoint
    assert report["calibrated_on"].endswith("data.yaml:test")
    a = read_state(load_checkpoint_dict(trained))
    b = read_state(load_checkpoint_dict(again))
    assert (b["decision"], b["min_score"]) == (report["decision"], report["min_score"])
    assert b["trained_on"] == a["trained_on"]
    for k, v in a["state_dict"].items():  # the same network
        assert torch.equal(b["state_dict"][k], v)
    # a checkpoint without a second look is refused with the way to make one
    bare = load_checkpoint_dict(default_weights())
    bare.pop(CHECKPOINT_KEY)
    torch.save(bare, tmp_path / "bare.pt")
    capsys.readouterr()
    assert main(["second-look", "--detector", str(tmp_path / "bare.pt"), "--data", str(tiny_set),
                 "--out", str(tmp_path / "x.pt"), "--recalibrate"]) == 2  # fmt: skip
    assert "bare.pt: carries no second look to recalibrate" in capsys.readouterr().err


def test_flip_views_are_stored_and_kept_by_recalibration(tiny_set, tmp_path):
    from pickpoint.models.checkpoints import load_checkpoint_dict
    from pickpoint.models.second_look import read_state

    out = tmp_path / "flip.pt"
    assert main(["second-look", "--detector", str(default_weights()), "--data", str(tiny_set),
                 "--out", str(out), "--epochs", "1", "--tta", "flip"]) == 0  # fmt: skip
    report = json.loads(out.with_suffix(".second-look.json").read_text())
    assert report["tta"] == "flip"
    assert read_state(load_checkpoint_dict(out))["tta"] == "flip"
    again = tmp_path / "again.pt"
    assert main(["second-look", "--detector", str(out), "--data", str(tiny_set),
                 "--out", str(again), "--recalibrate"]) == 0  # fmt: skip
    assert read_state(load_checkpoint_dict(again))["tta"] == "flip"
    plain = tmp_path / "plain.pt"
    assert main(["second-look", "--detector", str(out), "--data", str(tiny_set),
                 "--out", str(plain), "--recalibrate", "--tta", "none"]) == 0  # fmt: skip
    assert read_state(load_checkpoint_dict(plain))["tta"] == "none"


def test_collect_with_flip_views_fuses_the_mirror(tiny_set):
    from pickpoint.eval.dataset import load_split
    from pickpoint.models import PickpointYOLO
    from pickpoint.models.flip_views import mirrored, two_view_candidates

    det = PickpointYOLO(str(default_weights()))
    split = load_split(tiny_set, "val")
    frames = collect(det, split, 320, 32, channels=4, tta="flip")
    img = split.read(0, 4)
    res = det.predict([img, mirrored(img)], imgsz=320, conf=0.05, iou=0.7, verbose=False)
    want = two_view_candidates(res[0], res[1], img.shape[1])
    np.testing.assert_allclose(frames[0].cand.xyxy, want.xyxy, atol=1e-3)
    np.testing.assert_allclose(frames[0].cand.conf, want.conf, atol=1e-5)
    with pytest.raises(ConfigError, match="tta must be one of"):
        collect(det, split, 320, 32, channels=4, tta="both")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--window", "40"], "--window must be a multiple of 16"),
        (["--epochs", "0"], "--epochs must be >= 1"),
        (["--calib-split", "train"], "must differ"),
        (["--candidate-conf", "1.5"], "--candidate-conf must be in"),
    ],
)
def test_command_refuses_bad_values(tmp_path, capsys, extra, message):
    from pickpoint.pipeline.weights import default_weights

    args = ["second-look", "--detector", str(default_weights()), "--data", "d.yaml",
            "--out", str(tmp_path / "o.pt"), *extra]  # fmt: skip
    assert main(args) == 2
    assert message in capsys.readouterr().err


def test_command_refuses_missing_detector_and_overwriting_it(tmp_path, capsys):
    assert main(["second-look", "--detector", str(tmp_path / "no.pt"), "--data", "d.yaml",
                 "--out", str(tmp_path / "o.pt")]) == 2  # fmt: skip
    assert "no such checkpoint" in capsys.readouterr().err
    det = tmp_path / "d.pt"
    det.write_bytes(b"x")
    assert main(["second-look", "--detector", str(det), "--data", "d.yaml", "--out",
                 str(det)]) == 2  # fmt: skip
    assert "--out must differ" in capsys.readouterr().err
