"""The seed 002 method: options, Classness + NMS on hand-built candidates, exposure, patch mode."""

from __future__ import annotations

import numpy as np
import pytest

from pickpoint.errors import ConfigError
from pickpoint.models.candidates import Candidates
from pickpoint.pipeline import PerceptionConfig
from pickpoint.pipeline.config import parse_method_options
from pickpoint.pipeline.methods import FrameInputs, get_method
from pickpoint.pipeline.methods.ctd import CTD, CTDOptions, exposure, score_and_suppress
from pickpoint.rgbd import CameraRig, Intrinsics
from pickpoint.rgbd.fruit import classness

K = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)


def sphere_depth(centre_px=(320, 240), z_c=0.5, r=0.012, background_mm=900, shape=(480, 640)):
    """Depth (mm) of a sphere of radius ``r`` (m) whose centre projects to ``centre_px``."""
    h, w = shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    cu, cv = centre_px
    cx = (cu - K.cx) * z_c / K.fx
    cy = (cv - K.cy) * z_c / K.fy
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    c = np.array([cx, cy, z_c])
    b = d @ c
    disc = b**2 - (c @ c - r * r)
    t = b - np.sqrt(np.maximum(disc, 0))
    z = np.where(disc > 0, t * d[..., 2], background_mm / 1000.0)
    return np.rint(z * 1000).astype(np.uint16)


def test_options_defaults_follow_the_paper_and_bad_values_are_named():
    o = CTDOptions()
    assert (o.min_roi_px, o.nms, o.classness, o.grip_margin_m, o.input_mode) == (
        10, "cwd", "replace", 0.01, "patch")  # fmt: skip
    with pytest.raises(ConfigError, match="unknown ctd method options bogus; known: .*nms"):
        CTDOptions.from_mapping({"bogus": 1})
    with pytest.raises(ConfigError, match="nms: expected one of regular, weighted, .*got 'x'"):
        CTDOptions(nms="x")
    with pytest.raises(ConfigError, match="patch_px: expected an integer >= 1, got 0"):
        CTDOptions(patch_px=0)
    with pytest.raises(ConfigError, match="nms_iou: expected 0.0..1.0, got 1.5"):
        CTDOptions(nms_iou=1.5)
    with pytest.raises(ConfigError, match="patch_scale: expected 0.05..4 or null, got 9"):
        CTDOptions(patch_scale=9)


def test_method_options_travel_through_the_config_and_the_cli_parser():
    opts = parse_method_options(["nms=ciou", "patch_px=128", "patch_scale=null"])
    assert opts == {"nms": "ciou", "patch_px": 128, "patch_scale": None}
    cfg = PerceptionConfig(method="ctd", method_options=opts)
    assert PerceptionConfig.from_dict(cfg.to_dict()).method_options == opts
    method = get_method("ctd")(cfg, {0: "ripe"})
    assert method.options.nms == "ciou" and method.options.patch_px == 128
    assert method.pickable_ids == (0,)  # one target type: every class is a target
    with pytest.raises(ConfigError, match="--method-option 'nms': expected KEY=VALUE"):
        parse_method_options(["nms"])
    with pytest.raises(ConfigError, match="method_options must be a mapping"):
        PerceptionConfig(method_options=["nms=cwd"])


def test_classness_replaces_the_score_and_cwd_fuses_the_fruit_boxes():
    depth = sphere_depth()
    # the fruit spans about 2 * 600 * 12 / 488 = 29.5 px; two boxes on it, one on background
    fruit_a = [305.0, 225.0, 335.0, 255.0]
    fruit_b = [307.0, 225.0, 337.0, 255.0]
    background = [100.0, 100.0, 130.0, 130.0]  # 900 mm: beyond z_max 800 mm
    cand = Candidates(np.array([fruit_a, fruit_b, background], np.float32),
                      np.array([0.9, 0.6, 0.95], np.float32), np.zeros(3, np.int64))  # fmt: skip
    c = classness(depth, cand.boxes, 300, 800)
    assert c[2] == 0.0 and c[0] > 0.5  # background outside the depth range: no Classness
    pred = score_and_suppress(cand, depth, CTDOptions(), 300, 800, conf=0.25)
    assert len(pred.scores) == 1  # background dropped, the two fruit boxes fused
    # CWD (Eq. 11): W_i = S_i * CIoU(M, B_i) with S = Classness (replace mode); M = higher score
    import torch
    from torchvision.ops import complete_box_iou

    s = c[:2]
    m = int(np.argmax(s))
    ciou = complete_box_iou(torch.tensor(cand.boxes[m : m + 1]), torch.tensor(cand.boxes[:2]))[0]
    w = s * ciou.numpy()
    expected = (w[:, None] * cand.boxes[:2]).sum(0) / w.sum()
    np.testing.assert_allclose(pred.boxes[0], expected, atol=1e-4)
    assert pred.scores[0] == pytest.approx(s[m])
    assert pred.network_score[0] == pytest.approx(cand.scores[m])
    # with Classness off, the network scores rank and the background box survives
    off = score_and_suppress(
        cand, depth, CTDOptions(classness="off", nms="regular"), 300, 800, 0.25
    )
    assert off.scores.tolist() == pytest.approx([0.95, 0.9])
    # multiply: network score x Classness
    mul = score_and_suppress(cand, depth, CTDOptions(classness="multiply", nms="regular"), 300,
                             800, 0.0)  # fmt: skip
    assert mul.scores[0] == pytest.approx(max(0.9 * c[0], 0.6 * c[1]))


def test_empty_candidates_give_an_empty_prediction():
    depth = sphere_depth()
    pred = score_and_suppress(Candidates.empty(), depth, CTDOptions(), 300, 800, 0.25)
    assert pred.boxes.shape == (0, 4) and pred.scores.shape == (0,) and pred.candidates == 0


def test_exposure_of_a_clear_fruit_a_border_fruit_and_a_fruit_behind_a_leaf():
    depth = sphere_depth()
    box = np.array([[305.0, 225.0, 335.0, 255.0]])
    surface = np.array([0.488])
    assert exposure(depth, box, surface, CTDOptions()).tolist() == [True]
    occluded = depth.copy()
    occluded[225:240, 305:335] = 400  # a leaf 88 mm in front covers half the box
    assert exposure(occluded, box, surface, CTDOptions()).tolist() == [False]
    at_border = np.array([[0.0, 225.0, 30.0, 255.0]])
    assert exposure(depth, at_border, surface, CTDOptions()).tolist() == [False]
    elongated = np.array([[305.0, 225.0, 335.0, 240.0]])  # aspect 0.5: cut by something
    assert exposure(depth, elongated, surface, CTDOptions()).tolist() == [False]


class MarkerDetector:
    """A stand-in detector: in every image it reports the box of the pixels whose channel 3 is
    255 (score 0.9), in that image's pixels - so the mapping back from patches is checked."""

    def __init__(self):
        self.calls = []

    def predict(self, images, imgsz, conf, iou, max_det, device, verbose):
        import torch
        from ultralytics.engine.results import Results

        images = images if isinstance(images, list) else [images]
        self.calls.append([im.shape for im in images])
        out = []
        for im in images:
            ys, xs = np.nonzero(im[..., 3] == 255)
            rows = np.zeros((0, 6), np.float32)
            if xs.size:
                rows = np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1, 0.9, 0]],
                                np.float32)  # fmt: skip
            out.append(Results(im[..., :3], path="x", names={0: "ripe"},
                               boxes=torch.from_numpy(rows)))  # fmt: skip
        return out


def _frame_with_red_fruit():
    depth = sphere_depth(centre_px=(400, 315))
    color = np.zeros((480, 640, 3), np.uint8)
    color[...] = (40, 110, 30)  # leaf green: outside the Lab ROI
    yy, xx = np.mgrid[0:480, 0:640]
    disc = (xx - 400) ** 2 + (yy - 315) ** 2 <= 14**2
    color[disc] = (200, 30, 25)  # ripe red: inside the Lab thresholds of seed 002 §2.2.2
    return color, depth, disc


@pytest.mark.parametrize("scale", [None, 1.0])
def test_patch_mode_runs_the_roi_patches_as_one_batch_and_maps_boxes_back(scale):
    color, depth, disc = _frame_with_red_fruit()
    x = np.zeros((480, 640, 4), np.uint8)
    x[..., 3][disc] = 255
    cfg = PerceptionConfig(method="ctd", conf=0.0, near_mm=300, far_mm=1000,
                           method_options={"classness": "off", "patch_scale": scale})  # fmt: skip
    method = CTD(cfg, {0: "ripe"})
    det = MarkerDetector()
    frame = FrameInputs(color, depth, CameraRig.from_intrinsics(K))
    pred = method.predict(det, x, 320, frame=frame)
    patches = method.patch_boxes(frame)
    # the disc (x 386..414, y 301..329) lies in grid patches x 320-480, y 160-320 and y 320-480,
    # which touch and are merged into one
    assert patches.tolist() == [[320, 160, 480, 480]]
    assert len(det.calls) == 1 and len(det.calls[0]) == 1  # one batch of one merged patch
    ys, xs = np.nonzero(disc)
    tol = 1.0 if scale == 1.0 else 2.0  # half resolution: boxes snap to 2-px steps
    np.testing.assert_allclose(pred.boxes[0], [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1],
                               atol=tol)  # fmt: skip


def test_patch_mode_on_a_frame_without_roi_is_a_valid_empty_result():
    _, depth, _ = _frame_with_red_fruit()
    color = np.full((480, 640, 3), (40, 110, 30), np.uint8)
    cfg = PerceptionConfig(method="ctd", near_mm=300, far_mm=1000)
    method = CTD(cfg, {0: "ripe"})
    det = MarkerDetector()
    frame = FrameInputs(color, depth, CameraRig.from_intrinsics(K))
    pred = method.predict(det, np.zeros((480, 640, 4), np.uint8), 320, frame=frame)
    assert det.calls == [] and pred.boxes.shape == (0, 4)
    out = method.postprocess(pred, frame=frame)
    assert out.class_id.shape == (0,) and out.points_xy.shape == (0, 1, 2)


def test_predict_without_depth_is_refused():
    method = CTD(PerceptionConfig(method="ctd"), {0: "ripe"})
    with pytest.raises(ConfigError, match="method 'ctd' .* needs depth"):
        method.predict(MarkerDetector(), np.zeros((8, 8, 4), np.uint8), 32, frame=None)


def test_method_output_checks_method_depths_and_actionable_flags():
    from pickpoint.errors import ShapeError
    from pickpoint.pipeline.methods import MethodOutput

    args = (np.zeros(2), np.ones(2), np.zeros((2, 4)), np.zeros((2, 1, 2)), np.ones((2, 1)))
    out = MethodOutput(*args, points_depth_m=[[0.5], [np.nan]], actionable=[True, False])
    kept = out.select(np.array([False, True]))
    assert np.isnan(kept.points_depth_m[0, 0]) and kept.actionable.tolist() == [False]
    with pytest.raises(ShapeError, match=r"points_depth_m must be \(N, P\) = \(2, 1\)"):
        MethodOutput(*args, points_depth_m=np.zeros(2))
    with pytest.raises(ShapeError, match=r"actionable must be \(N,\) = \(2,\)"):
        MethodOutput(*args, actionable=[True])


def test_a_method_without_shipped_weights_names_the_shipped_ones():
    from pickpoint.errors import FileFormatError
    from pickpoint.pipeline.weights import default_weights

    with pytest.raises(FileFormatError, match=r"method 'mylab' ships no trained model \(shipped: "
                       r"\['ctd', 'scm', 'starbl', 'tmppd'\]\)"):  # fmt: skip
        default_weights("mylab")


def test_the_operating_point_a_model_carries_is_the_default_and_the_config_wins():
    from types import SimpleNamespace

    net = SimpleNamespace(yaml={"method_options": {"candidate_conf": 0.3, "min_score": 0.5}})
    model = SimpleNamespace(model=net, task="detect")
    m = CTD(PerceptionConfig(method="ctd"), {0: "ripe"})
    m.check_model(model, "w.pt")
    assert (m.options.candidate_conf, m.options.min_score) == (0.3, 0.5)
    m = CTD(PerceptionConfig(method="ctd", method_options={"min_score": 0.2}), {0: "ripe"})
    m.check_model(model, "w.pt")
    assert (m.options.candidate_conf, m.options.min_score) == (0.3, 0.2)
    net.yaml["method_options"] = {"nms": "bogus"}
    with pytest.raises(
        ConfigError, match="w.pt: method_options of the model: ctd method option nms"
    ):
        CTD(PerceptionConfig(method="ctd"), {0: "ripe"}).check_model(model, "w.pt")
