"""Grad-CAM of single detections (seed 001 §2.7, Fig. 10): the map's arithmetic by hand, the
anchor and target of a detection, parity with ``model.predict``, the 3- and 4-channel input
paths, and ``pickpoint explain`` with its error messages."""

from __future__ import annotations

import json
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import torch

from pickpoint.cli import main
from pickpoint.errors import ConfigError, ShapeError
from pickpoint.eval import _gradcam_io as io
from pickpoint.eval.gradcam import (
    Detection,
    Explanation,
    GradCAM,
    NoDetectionsError,
    combine_maps,
    explain,
    gradcam_map,
    match_anchor,
    overlay_heatmap,
    resolve_layers,
)

NAMES = {0: "pickable", 1: "non-pickable"}


def _sigmoid(z: float) -> float:
    return 1.0 / (1.0 + np.exp(-z))


# ---- the map by hand --------------------------------------------------------------------------


def test_gradcam_map_by_hand():
    a = np.array([[[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 2.0]]])
    # alpha = (1, 0.25): 1 * A0 + 0.25 * A1 = [[1, 0], [0, 0.5]], max 1
    g = np.stack([np.ones((2, 2)), np.full((2, 2), 0.25)])
    cam = gradcam_map(a, g)
    assert cam.dtype == np.float32 and cam.tolist() == [[1.0, 0.0], [0.0, 0.5]]
    # alpha = (2, -0.5): [[2, 0], [0, -1]] -> ReLU -> [[2, 0], [0, 0]] -> / 2
    g2 = np.stack([np.full((2, 2), 2.0), np.array([[0.0, -1.0], [-1.0, 0.0]])])
    assert gradcam_map(a, g2).tolist() == [[1.0, 0.0], [0.0, 0.0]]
    # only negative evidence: an all-zero map, not NaN
    assert gradcam_map(a, -g).tolist() == [[0.0, 0.0], [0.0, 0.0]]
    # tensors with a batch axis of 1 give the same map
    assert np.array_equal(gradcam_map(torch.tensor(a)[None], torch.tensor(g)[None]), cam)
    with pytest.raises(ShapeError, match="must both be"):
        gradcam_map(a, g[:1])


def test_combine_maps_normalises_each_layer_then_the_sum():
    m1 = np.array([[2.0, 0.0], [0.0, 0.0]])
    m2 = np.array([[0.0, 0.0], [0.0, 8.0]])
    assert combine_maps([m1, m2]).tolist() == [[1.0, 0.0], [0.0, 1.0]]  # not 2:8
    assert combine_maps([m1, np.zeros((2, 2))]).tolist() == [[1.0, 0.0], [0.0, 0.0]]
    with pytest.raises(ConfigError):
        combine_maps([])


def test_overlay_heatmap_blends_jet():
    black = np.zeros((2, 3, 3), np.uint8)
    hot = overlay_heatmap(black, np.ones((2, 3)), alpha=1.0)
    assert hot.dtype == np.uint8 and (hot == [128, 0, 0]).all()  # JET(1) dark red, in RGB
    cold = overlay_heatmap(np.full((2, 3, 3), 255, np.uint8), np.zeros((2, 3)), alpha=0.5)
    assert (cold == [128, 128, 192]).all()  # 0.5 * 255 + 0.5 * JET(0) = (0, 0, 128)
    half = overlay_heatmap(black, np.zeros((1, 1)), alpha=0.0)  # a smaller map is resized
    assert half.shape == (2, 3, 3) and not half.any()
    with pytest.raises(ConfigError, match="alpha"):
        overlay_heatmap(black, np.ones((2, 3)), alpha=1.5)
    with pytest.raises(ShapeError):
        overlay_heatmap(black[..., 0], np.ones((2, 3)))


def test_match_anchor_prefers_the_detection_class_then_iou_then_score():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [50, 50, 60, 60], [0, 0, 10, 10.0]])
    scores = np.array([[0.9, 0.1, 0.8, 0.2], [0.1, 0.9, 0.1, 0.7]])  # (nc=2, A=4)
    box = np.array([0, 0, 10, 10.0])
    assert match_anchor(box, boxes, scores, 0) == 0  # exact box of class 0
    assert match_anchor(box, boxes, scores, 1) == 3  # IoU 1 beats anchor 1's 0.81
    # no anchor has the asked class as its best: all compete; IoU ties (0, 3) go to the score
    only0 = np.array([[0.9, 0.8, 0.8, 0.95], [0.1, 0.1, 0.1, 0.2]])
    assert match_anchor(box, boxes, only0, 1) == 3
    assert match_anchor(box, boxes, only0[:, [3, 1, 2, 0]], 1) == 0
    assert match_anchor(np.array([50, 50, 60, 61.0]), boxes, scores, None) == 2


def test_letterbox_geometry_round_trips_and_crops_the_padding():
    g = io.Letterbox((60, 100), (64, 96))  # gain 0.96, 57.6 rows padded by 3 above
    assert g.gain == pytest.approx(0.96) and g.pad == (0, 3)
    box = np.array([10.0, 20.0, 50.0, 40.0])
    assert np.allclose(g.to_input(box), [9.6, 22.2, 48.0, 41.4])
    assert np.allclose(g.to_image(g.to_input(box)), box)
    ramp = np.tile(np.arange(96, dtype=np.float32), (64, 1))  # value = input column
    img = g.map_to_image(ramp)
    assert img.shape == (60, 100)
    c = np.arange(3, 97)  # bilinear, half-pixel centres: image column c <- (c + .5) * .96 - .5
    assert np.allclose(img[30, c], (c + 0.5) * 0.96 - 0.5, atol=1e-4)


def test_parse_head_output_layouts():
    head = SimpleNamespace(nc=2, nk=3)
    dec = torch.zeros(1, 9, 5)
    scores, kpts = torch.randn(1, 2, 5), torch.randn(1, 3, 5)
    new = io.parse_head_output((dec, {"boxes": None, "scores": scores, "kpts": kpts}), head)
    assert torch.equal(new.cls_logits, scores[0]) and torch.equal(new.kpt_raw, kpts[0])
    maps = [torch.randn(1, 64 + 2, 2, 2), torch.randn(1, 64 + 2, 1, 1)]  # older: box bins, cls
    old = io.parse_head_output((dec, (maps, kpts)), head)
    assert torch.equal(old.cls_logits[:, :4], maps[0][0, 64:].reshape(2, 4))
    assert torch.equal(old.cls_logits[:, 4], maps[1][0, 64:, 0, 0])
    bare = io.parse_head_output(dec, head)
    assert bare.cls_logits is None and bare.decoded.shape == (9, 5)
    with pytest.raises(ConfigError, match="not supported"):
        io.parse_head_output((torch.zeros(1, 7, 5), {}), head)
    with pytest.raises(ConfigError, match="end-to-end"):
        io.parse_head_output(dec, SimpleNamespace(nc=2, nk=3, end2end=True))


# ---- models -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def starbl():
    """An untrained 4-channel (B, G, R, D) StarBL-YOLO pose model."""
    from pickpoint.models import create

    torch.manual_seed(0)
    model = create("starbl-yolo")
    model.model.names = dict(NAMES)
    return model


@pytest.fixture(scope="module")
def shipped():
    """The shipped StarBL-YOLO (trained on synthetic scenes) and a held-out synthetic frame."""
    from pickpoint.data.synth import SceneGenerator
    from pickpoint.models import PickpointYOLO
    from pickpoint.pipeline.weights import default_weights

    frame = SceneGenerator(seed=1).frame(0).rgbd_frame()
    return PickpointYOLO(str(default_weights())), frame


def test_default_layers_are_the_head_inputs(starbl):
    assert resolve_layers(starbl) == (16, 19, 22) == tuple(starbl.model.model[-1].f)
    assert resolve_layers(starbl, 4) == (4,) and resolve_layers(starbl, [16, 4, 16]) == (16, 4)
    with pytest.raises(ConfigError, match=r"layer 23 is out of range: .* 0\.\.22 .*Pose head"):
        resolve_layers(starbl, 23)
    with pytest.raises(ConfigError, match="out of range"):
        resolve_layers(starbl, -1)


@pytest.mark.parametrize("quadrant", ["top-left", "bottom-right"])
def test_map_peaks_where_the_layer_is_active(starbl, quadrant):
    """P3 activations zero outside one quadrant of the image: the map is zero outside it (up to
    the bilinear spread of one cell) and peaks inside, for an anchor placed there."""
    x = np.random.default_rng(1).integers(0, 256, (64, 64, 4), dtype=np.uint8)
    lo = slice(0, 4) if quadrant == "top-left" else slice(4, 8)  # of the 8 x 8 P3 grid
    anchor = 1 * 8 + 1 if quadrant == "top-left" else 6 * 8 + 6

    def keep_quadrant(module, args, out):
        mask = torch.zeros_like(out)
        mask[..., lo, lo] = 1
        return out * mask

    hook = starbl.model.model[16].register_forward_hook(keep_quadrant)
    try:
        cam = GradCAM(starbl, x, layer=16, imgsz=64, encoded=True)
        cell = (anchor // 8 * 8, anchor % 8 * 8)
        box = np.array([cell[1], cell[0], cell[1] + 8, cell[0] + 8], np.float32)
        e = cam.explain(Detection(box, class_id=0, anchor=anchor))
    finally:
        hook.remove()
    assert e.cam.shape == (64, 64) and e.cam.max() == 1.0 and e.stride == 8
    inside = slice(0, 32) if quadrant == "top-left" else slice(32, 64)
    outside = slice(36, 64) if quadrant == "top-left" else slice(0, 28)
    assert not e.cam[outside, :].any() and not e.cam[:, outside].any()
    px, py = e.peak_xy
    assert inside.start <= px < inside.stop and inside.start <= py < inside.stop
    assert e.cam[inside, inside].sum() / e.cam.sum() > 0.9


def test_target_is_the_detection_class_logit_at_its_anchor(starbl):
    x = np.random.default_rng(2).integers(0, 256, (64, 96, 4), dtype=np.uint8)
    cam = GradCAM(starbl, x, imgsz=96, encoded=True)
    dets = cam.detections(conf=1e-4)
    assert dets and [d.index for d in dets] == list(range(len(dets)))
    e = cam.explain(dets[0])
    assert e.detection.anchor == dets[0].anchor and e.name == NAMES[dets[0].class_id]
    assert _sigmoid(e.score) == pytest.approx(dets[0].conf, rel=1e-4)
    level = np.searchsorted(np.cumsum([12 * 8, 6 * 4, 3 * 2]), dets[0].anchor, side="right")
    assert e.stride == (8, 16, 32)[level]  # anchors of the 96 x 64 input: P3, then P4, P5
    assert len(e.layer_cams) == 3 and 0.0 <= e.cam.min() and e.cam.max() == 1.0
    # the scale of the anchor sees none of the coarser levels: their maps are empty
    coarser = {8: [1, 2], 16: [2], 32: []}[e.stride]
    assert all(not e.layer_cams[i].any() for i in coarser)
    det, cmap = e  # unpacks as (detection, cam)
    assert det is e.detection and cmap is e.cam
    k = cam.explain(dets[0], keypoint=0)
    assert k.target == "keypoint:0" and _sigmoid(k.score) == pytest.approx(
        float(dets[0].keypoints[0, 2]), rel=1e-4
    )
    with pytest.raises(ConfigError, match="keypoint 1 is out of range"):
        cam.explain(dets[0], keypoint=1)


def test_trained_model_matches_predict_and_looks_at_its_box(shipped):
    model, frame = shipped
    from pickpoint.models.checkpoints import trained_imgsz
    from pickpoint.rgbd.encodings import encoding_of_model

    x = encoding_of_model(model).encode(frame.registered(), 300.0, 1000.0)
    size = trained_imgsz(model)  # GradCAM's default size: the checkpoint's training size
    res = model.predict(x, imgsz=size, conf=0.25, verbose=False)[0]  # predict first: fused
    cam = GradCAM(model, frame)
    dets = cam.detections(conf=0.25)
    assert len(dets) == len(res.boxes) >= 2
    assert np.allclose(np.stack([d.xyxy for d in dets]), res.boxes.xyxy.numpy(), atol=1e-3)
    assert np.allclose([d.conf for d in dets], res.boxes.conf.numpy(), atol=1e-5)
    assert [d.class_id for d in dets] == res.boxes.cls.int().tolist()
    best = cam.explain(dets[0])
    d = dets[0]
    area = (d.xyxy[2] - d.xyxy[0]) * (d.xyxy[3] - d.xyxy[1]) / (640 * 480)
    # The map's mass concentrates in the box: over twice the share a uniform map would put
    # there (0.41 vs 0.03 on this frame with the stage-4 weights). Its single brightest pixel
    # need not lie in the box: it lies outside for the best detection of 1 of the first 4
    # held-out frames, so ``peak_in_box`` is reported, not asserted; the peak is a pixel.
    assert best.box_share > 2 * area
    px, py = best.peak_xy
    assert 0 <= px < 640 and 0 <= py < 480
    # a box without its anchor is matched back to the anchor that produced it
    for d in dets:
        assert cam.explain(Detection(d.xyxy, d.class_id)).detection.anchor == d.anchor
    # the 4-channel paths: RGBDFrame, R, G, B, D array, encoded B, G, R, D array
    from pickpoint.rgbd import fuse_rgbd

    same = [
        explain(model, fuse_rgbd(frame), [0])[0].cam,
        explain(model, x, [0], encoded=True)[0].cam,
    ]
    assert all(np.allclose(c, best.cam, atol=1e-5) for c in same)
    by_class = explain(model, frame, "non-pickable")
    assert by_class and all(e.name == "non-pickable" for e in by_class)


def test_three_channel_model_rgb_and_encoded_paths_agree():
    from pickpoint.models import create

    torch.manual_seed(0)
    model = create("yolo-scm", scale="n")
    rgb = np.random.default_rng(3).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    a = explain(model, rgb, [0], conf=1e-4, imgsz=64)[0]
    b = explain(model, rgb[..., ::-1].copy(), [0], conf=1e-4, imgsz=64, encoded=True)[0]
    assert a.detection.anchor == b.detection.anchor and np.array_equal(a.cam, b.cam)
    assert _sigmoid(a.score) == pytest.approx(a.detection.conf, rel=1e-4)
    with pytest.raises(ConfigError, match="keypoint targets need a pose model"):
        explain(model, rgb, [0], conf=1e-4, imgsz=64, keypoint=0)


def test_ctd_model_frame_and_encoded_paths_agree(shipped):
    """The 4-channel L, a, b, N input of YOLOv7-tiny-CTD (seed 002): built from an RGBDFrame
    with a rig, or passed encoded; the overlay colour is the Lab channels back in RGB."""
    from pickpoint.models import create
    from pickpoint.rgbd.encodings import get_encoding

    _, frame = shipped
    assert frame.rig is not None
    torch.manual_seed(0)
    model = create("yolov7-tiny-ctd", scale="n")
    x = get_encoding("ctd").encode(frame.registered(), 300.0, 1000.0)
    a = GradCAM(model, frame, imgsz=64)
    b = GradCAM(model, x, imgsz=64, encoded=True)
    da, db = a.detections(1e-4)[0], b.detections(1e-4)[0]
    assert da.anchor == db.anchor and np.array_equal(a.explain(da).cam, b.explain(db).cam)
    assert a.geometry.input_hw == (64, 64) and a.geometry.pad == (0, 8)  # 640 x 480 -> 64 x 48
    diff = np.abs(b.image_rgb.astype(int) - frame.color.astype(int))
    assert np.median(diff) <= 2  # Lab -> RGB round trip of 8-bit OpenCV Lab
    with pytest.raises(ShapeError, match="pass an RGBDFrame"):
        GradCAM(model, frame.color, imgsz=64)


def test_api_errors(starbl):
    x = np.random.default_rng(4).integers(0, 256, (64, 64, 4), dtype=np.uint8)
    with pytest.raises(NoDetectionsError, match="no detection above conf 1.0"):
        explain(starbl, x, conf=1.0, imgsz=64, encoded=True)
    with pytest.raises(NoDetectionsError, match=r"index 999 is out of range: \d+ detection"):
        explain(starbl, x, 999, conf=1e-4, imgsz=64, encoded=True)
    with pytest.raises(ConfigError, match="unknown class 'ripe'.*'pickable', 'non-pickable'"):
        explain(starbl, x, "ripe", conf=1e-4, imgsz=64, encoded=True)
    with pytest.raises(ConfigError, match="conf must be in"):
        explain(starbl, x, conf=1.5, imgsz=64, encoded=True)
    with pytest.raises(ShapeError, match="no depth"):
        explain(starbl, x[..., :3].copy(), imgsz=64)  # an RGB image for an RGB-D model
    with pytest.raises(ShapeError, match="encoded input has 3 channels"):
        explain(starbl, x[..., :3].copy(), imgsz=64, encoded=True)
    with pytest.raises(ShapeError, match="x0 <= x1"):
        Detection(np.array([5.0, 0, 1, 1]))


def test_explanation_box_share_and_json():
    cam = np.zeros((10, 10), np.float32)
    cam[2, 3], cam[8, 8] = 1.0, 0.5
    det = Detection(np.array([2.6, 1.6, 4.4, 3.4]), 0, 0.9, 5, 0)
    e = Explanation(det, cam, (16,), (cam,), "class", 2.0, 8, "pickable")
    assert e.peak_xy == (3, 2) and e.box_share == pytest.approx(1 / 1.5)
    d = json.loads(json.dumps(e.to_dict()))
    assert d["peak"] == {"x": 3, "y": 2} and d["peak_in_box"] and d["layers"] == [16]
    empty = Explanation(e.detection, np.zeros((10, 10), np.float32), (16,), (), "class", 0, 8, "")
    assert empty.peak_xy is None and empty.box_share is None


# ---- the command ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def frames(tmp_path_factory, shipped):
    """A folder with the synthetic frame as colour + depth files and a blank one (black, a
    flat wall at 0.6 m)."""
    from pickpoint.rgbd import RGBDFrame

    _, frame = shipped
    folder = tmp_path_factory.mktemp("explain_src")
    frame.save(folder / "scene_color.png", folder / "scene_depth.png")
    blank = RGBDFrame(np.zeros_like(frame.color), np.full(frame.depth.shape, 600, np.uint16))
    blank.save(folder / "blank_color.png", folder / "blank_depth.png")
    return folder


def test_cli_writes_overlays_and_json(frames, tmp_path, capsys):
    out = tmp_path / "out"
    # the blank frame's best detection scores 0.28, the scene's three 0.63..0.84
    assert main(["explain", "--source", str(frames), "--out", str(out), "--conf", "0.5"]) == 0
    captured = capsys.readouterr()
    assert "skipped" in captured.err and "blank_color.png" in captured.err
    doc = json.loads((out / "explain.json").read_text())
    recs = doc["detections"]
    assert doc["layers"] == [16, 19, 22] and doc["target"] == "class" and len(recs) >= 2
    assert [r["index"] for r in recs] == list(range(len(recs)))
    for r in recs:
        assert r["frame"] == "scene" and r["image"] == f"scene_det{r['index']}_{r['class']}.png"
        img = cv2.imread(str(out / r["image"]))
        assert img.shape == (480, 640, 3)
        assert 0.0 <= r["box_share"] <= 1.0 and r["conf"] >= 0.5 and len(r["box"]) == 4
    assert "explain.json" in captured.out
    one = tmp_path / "one"
    args = ["explain", "--source", str(frames), "--out", str(one), "--class", "non-pickable"]
    args += ["--index", "1", "--layer", "16", "--keypoint", "0", "--conf", "0.5"]
    assert main(args) == 0
    recs1 = json.loads((one / "explain.json").read_text())["detections"]
    assert [(r["index"], r["class"], r["layers"], r["target"]) for r in recs1] == [
        (1, "non-pickable", [16], "keypoint:0")
    ]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--source", "missing.png"], "missing.png: source not found"),
        (["--class", "ripe"], "unknown class 'ripe'"),
        (["--layer", "99"], "layer 99 is out of range"),
        (["--layer", "P3"], "--layer must be a layer index"),
        (["--conf", "1.0"], "nothing to explain in 2 frame(s)"),
        (["--index", "40"], "none with index 40"),
        (["--model", "missing.pt"], "missing.pt does not exist"),
        (["--model", "yolo-scm", "--keypoint", "0"], "--keypoint needs a pose model"),
    ],
)
def test_cli_errors_are_one_line(frames, tmp_path, capsys, extra, message):
    args = ["explain", "--source", str(frames), "--out", str(tmp_path / "o"), *extra]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert "pickpoint explain: error:" in err


def test_cli_names_the_frame_that_lacks_depth(frames, tmp_path, capsys):
    colour = frames / "scene_color.png"  # without --depth: no depth for the RGB-D model
    assert main(["explain", "--source", str(colour), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{colour}: the model takes RGB-D input" in err and "--depth" in err


def test_cli_help_lists_explain(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "explain" in capsys.readouterr().out
