"""The ONNX Runtime backend (pickpoint.pipeline.backends; docs/models.md "Inference backends"):
its pre-processing equals Ultralytics' predictor tensor, its NMS equals torchvision's, its cache
is keyed on the checkpoint, and on the shipped models it gives the torch backend's targets."""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from pickpoint.errors import ConfigError
from pickpoint.pipeline import HarvestPerception, PerceptionConfig
from pickpoint.pipeline.backends import (
    BACKENDS,
    add_backend_argument,
    onnx_export,
    onnx_ops,
    resolve_backend,
    wrap_model,
)
from pickpoint.pipeline.backends.onnx_runtime import HostArray, NumpyBoxes, NumpyKeypoints

pytest.importorskip("onnxruntime")


# ---- names and refusals ------------------------------------------------------------------------
def test_backend_names_resolve_and_unknown_ones_are_refused_listing_the_choices():
    assert BACKENDS == ("torch", "onnx")
    assert resolve_backend("torch") == "torch" and resolve_backend("onnx") == "onnx"
    assert resolve_backend("auto") == "onnx"  # onnxruntime is installed here
    with pytest.raises(ConfigError, match=r"unknown inference backend 'tensorrt'.*torch, onnx"):
        resolve_backend("tensorrt")
    with pytest.raises(ConfigError, match=r"PerceptionConfig.backend.*'trt'.*auto, torch, onnx"):
        PerceptionConfig(backend="trt")
    with pytest.raises(ConfigError, match=r"PerceptionConfig.backend must be a backend name"):
        PerceptionConfig.from_dict({"backend": 1})
    assert PerceptionConfig.from_dict({"backend": "torch"}).backend == "torch"
    assert PerceptionConfig().backend == "auto"


def test_the_backend_loads_from_a_config_file_and_bad_values_name_the_file(tmp_path):
    (tmp_path / "ok.yaml").write_text("backend: onnx\nconf: 0.3\n")
    assert PerceptionConfig.load(tmp_path / "ok.yaml").backend == "onnx"
    (tmp_path / "bad.yaml").write_text("backend: tensorrt\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: PerceptionConfig\.backend: unknown"):
        PerceptionConfig.load(tmp_path / "bad.yaml")


def test_a_model_that_is_not_an_ultralytics_checkpoint_stays_on_torch_only_under_auto(untrained):
    double = SimpleNamespace(predict=lambda *a, **k: [])
    assert wrap_model(double, "auto") is double
    assert wrap_model(double, "torch") is double
    with pytest.raises(ConfigError, match=r"backend 'onnx' cannot run this model.*no \.export"):
        wrap_model(double, "onnx")
    # built from a YAML: an Ultralytics model, but no checkpoint to key the cache on
    assert wrap_model(untrained, "auto") is untrained
    with pytest.raises(ConfigError, match=r"not loaded from a checkpoint \(no \.ckpt_path\)"):
        wrap_model(untrained, "onnx")
    p = HarvestPerception(untrained, config=PerceptionConfig(imgsz=160))
    assert p.backend == "torch" and p.model is untrained


def test_add_backend_argument_gives_the_choices_and_none_by_default():
    import argparse

    parser = argparse.ArgumentParser()
    add_backend_argument(parser)
    assert parser.parse_args([]).backend is None
    assert parser.parse_args(["--backend", "onnx"]).backend == "onnx"
    with pytest.raises(SystemExit):
        parser.parse_args(["--backend", "trt"])


def test_numpy_results_answer_the_torch_chains_the_methods_use():
    data = np.arange(12, dtype=np.float32).reshape(2, 6).view(HostArray)
    b = NumpyBoxes(data)
    assert len(b) == 2
    assert b.xyxy.cpu().numpy().tolist() == [[0, 1, 2, 3], [6, 7, 8, 9]]
    assert b.conf.cpu().numpy().tolist() == [4, 10] and b.cls.cpu().numpy().tolist() == [5, 11]
    assert type(b.xyxy.cpu().numpy()) is np.ndarray
    k = NumpyKeypoints(np.arange(12, dtype=np.float32).reshape(2, 2, 3).view(HostArray))
    assert k.xy[:, 0].cpu().numpy().tolist() == [[0, 1], [6, 7]]
    assert k.conf[:, 0].cpu().numpy().tolist() == [2, 8] and k.xy.shape == (2, 2, 2)
    assert NumpyKeypoints(np.zeros((1, 2, 2), np.float32).view(HostArray)).conf is None


# ---- pre-processing equals Ultralytics' predictor ------------------------------------------------
@pytest.mark.parametrize("channels", [3, 4])
@pytest.mark.parametrize("imgsz", [320, (256, 384)])
def test_preprocess_equals_ultralytics_predictor_preprocess(untrained, channels, imgsz):
    from ultralytics.models.yolo.pose import PosePredictor
    from ultralytics.utils.checks import check_imgsz

    rng = np.random.default_rng(7)
    pred = PosePredictor(
        overrides={"imgsz": imgsz, "device": "cpu", "verbose": False, "rect": True}
    )
    pred.setup_model(untrained.model)
    pred.imgsz = check_imgsz(imgsz, stride=pred.model.stride, min_dim=2)
    size = onnx_ops.check_imgsz(imgsz, 32)
    assert list(size) == list(pred.imgsz)
    a = rng.integers(0, 256, (480, 640, channels), dtype=np.uint8)
    b = rng.integers(0, 256, (301, 157, channels), dtype=np.uint8)
    for batch in ([a], [b], [a, a.copy()], [a, b]):  # rect, rect, rect batch, mixed: square
        ref = pred.preprocess(list(batch)).numpy()
        ours = onnx_ops.preprocess(batch, size, 32)
        assert ours.dtype == np.float32 and ours.shape == ref.shape
        assert np.array_equal(ours, ref)
    if channels == 3:  # the channel reversal rule: B, G, R in -> R, G, B tensor
        x = onnx_ops.preprocess([a], size, 32)
        h, w = x.shape[2:]
        assert np.array_equal(
            x[0, 0, h // 2, :], onnx_ops.preprocess([a[..., ::-1]], size)[0, 2, h // 2]
        )


# ---- NMS equals torchvision ----------------------------------------------------------------------
@pytest.mark.parametrize("iou", [0.3, 0.5, 0.7, 0.95, 1.0])
def test_nms_equals_torchvision_on_random_boxes(iou):
    import torchvision

    rng = np.random.default_rng(int(iou * 100))
    for n in (0, 1, 5, 300):
        xy = rng.uniform(0, 200, (n, 2)).astype(np.float32)
        wh = rng.uniform(2, 80, (n, 2)).astype(np.float32)
        boxes = np.concatenate([xy, xy + wh], 1)
        scores = rng.permutation(n).astype(np.float32) / max(n, 1)  # distinct: no tie order
        ref = torchvision.ops.nms(torch.from_numpy(boxes), torch.from_numpy(scores), iou).numpy()
        ours = onnx_ops.nms(boxes, scores, iou)
        assert ours.tolist() == ref.tolist()
        if iou == 1.0:
            assert len(ours) == n  # IoU > 1 never: nothing is suppressed (raw_candidates)


def test_non_max_suppression_equals_ultralytics_on_a_raw_pose_output():
    from ultralytics.utils.nms import non_max_suppression

    rng = np.random.default_rng(3)
    a, nc, nk = 500, 2, 3
    raw = np.concatenate(
        [
            rng.uniform(20, 300, (2, 2, a)),
            rng.uniform(5, 60, (2, 2, a)),
            rng.uniform(0, 1, (2, nc, a)) ** 3,
            rng.uniform(0, 320, (2, nk, a)),
        ],
        1,  # fmt: skip
    ).astype(np.float32)
    for conf, iou, max_det in ((0.25, 0.7, 300), (0.001, 1.0, 50), (0.4, 0.45, 300)):
        ref = non_max_suppression(torch.from_numpy(raw.copy()), conf, iou, max_det=max_det, nc=nc)
        ours = onnx_ops.non_max_suppression(raw, conf, iou, max_det=max_det, nc=nc)
        for r, o in zip(ref, ours, strict=True):
            assert o.shape == tuple(r.shape) and len(o) > 0
            np.testing.assert_allclose(o, r.numpy(), rtol=0, atol=1e-4)


# ---- the export cache ----------------------------------------------------------------------------
@pytest.fixture(scope="session")
def ckpt_copy(tmp_path_factory):
    """A copy of the shipped CTD checkpoint (the quickest shipped model to export)."""
    from pickpoint.pipeline import default_weights

    folder = tmp_path_factory.mktemp("onnx-cache")
    path = folder / "ctd.pt"
    path.write_bytes(default_weights("ctd").read_bytes())
    return path


def test_the_cache_key_follows_checkpoint_bytes_and_settings(tmp_path):
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    a.write_bytes(b"weights one")
    b.write_bytes(b"weights two")
    s = dict(onnx_export.SETTINGS, imgsz=320)
    key = onnx_export.cache_key(a, s)
    assert len(key) == 64 and key == onnx_export.cache_key(a, dict(s))
    assert onnx_export.cache_key(b, s) != key
    assert onnx_export.cache_key(a, {**s, "opset": 17}) != key
    assert onnx_export.cache_key(a, {**s, "imgsz": 640}) != key
    target, where = onnx_export.cached_onnx(a, s)
    assert target == tmp_path / f"a.{key[:12]}.onnx" and where[0] == target


def test_the_export_is_cached_beside_the_checkpoint_and_reused(ckpt_copy):
    from pickpoint.models import PickpointYOLO

    model = PickpointYOLO(str(ckpt_copy))
    first = wrap_model(model, "onnx")
    path = first.onnx_path
    assert path.parent == ckpt_copy.parent and path.name.startswith("ctd.")
    assert path.suffix == ".onnx" and len(path.name.split(".")[1]) == 12
    assert not [p for p in ckpt_copy.parent.iterdir() if p.name.startswith(".")]  # no temp left
    assert getattr(model.model, "pt_path", None) == str(ckpt_copy)  # restored after the export
    mtime = path.stat().st_mtime_ns
    calls = []
    model.export = lambda **kw: calls.append(kw)  # a second construction must not export
    second = wrap_model(model, "onnx")
    assert second.onnx_path == path and path.stat().st_mtime_ns == mtime and calls == []


def test_an_unwritable_checkpoint_folder_falls_back_to_the_cache_dir(
    ckpt_copy, tmp_path, monkeypatch
):
    from pickpoint.models import PickpointYOLO

    ro = tmp_path / "ro"
    ro.mkdir()
    ckpt = ro / "ctd.pt"
    ckpt.write_bytes(ckpt_copy.read_bytes() + b"\0")  # other bytes: other key, fresh export
    cache = tmp_path / "cache"
    monkeypatch.setenv("PICKPOINT_CACHE", str(cache))
    real = onnx_export._is_writable
    # the suite runs as root, where chmod does not stop writes: say the folder is read-only
    monkeypatch.setattr(onnx_export, "_is_writable", lambda f: f != ro and real(f))
    assert onnx_export.cache_dir() == cache / "onnx"
    onnx = wrap_model(PickpointYOLO(str(ckpt)), "onnx")
    assert onnx.onnx_path.parent == cache / "onnx"
    assert [p.name for p in ro.iterdir()] == ["ctd.pt"]


# ---- parity with the torch backend on the shipped models ----------------------------------------
def _frames(method: str, n: int):
    from pickpoint.data.synth import SceneGenerator, SynthParams

    if method == "tmppd":
        from pickpoint.data.synth.tomato_scene import TOMATO_PARAMS, generate_tomato_scene

        gen = SceneGenerator(SynthParams().replace(**TOMATO_PARAMS), 2026, generate_tomato_scene)
    else:
        gen = SceneGenerator(seed=2027)
    return [gen.frame(i).rgbd_frame() for i in range(n)]


def _config(method: str) -> PerceptionConfig:
    if method == "tmppd":
        from pickpoint.pipeline.methods.tmppd import WORKING_DISTANCE_MM

        near, far = WORKING_DISTANCE_MM
        return PerceptionConfig(method="tmppd", near_mm=near, far_mm=far)
    return PerceptionConfig(method=method)


@pytest.fixture(scope="session")
def backend_pairs():
    """method -> (torch pipeline, onnx pipeline) on the shipped weights; exports are cached."""
    cache: dict[str, tuple[HarvestPerception, HarvestPerception]] = {}

    def get(method: str):
        if method not in cache:
            cfg = _config(method)
            cache[method] = (
                HarvestPerception("default", config=cfg, backend="torch"),
                HarvestPerception("default", config=cfg),  # auto: onnx here
            )
        return cache[method]

    return get


@pytest.mark.parametrize(("method", "n"), [("starbl", 3), ("ctd", 2), ("tmppd", 2)])
def test_onnx_pipeline_gives_the_torch_pipeline_targets(backend_pairs, method, n):
    torch_p, onnx_p = backend_pairs(method)
    assert (torch_p.backend, onnx_p.backend) == ("torch", "onnx")
    assert onnx_p.imgsz == torch_p.imgsz and onnx_p.method.name == method
    total = 0
    for frame in _frames(method, n):
        a, b = torch_p(frame), onnx_p(frame)
        assert len(a) == len(b)
        total += len(a)
        assert a.class_id.tolist() == b.class_id.tolist()
        np.testing.assert_allclose(b.xyxy, a.xyxy, atol=1.0)
        np.testing.assert_allclose(b.confidence, a.confidence, atol=1e-3)
        np.testing.assert_array_equal(np.isnan(a.points_xy), np.isnan(b.points_xy))
        np.testing.assert_allclose(b.points_xy, a.points_xy, atol=1.0)
        np.testing.assert_allclose(b.points_xyz_camera, a.points_xyz_camera, atol=1e-3)
        assert a.order.tolist() == b.order.tolist()
    assert total >= n  # the frames have targets to compare


def test_the_onnx_per_frame_path_runs_no_torch(backend_pairs, monkeypatch):
    """Every torch call on the per-frame path would go through torch.from_numpy/as_tensor or a
    module forward; with those broken the onnx pipeline still runs."""
    _, onnx_p = backend_pairs("starbl")
    frame = _frames("starbl", 1)[0]

    def boom(*a, **k):
        raise AssertionError("torch touched on the onnx per-frame path")

    for name in ("from_numpy", "as_tensor", "tensor"):
        monkeypatch.setattr(torch, name, boom)
    monkeypatch.setattr(torch.nn.Module, "__call__", boom)
    assert len(onnx_p(frame)) > 0


def test_ultralytics_still_names_its_onnx_output_after_pt_path(ckpt_copy):
    """The one reach into Ultralytics beyond export (onnx_export's docstring)."""
    files = list(Path(ckpt_copy.parent).glob("ctd.*.onnx"))
    assert files, "the cache test above exported into the checkpoint's folder"
    assert os.path.getsize(files[0]) > 1_000_000


def test_detect_passes_backend_to_the_config():
    """``pickpoint detect --backend torch`` reaches ``PerceptionConfig.backend``; omitted, the
    config's (``auto``) stays."""
    import argparse

    from pickpoint.pipeline.commands import detect_config, register

    top = argparse.ArgumentParser()
    register(top.add_subparsers())
    args = top.parse_args(["detect", "frames", "--out", "o", "--backend", "torch"])
    assert detect_config(args).backend == "torch"
    assert detect_config(top.parse_args(["detect", "frames", "--out", "o"])).backend == "auto"
    with pytest.raises(SystemExit):
        top.parse_args(["detect", "frames", "--out", "o", "--backend", "tensorrt"])
