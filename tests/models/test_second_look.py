"""The second look's pieces: crops, features, the decision, the stored state, both runtimes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pickpoint.errors import CheckpointError, ConfigError, ShapeError
from pickpoint.models.second_look import (
    CHECKPOINT_KEY,
    OFFSET_SCALE_PX,
    Candidates,
    build_net,
    candidate_features,
    crop_windows,
    decide,
    read_state,
)
from pickpoint.models.second_look_runtime import SecondLook, attach_second_look, make_state


def _cand(xyxy, cls, conf, point, point_conf=None):
    n = len(cls)
    return Candidates(xyxy, cls, conf, point, np.ones(n) if point_conf is None else point_conf)


def test_crop_windows_places_pixels_and_zero_pads():
    img = np.zeros((40, 60, 4), np.uint8)
    img[10, 20] = (255, 0, 0, 51)  # row 10, column 20
    crops = crop_windows(img, np.array([[20.5, 10.5], [20.0, 10.0], [1.0, 1.0], [np.nan, 3]]), 8)
    assert crops.shape == (4, 4, 8, 8) and crops.dtype == np.float32
    # centre (20.5, 10.5) -> window columns 16..23, rows 6..13: the pixel at (4, 4)
    assert crops[0, 0, 4, 4] == 1.0 and crops[0, 3, 4, 4] == pytest.approx(0.2)
    assert crops[0].sum() == pytest.approx(1.2)
    assert crops[1, 0, 4, 4] == 1.0  # floor(20.0) = 20: the same window
    # centre (1, 1): window columns -3..4 - the three columns/rows left of the frame are zero
    img2 = np.full((40, 60, 4), 255, np.uint8)
    c = crop_windows(img2, np.array([[1.0, 1.0]]), 8)[0, 0]
    assert (c[:3] == 0).all() and (c[:, :3] == 0).all() and (c[3:, 3:] == 1).all()
    assert (crops[3] == 0).all()  # no point: an empty crop


def test_crop_windows_unscaled_keeps_the_uint8_values():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (30, 40, 4), np.uint8)
    centres = np.array([[5.0, 5.0], [20.3, 14.9], [39.0, 29.0]])
    raw = crop_windows(img, centres, 16, scale=False)
    assert raw.dtype == np.uint8
    np.testing.assert_array_equal(raw[1, :, 0, 0], img[6, 12])  # window starts at (12, 6)
    np.testing.assert_allclose(crop_windows(img, centres, 16), raw / 255.0, rtol=0, atol=1e-7)


def test_crop_windows_refuses_non_uint8():
    with pytest.raises(ShapeError, match="uint8"):
        crop_windows(np.zeros((4, 4, 3), np.float32), np.zeros((1, 2)), 4)


def test_candidate_features_hand_values():
    c = _cand([[10, 20, 50, 100]], [0], [0.7], [[30, 40]], [0.9])
    f = candidate_features(c, (200, 100))
    np.testing.assert_allclose(f[0], [0.7, 1.0, 0.9, 0.4, 0.4, 0.5, 0.25], rtol=1e-6)
    # a model whose pickable class is 1: the flag follows the id
    assert candidate_features(c, (200, 100), pickable_id=1)[0, 1] == 0.0


def _outputs(logits, offsets):
    return np.concatenate([np.asarray(logits, np.float32), np.asarray(offsets, np.float32)], 1)


def test_decide_classifies_suppresses_and_moves_points():
    # two boxes of one bunch (one per detector class) and a third, separate box
    c = _cand([[0, 0, 10, 10], [0, 0, 10, 11], [50, 50, 60, 60]], [0, 1, 1], [0.6, 0.5, 0.3],
              [[5, 1], [5, 2], [55, 51]])  # fmt: skip
    logits = [[2.0, 0.0, 0.0], [0.0, 3.0, 0.0], [3.0, 0.0, 0.0]]  # pickable, non-p., pickable
    out = _outputs(logits, [[0.25, -0.125]] * 3)
    keep, cls, score, pts = decide(c, out, min_score=0.5, nms_iou=0.5)
    p1 = np.exp(3) / (np.exp(3) + 2)  # the two confident ones
    # box 1 (non-pickable, p1) beats box 0 (pickable, e^2/(e^2+2)) for the same bunch
    assert keep.tolist() == [1, 2] and cls.tolist() == [1, 0]
    np.testing.assert_allclose(score, [p1, p1], rtol=1e-6)
    np.testing.assert_allclose(pts, [[5, 2], [55 + 0.25 * OFFSET_SCALE_PX, 51 - 2]])
    keep, *_ = decide(c, out, min_score=0.96)
    assert keep.tolist() == []  # p1 = 0.909 < 0.96


def test_decide_points_only_keeps_the_detector_decision():
    c = _cand([[0, 0, 10, 10], [0, 0, 10, 11], [50, 50, 60, 60]], [0, 1, 0], [0.6, 0.5, 0.3],
              [[5, 1], [5, 2], [55, 51]])  # fmt: skip
    out = _outputs([[0, 9, 0]] * 3, [[0.5, 0.5]] * 3)
    keep, cls, score, pts = decide(c, out, min_score=0.4, decision="points")
    assert keep.tolist() == [0, 1] and cls.tolist() == [0, 1]
    np.testing.assert_allclose(score, [0.6, 0.5])
    np.testing.assert_allclose(pts, [[13, 9], [5, 2]])  # only the pickable point moves
    _, _, _, pts = decide(c, out, min_score=0.4, decision="points", refine_point=False)
    np.testing.assert_allclose(pts, [[5, 1], [5, 2]])


def test_decide_merge_makes_one_target_per_bunch():
    # bunch A: pickable 0.45 and 0.30, non-pickable 0.40 (all overlapping); bunch B: two
    # confident boxes of both classes (0.7 + 0.6 -> capped at 1); bunch C: pickable 0.2 alone
    c = _cand([[0, 0, 10, 10], [0, 0, 10, 11], [0, 1, 10, 11], [50, 50, 60, 60], [50, 50, 61, 60],
               [100, 100, 110, 110]], [0, 0, 1, 1, 0, 0], [0.45, 0.30, 0.40, 0.7, 0.6, 0.2],
              [[5, 1], [5, 2], [5, 3], [55, 51], [55, 52], [105, 101]])  # fmt: skip
    # the second look: pickable for bunch A's leader, non-pickable for B's, pickable for C
    logits = [[2, 0, 0], [0, 0, 0], [0, 0, 0], [0, 2, 0], [0, 0, 0], [2, 0, 0]]
    out = _outputs(logits, [[0.25, 0.0]] * 6)
    keep, cls, score, pts = decide(c, out, min_score=0.5, nms_iou=0.6, decision="merge")
    assert keep.tolist() == [3, 0] and cls.tolist() == [1, 0]
    np.testing.assert_allclose(score, [1.0, 0.85], rtol=1e-6)  # A: max pickable + non-pickable
    np.testing.assert_allclose(pts, [[55, 51], [5 + 4, 1]])  # only the pickable point moves
    keep, _, score, _ = decide(c, out, min_score=0.1, nms_iou=0.6, decision="merge")
    assert keep.tolist() == [3, 0, 5] and score[2] == pytest.approx(0.2)


def test_decide_refuses_an_unknown_decision():
    c = _cand([[0, 0, 1, 1]], [0], [0.5], [[0, 0]])
    with pytest.raises(ConfigError, match="decision must be one of"):
        decide(c, np.zeros((1, 5)), 0.5, decision="vote")


def test_decide_refuses_wrong_outputs_and_handles_no_candidates():
    c = _cand([[0, 0, 1, 1]], [0], [0.5], [[0, 0]])
    with pytest.raises(ShapeError, match=r"\(1, 5\)"):
        decide(c, np.zeros((1, 4)), 0.5)
    keep, cls, score, pts = decide(_cand(np.zeros((0, 4)), [], [], np.zeros((0, 2))),
                                   np.zeros((0, 5)), 0.5)  # fmt: skip
    assert len(keep) == len(cls) == len(score) == 0 and pts.shape == (0, 2)


def _state(min_score=0.5, decision="points", window=32, channels=4):
    torch.manual_seed(0)
    return make_state(build_net(channels, window), channels, window, min_score, decision, "test")


def test_read_state_checks_fields_and_version():
    assert read_state({"model": None}) is None
    st = _state()
    assert read_state({CHECKPOINT_KEY: st}) == st  # a checked copy
    with pytest.raises(CheckpointError, match="x.pt: .* must hold"):
        read_state({CHECKPOINT_KEY: {"version": 1}}, "x.pt")
    with pytest.raises(CheckpointError, match="x.pt: .*version None"):
        read_state({CHECKPOINT_KEY: [1, 2]}, "x.pt")
    with pytest.raises(CheckpointError, match="version 9"):
        read_state({CHECKPOINT_KEY: {**st, "version": 9}}, "x.pt")


def test_torch_and_onnx_runtimes_agree():
    st = _state()
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (60, 80, 4), np.uint8)
    c = _cand([[5, 5, 30, 40], [40, 10, 70, 50]], [0, 1], [0.8, 0.3], [[12, 8], [60, 12]])
    a, b = SecondLook(st, "torch")(img, c), SecondLook(st, "onnx")(img, c)
    assert a.shape == (2, 5)
    np.testing.assert_allclose(a, b, atol=1e-4)
    assert SecondLook(st, "onnx")(img, _cand(np.zeros((0, 4)), [], [], np.zeros((0, 2)))).shape \
        == (0, 5)  # fmt: skip


def test_second_look_refuses_mismatched_weights_and_channels():
    st = _state()
    bad = {**st, "state_dict": {k: v for k, v in st["state_dict"].items() if "head" not in k}}
    with pytest.raises(CheckpointError, match="do not fit"):
        SecondLook(bad, "torch", "m.pt")
    look = SecondLook(st, "torch")
    with pytest.raises(CheckpointError, match="4 channels"):
        look(np.zeros((40, 40, 3), np.uint8), _cand([[0, 0, 1, 1]], [0], [0.5], [[0, 0]]))


def test_read_state_reads_version_1_and_refuses_bad_decisions():
    v1 = {k: v for k, v in _state().items() if k != "decision"}
    v1.update(version=1, classify=True)
    assert read_state({CHECKPOINT_KEY: v1})["decision"] == "classify"
    assert read_state({CHECKPOINT_KEY: {**v1, "classify": False}})["decision"] == "points"
    assert v1["classify"] is True  # the stored dict is not changed
    with pytest.raises(CheckpointError, match=r"version 1 must hold .*'classify'"):
        read_state({CHECKPOINT_KEY: _state() | {"version": 1}})
    with pytest.raises(CheckpointError, match="decision 'vote'; expected one of"):
        read_state({CHECKPOINT_KEY: _state() | {"decision": "vote"}})
    with pytest.raises(CheckpointError, match="version 4; this pickpoint reads versions 1 to 3"):
        read_state({CHECKPOINT_KEY: _state() | {"version": 4}})


def test_read_state_reads_version_2_without_a_mirror_view_and_checks_tta():
    v2 = {k: v for k, v in _state().items() if k != "tta"} | {"version": 2}
    assert read_state({CHECKPOINT_KEY: v2})["tta"] == "none"
    assert read_state({CHECKPOINT_KEY: _state() | {"tta": "flip"}})["tta"] == "flip"
    with pytest.raises(CheckpointError, match=r"version 3 must hold .*'tta'"):
        read_state({CHECKPOINT_KEY: v2 | {"version": 3}})
    with pytest.raises(CheckpointError, match="tta 'rotate'; expected one of"):
        read_state({CHECKPOINT_KEY: _state() | {"tta": "rotate"}})


def test_attach_round_trips_through_the_restricted_loader(tmp_path):
    from pickpoint.models import PickpointYOLO
    from pickpoint.models.checkpoints import load_checkpoint_dict
    from pickpoint.pipeline.weights import default_weights

    st = _state(min_score=0.45, decision="classify")
    out = attach_second_look(default_weights(), tmp_path / "m.pt", st)
    ckpt = load_checkpoint_dict(out)  # weights_only: plain tensors and numbers only
    got = read_state(ckpt, str(out))
    assert (got["min_score"], got["decision"], got["trained_on"]) == (0.45, "classify", "test")
    for k, v in st["state_dict"].items():
        assert torch.equal(got["state_dict"][k], v)
    assert PickpointYOLO(str(out)).task == "pose"  # still an ordinary Ultralytics checkpoint
    with pytest.raises(CheckpointError, match="must hold"):
        attach_second_look(default_weights(), tmp_path / "bad.pt", {"version": 1})
    assert not (tmp_path / "bad.pt").exists()
