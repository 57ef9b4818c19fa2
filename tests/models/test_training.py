"""1-epoch training of every packaged architecture on tiny synthetic sets, checkpoint round trip
in a fresh process (also under Ultralytics' restricted loading), ONNX export vs PyTorch.

Slow-marked: they train (a few seconds each at 64 px on 2 CPU cores) but still run in `make test`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from ultralytics import YOLO

import pickpoint.models as pm
from pickpoint.cli import main
from pickpoint.models.losses import L1KeypointLoss, PickpointPoseLoss
from pickpoint.models.trainer import ColourHSV

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]

#: (packaged name, build options, dataset fixture). RGB paper models are trained as RGB-D with
#: channels=4 (same network, 4-channel stem); one RGB variant trains on the 3-channel set.
RUNS = [
    ("starbl-yolo", {}, "pose_data"),
    ("yolov8n-pose-rgbd", {}, "pose_data"),
    ("yolov8n-pose-s-rgbd", {}, "pose_data"),
    ("yolov8n-pose-c-rgbd", {}, "pose_data"),
    ("yolov8n-pose-sc-rgb", {}, "pose_data_rgb"),
    ("yolo-tmppd", {"scale": "n", "channels": 4}, "pose_data"),
    ("yolov7-tiny-ctd", {"scale": "n"}, "detect_data"),
    ("yolo-scm", {"scale": "n", "channels": 4}, "detect_data"),
]


@pytest.fixture(scope="module")
def trained(request, tmp_path_factory, tiny_train) -> dict[str, dict]:
    """Train every run once; returns {name: {"best": path, "data": path, "channels": int}}."""
    project = tmp_path_factory.mktemp("runs")
    out: dict[str, dict] = {}
    for name, build, data_fixture in RUNS:
        data = request.getfixturevalue(data_fixture)
        if name == "starbl-yolo":  # through the CLI, like a user would
            argv = ["train", "--model", name, "--data", str(data), "--project", str(project),
                    "--name", name, "--epochs", "1", "--imgsz", "64", "--batch", "2",
                    "--workers", "0", "--device", "cpu"]  # fmt: skip
            argv += [f"--set={k}={v}" for k, v in tiny_train.items() if k not in
                     ("epochs", "imgsz", "batch", "workers", "device")]  # fmt: skip
            assert main(argv) == 0
            best = project / name / "weights" / "best.pt"
            out[name] = {"best": best, "data": data, "channels": 4, "trainer": None}
            continue
        model = pm.create(name, **build)
        model.train(data=str(data), project=str(project), name=name, **tiny_train)
        ch = model.trainer.data["channels"]
        out[name] = {"best": Path(model.trainer.best), "data": data, "channels": ch,
                     "trainer": model.trainer}  # fmt: skip
    return out


@pytest.mark.parametrize("name", [r[0] for r in RUNS])
def test_one_epoch_training_writes_a_loadable_checkpoint(trained, name):
    run = trained[name]
    assert run["best"].is_file()
    model = YOLO(str(run["best"]))  # stock Ultralytics loader
    assert model.model.yaml["channels"] == run["channels"]
    x = torch.rand(1, run["channels"], 64, 64)
    with torch.no_grad():
        y = model.model.float().eval()(x)[0]
    assert torch.isfinite(y).all()
    trainer = run["trainer"]
    if trainer is not None and run["channels"] == 4:  # RGB-D colour jitter is installed
        kinds = [type(t) for t in trainer.train_loader.dataset.transforms.transforms]
        assert ColourHSV in kinds


def test_starbl_trains_with_the_l1_keypoint_loss(trained):
    ckpt = YOLO(str(trained["starbl-yolo"]["best"]))
    assert ckpt.model.yaml["kpt_loss"] == "l1"
    trainer = trained["yolov8n-pose-rgbd"]["trainer"]
    assert not isinstance(trainer.model.criterion.keypoint_loss, L1KeypointLoss)  # OKS baseline
    net = ckpt.model.float()
    net.args = trainer.args
    crit = net.init_criterion()
    assert isinstance(crit, PickpointPoseLoss) and isinstance(crit.keypoint_loss, L1KeypointLoss)


_CHILD = r"""
import json, sys, torch
torch.set_num_threads(1)
import pickpoint.models  # registers plug-ins and safe globals
from ultralytics import YOLO
ref = torch.load(sys.argv[1], weights_only=True)
ok = {}
for name, item in ref.items():
    m = YOLO(item["best"]).model.float().eval()
    with torch.no_grad():
        y = m(item["x"])[0]
    ok[name] = bool(torch.equal(y, item["y"]))
print(json.dumps(ok))
"""


def _reference(trained, tmp_path) -> Path:
    torch.set_num_threads(1)
    ref = {}
    gen = torch.Generator().manual_seed(0)
    for name, run in trained.items():
        x = torch.rand(1, run["channels"], 64, 64, generator=gen)
        with torch.no_grad():
            y = YOLO(str(run["best"])).model.float().eval()(x)[0]
        ref[name] = {"best": str(run["best"]), "x": x, "y": y}
    path = tmp_path / "ref.pt"
    torch.save(ref, path)
    return path


@pytest.mark.parametrize("trust", [False, True], ids=["restricted-load", "trusted-load"])
def test_checkpoints_reload_in_a_fresh_process_with_identical_outputs(trained, tmp_path, trust):
    """Restricted loading is pickpoint's default; the opt-in trusted load gives the same."""
    ref = _reference(trained, tmp_path)
    env = {
        **os.environ,
        "PICKPOINT_TRUST_CHECKPOINTS": "1" if trust else "0",
        "PYTHONPATH": str(ROOT / "src"),
    }
    out = subprocess.run([sys.executable, "-c", _CHILD, str(ref)], capture_output=True, text=True,
                         env=env, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    ok = json.loads(out.stdout.strip().splitlines()[-1])
    assert ok == {name: True for name in trained}


def test_restricted_load_refuses_pickpoint_checkpoints_without_pickpoint(trained):
    code = (
        "from ultralytics import YOLO; import sys\n"
        "try:\n    YOLO(sys.argv[1])\nexcept TypeError as e:\n    print('refused', e)\n"
    )
    env = {**os.environ, "ULTRALYTICS_SAFE_LOAD": "1"}
    out = subprocess.run([sys.executable, "-c", code, str(trained["starbl-yolo"]["best"])],
                         capture_output=True, text=True, env=env, timeout=300)  # fmt: skip
    assert "refused" in out.stdout, (out.stdout, out.stderr[-2000:])


onnxruntime = pytest.importorskip("onnxruntime", reason="pip install pickpoint[export]")


@pytest.mark.parametrize("name", [r[0] for r in RUNS])
def test_onnx_export_matches_pytorch(trained, name):
    run = trained[name]
    if name == "starbl-yolo":  # through the CLI
        assert (
            main(["export", "--model", str(run["best"]), "--format", "onnx", "--imgsz", "64"]) == 0
        )
        onnx_path = run["best"].with_suffix(".onnx")
    else:
        onnx_path = Path(YOLO(str(run["best"])).export(format="onnx", imgsz=64))
    assert onnx_path.is_file()
    x = np.random.default_rng(1).random((1, run["channels"], 64, 64), dtype=np.float32)
    sess = onnxruntime.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {sess.get_inputs()[0].name: x})[0]
    with torch.no_grad():
        want = YOLO(str(run["best"])).model.float().eval()(torch.from_numpy(x))[0].numpy()
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= 1e-4 * np.abs(want).max()


def test_cli_val_and_predict_on_a_trained_checkpoint(trained, tmp_path, capsys):
    run = trained["starbl-yolo"]
    common = ["--imgsz", "64", "--device", "cpu", "--project", str(tmp_path)]
    argv = ["val", "--model", str(run["best"]), "--data", str(run["data"]), "--batch", "2"]
    argv += ["--name", "v", "--set", "workers=0", "--set", "plots=False", *common]
    assert main(argv) == 0
    assert "metrics/mAP50(P)" in capsys.readouterr().out
    source = run["data"].parent / "images" / "val"
    assert main(["predict", "--model", str(run["best"]), "--source", str(source), "--name", "p",
                 *common]) == 0  # fmt: skip
    assert "detections" in capsys.readouterr().out


def test_rgb_model_on_rgbd_data_is_refused(pose_data, tmp_path, tiny_train):
    from pickpoint.errors import ShapeError

    with pytest.raises(ShapeError, match="takes 3-channel input but the data declares channels: 4"):
        model = pm.create("yolov8n-pose-rgb")
        model.train(data=str(pose_data), project=str(tmp_path), **tiny_train)
