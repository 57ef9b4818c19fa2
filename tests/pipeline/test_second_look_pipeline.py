"""The second look inside ``HarvestPerception`` (seed 000 method, docs/second-look.md).

A hand-made second look whose network ignores its input (zero last layer, chosen bias) makes
the expected outputs exact: a constant offset moves every pickable point by a known number of
pixels, a constant class decides every target.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pickpoint.data.synth import SceneGenerator
from pickpoint.errors import ConfigError
from pickpoint.models.second_look import OFFSET_SCALE_PX, build_net
from pickpoint.models.second_look_runtime import attach_second_look, make_state
from pickpoint.pipeline import HarvestPerception, PerceptionConfig
from pickpoint.pipeline.weights import default_weights


def _detector_only():
    """The shipped detector without any second look it may carry."""
    return {"second_look": False}


def _constant_look(tmp_path, bias, decision, min_score=0.4, name="look.pt", tta="none"):
    net = build_net(4, 64)
    with torch.no_grad():
        last = net.head[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor(bias, dtype=torch.float32))
    state = make_state(net, 4, 64, min_score, decision, "constant test network", tta)
    return str(attach_second_look(default_weights(), tmp_path / name, state))


@pytest.fixture(scope="module")
def frames():
    gen = SceneGenerator(seed=1)
    return [gen.frame(i).rgbd_frame() for i in range(3)]


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_points_only_moves_pickable_points_by_the_offset(tmp_path, frames, backend):
    dx, dy = 0.25, -0.125  # -> +4 px, -2 px
    weights = _constant_look(tmp_path, [0.0, 0.0, 0.0, dx, dy], decision="points")
    looked = HarvestPerception(weights, backend=backend)
    plain = HarvestPerception(
        default_weights(),
        config=PerceptionConfig(conf=0.4, method_options=_detector_only()),
        backend=backend,
    )
    assert looked.method.second_look is not None
    moved = 0
    for f in frames:
        a, b = looked(f), plain(f)
        assert a.class_id.tolist() == b.class_id.tolist()
        np.testing.assert_allclose(a.confidence, b.confidence, atol=1e-6)
        np.testing.assert_allclose(a.xyxy, b.xyxy, atol=1e-3)
        pick = np.isfinite(b.pick_xy[:, 0])
        want = b.pick_xy[pick] + np.array([dx, dy]) * OFFSET_SCALE_PX
        np.testing.assert_allclose(a.pick_xy[pick], want, atol=1e-3)
        assert np.isnan(a.pick_xy[~pick]).all()
        moved += int(pick.sum())
    assert moved >= 3


def test_classify_takes_class_and_score_from_the_second_look(tmp_path, frames):
    # pickable logit 3, others 0: every target pickable at e^3 / (e^3 + 2)
    weights = _constant_look(tmp_path, [3.0, 0.0, 0.0, 0.0, 0.0], decision="classify")
    looked = HarvestPerception(weights, backend="torch")
    p = np.exp(3) / (np.exp(3) + 2)
    res = looked(frames[0])
    assert len(res) >= 1 and (res.class_id == 0).all()
    np.testing.assert_allclose(res.confidence, p, rtol=1e-5)
    # above the stored min_score unless overridden
    strict = HarvestPerception(
        weights, config=PerceptionConfig(method_options={"min_score": 0.95}), backend="torch"
    )
    assert len(strict(frames[0])) == 0


def test_merge_gives_one_target_per_bunch(tmp_path, frames):
    from pickpoint.boxes import box_iou

    # every candidate pickable by the second look; merge with the detector's summed scores
    weights = _constant_look(tmp_path, [3.0, 0.0, 0.0, 0.0, 0.0], decision="merge",
                             min_score=0.3)  # fmt: skip
    looked = HarvestPerception(weights, backend="torch")
    assert looked.method.second_look.decision == "merge"
    seen = 0
    for f in frames:
        r = looked(f)
        assert (r.class_id == 0).all()
        iou = box_iou(r.xyxy, r.xyxy)
        np.fill_diagonal(iou, 0.0)
        assert (iou < 0.6).all()  # no bunch is reported twice
        assert (r.confidence >= 0.3).all() and (r.confidence <= 1.0).all()
        seen += len(r.class_id)
    assert seen >= 3


def test_second_look_off_is_the_detector_alone(tmp_path, frames):
    weights = _constant_look(tmp_path, [0.0, 0.0, 0.0, 1.0, 1.0], decision="points")
    cfg = PerceptionConfig(conf=0.4, method_options={"second_look": False})
    off = HarvestPerception(weights, config=cfg, backend="torch")
    plain = HarvestPerception(
        default_weights(),
        config=PerceptionConfig(conf=0.4, method_options=_detector_only()),
        backend="torch",
    )
    assert off.method.second_look is None
    a, b = off(frames[1]), plain(frames[1])
    np.testing.assert_allclose(a.pick_xy, b.pick_xy, atol=1e-6)


@pytest.mark.parametrize(("tta", "backend"), [("none", "torch"), ("flip", "onnx")])
def test_a_batch_gives_the_frame_by_frame_results(tmp_path, frames, tta, backend):
    # with the mirror view a batch of N frames is one network call on 2N inputs
    weights = _constant_look(tmp_path, [0.0, 0.0, 0.0, 0.5, 0.0], decision="points", tta=tta)
    hp = HarvestPerception(weights, backend=backend)
    assert hp.method.tta == tta
    assert hp.method.batches  # one network call, then the second look per frame
    batch = hp.perceive_batch(frames)
    for f, r in zip(frames, batch, strict=True):
        single = hp(f)
        assert r.class_id.tolist() == single.class_id.tolist()
        np.testing.assert_allclose(r.pick_xy, single.pick_xy, atol=1e-2)


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_flip_views_give_the_fused_candidates_of_frame_and_mirror(tmp_path, frames, backend):
    from pickpoint.models import PickpointYOLO
    from pickpoint.models.flip_views import mirrored, two_view_candidates

    weights = _constant_look(tmp_path, [0.0, 0.0, 0.0, 0.0, 0.0], "points", 0.3, tta="flip")
    hp = HarvestPerception(weights, backend=backend)
    assert hp.method.tta == "flip"
    det = PickpointYOLO(weights)
    seen = 0
    for f in frames:
        x = hp.prepare(f)[0]
        res = det.predict([x, mirrored(x)], imgsz=hp.imgsz, conf=0.05, iou=hp.config.iou,
                          verbose=False)  # fmt: skip
        want = two_view_candidates(res[0], res[1], x.shape[1])
        keep = want.conf >= 0.3
        # the method's targets, before the shared 3D stage's distance filter and duplicates
        got = hp.method.postprocess(hp.method.predict(hp.model, x, hp.imgsz))
        np.testing.assert_allclose(got.confidence, want.conf[keep], atol=2e-3)
        np.testing.assert_allclose(got.xyxy, want.xyxy[keep], atol=0.5)
        assert got.class_id.tolist() == want.cls[keep].tolist()
        seen += len(got.class_id)
    assert seen >= 3
    # option tta: none reads the frame once, as a second look stored without the mirror does
    once = HarvestPerception(weights, config=PerceptionConfig(method_options={"tta": "none"}),
                             backend=backend)  # fmt: skip
    plain = HarvestPerception(_constant_look(tmp_path, [0.0] * 5, "points", 0.3, "p.pt"),
                              backend=backend)  # fmt: skip
    assert once.method.tta == "none" and plain.method.tta == "none"
    a, b = once(frames[0]), plain(frames[0])
    np.testing.assert_allclose(a.confidence, b.confidence, atol=1e-6)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"min_score": 2}, "min_score: expected 0..1"),
        ({"tta": "both"}, "tta: expected one of none, flip or null, got 'both'"),
        ({"second_look": "yes"}, "second_look: expected true or false"),
        ({"decision": "vote"}, "decision: expected one of points, classify, merge or null"),
        ({"classify": True}, "known: candidate_conf, decision"),
    ],
)
def test_bad_options_are_refused(options, message):
    with pytest.raises(ConfigError, match=message):
        HarvestPerception(
            default_weights(), config=PerceptionConfig(method_options=options), backend="torch"
        )


def test_a_second_look_needs_one_pickable_and_one_other_class(tmp_path):
    weights = _constant_look(tmp_path, [0.0, 0.0, 0.0, 0.0, 0.0], decision="points")
    both = PerceptionConfig(pickable_names=("pickable", "non-pickable"))
    with pytest.raises(ConfigError, match="one pickable and one non-pickable class"):
        HarvestPerception(weights, config=both, backend="torch")
    # the detector alone accepts that setting
    off = PerceptionConfig(pickable_names=both.pickable_names,
                           method_options={"second_look": False})  # fmt: skip
    assert HarvestPerception(weights, config=off, backend="torch").method.second_look is None


def test_the_second_look_reads_the_models_own_pickable_id(tmp_path):
    # naming the other class pickable makes id 1 the pickable one: the candidates' "is
    # pickable" feature and the class mapping follow that id, not class 0
    weights = _constant_look(tmp_path, [0.0, 0.0, 0.0, 0.0, 0.0], decision="points")
    default = HarvestPerception(weights, backend="torch").method
    assert default.second_look.pickable_id == 0 and default._look_ids == (0, 1)
    flipped = PerceptionConfig(pickable_names=("non-pickable",))
    method = HarvestPerception(weights, config=flipped, backend="torch").method
    assert method.second_look.pickable_id == 1 and method._look_ids == (1, 0)
