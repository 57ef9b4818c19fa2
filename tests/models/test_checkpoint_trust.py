"""A checkpoint never runs code on load, on every path that reads one (docs/trust.md).

Each test plants a payload in a copy of the shipped checkpoint: unpickling it with
``weights_only=False`` runs ``os.system("touch MARKER")``. Every loading path must refuse the
file with a :class:`CheckpointError` naming the file and the offending global, and the marker
must not exist afterwards. With the explicit opt-in the payload does run (so the test would
notice if the payload were inert).
"""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch

import pickpoint.models as pm
from pickpoint.cli import main
from pickpoint.errors import CheckpointError
from pickpoint.models.checkpoints import TRUST_ENV, load_checkpoint_dict, trust_checkpoints
from pickpoint.pipeline.weights import default_weights

ROOT = Path(__file__).resolve().parents[2]


class _Payload:
    """Pickles to a call of ``os.system`` (what a hostile checkpoint would carry)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _plant(path: Path, marker: Path, key: str = "note") -> Path:
    with trust_checkpoints():
        ckpt = load_checkpoint_dict(default_weights())
    ckpt[key] = _Payload(marker)
    torch.save(ckpt, path)
    return path


@pytest.fixture
def tiny_frames(pose_data) -> tuple[Path, Path]:
    """(a folder of 4-channel frames, a data.yaml) from the tiny pose dataset."""
    return pose_data.parent / "images" / "val", pose_data


@pytest.fixture
def rig_for_api():
    from pickpoint.rgbd import CameraRig, Intrinsics

    return CameraRig.from_intrinsics(Intrinsics(500.0, 500.0, 47.5, 47.5, 96, 96))


@pytest.fixture
def evil(tmp_path) -> tuple[Path, Path]:
    marker = tmp_path / "PAYLOAD_RAN"
    return _plant(tmp_path / "evil.pt", marker), marker


def _refused(exc: BaseException | str, path: Path) -> None:
    text = str(exc)
    assert str(path) in text and "posix.system" in text and "--trust-checkpoint" in text, text


def test_python_api_paths_refuse_and_do_not_run_the_payload(evil, rig_for_api):
    path, marker = evil
    from pickpoint.models import PickpointYOLO
    from pickpoint.pipeline import HarvestPerception

    for load in (
        lambda: PickpointYOLO(str(path)),
        lambda: pm.create(str(path)),
        lambda: HarvestPerception(str(path), rig_for_api),
        lambda: load_checkpoint_dict(path),
    ):
        with pytest.raises(CheckpointError) as exc:
            load()
        _refused(exc.value, path)
    assert not marker.exists()


def test_stock_ultralytics_loaders_are_restricted_once_pickpoint_is_imported(evil):
    path, marker = evil
    from ultralytics import YOLO
    from ultralytics.nn.tasks import load_checkpoint, torch_safe_load

    for load in (lambda: YOLO(str(path)), lambda: load_checkpoint(str(path)),
                 lambda: torch_safe_load(str(path))):  # fmt: skip
        with pytest.raises(CheckpointError) as exc:
            load()
        _refused(exc.value, path)
    assert not marker.exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["detect", "{frames}", "--model", "{pt}", "--out", "{out}"],
        ["val", "--model", "{pt}", "--data", "{data}"],
        ["predict", "--model", "{pt}", "--source", "{frames}"],
        ["export", "--model", "{pt}", "--format", "onnx"],
        ["train", "--model", "{pt}", "--data", "{data}", "--epochs", "1"],
    ],
    ids=lambda a: a[0],
)
def test_cli_paths_refuse_with_one_line(evil, argv, tmp_path, capsys, tiny_frames):
    path, marker = evil
    frames, data = tiny_frames
    fill = {"pt": str(path), "frames": str(frames), "out": str(tmp_path / "o"), "data": str(data)}
    assert main([a.format(**fill) for a in argv]) == 2
    err = capsys.readouterr().err
    _refused(err, path)
    assert "Traceback" not in err
    assert not marker.exists()


def test_experiment_resume_refuses_a_planted_last_pt(tmp_path, tiny_frames, capsys):
    _, data = tiny_frames
    out = tmp_path / "exp"
    marker = tmp_path / "PAYLOAD_RAN"
    last = out / "runs" / "starbl_yolo-s0" / "weights" / "last.pt"
    last.parent.mkdir(parents=True)
    _plant(last, marker)
    code = main(["experiment", "compare", "--models", "starbl-yolo", "--data", str(data),
                 "--epochs", "1", "--imgsz", "64", "--out", str(out)])  # fmt: skip
    assert code == 2
    _refused(capsys.readouterr().err, last)
    assert not marker.exists()


def test_model_card_script_refuses(evil):
    path, marker = evil
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "model_card.py"), str(path),
                          "--frames", "1", "--out", os.devnull, "--json", os.devnull],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 2, out.stderr[-2000:]
    _refused(out.stderr, path)
    assert "Traceback" not in out.stderr
    assert not marker.exists()


def test_opt_in_trusts_the_file_and_the_payload_runs(evil, monkeypatch):
    path, marker = evil
    with trust_checkpoints():
        pm.PickpointYOLO(str(path))
    assert marker.exists()
    marker.unlink()
    monkeypatch.setenv(TRUST_ENV, "1")
    load_checkpoint_dict(path)
    assert marker.exists()
    marker.unlink()
    monkeypatch.delenv(TRUST_ENV)
    pm.PickpointYOLO(str(path), trust_checkpoint=True)
    assert marker.exists()


def test_cli_opt_in_flag(evil, tmp_path, tiny_frames):
    path, marker = evil
    _, data = tiny_frames
    # The load succeeds (the payload runs); validation itself may then fail on the tiny data.
    main(["val", "--model", str(path), "--data", str(data), "--trust-checkpoint", "--imgsz", "64"])
    assert marker.exists()


def test_shipped_checkpoint_loads_restricted():
    ckpt = load_checkpoint_dict(default_weights())
    assert ckpt["model"] is None or isinstance(ckpt["model"], torch.nn.Module)
    assert isinstance(ckpt["ema"] or ckpt["model"], torch.nn.Module)


def _garbage(tmp_path: Path) -> dict[str, Path]:
    files = {}
    files["empty"] = tmp_path / "empty.pt"
    files["empty"].write_bytes(b"")
    files["text"] = tmp_path / "text.pt"
    files["text"].write_text("not a checkpoint\n")
    files["random"] = tmp_path / "random.pt"
    files["random"].write_bytes(os.urandom(4096))
    files["zip"] = tmp_path / "zip.pt"
    with zipfile.ZipFile(files["zip"], "w") as z:
        z.writestr("hello.txt", "a zip, but not a torch archive")
    files["truncated"] = tmp_path / "truncated.pt"
    files["truncated"].write_bytes(default_weights().read_bytes()[:50_000])
    files["tensor"] = tmp_path / "tensor.pt"
    torch.save({"weights": torch.zeros(3)}, files["tensor"])
    files["dir"] = tmp_path / "dir.pt"
    files["dir"].mkdir()
    return files


@pytest.mark.parametrize("kind", ["empty", "text", "random", "zip", "truncated", "tensor", "dir"])
def test_garbage_checkpoints_give_one_line_errors(tmp_path, kind, capsys):
    path = _garbage(tmp_path)[kind]
    with pytest.raises(CheckpointError) as exc:
        pm.PickpointYOLO(str(path))
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)
    code = main(["export", "--model", str(path)])
    err = capsys.readouterr().err
    assert code == 2 and str(path) in err and "Traceback" not in err


def test_an_operating_point_is_stored_in_both_networks_and_read_back(tmp_path):
    from pickpoint.models.checkpoints import store_method_options

    src = default_weights("tmppd")  # carries {"min_conf": 0.15}
    out = store_method_options(src, tmp_path / "sub" / "op.pt", "tmppd", {"inset": 0.8})
    ckpt = load_checkpoint_dict(out)  # still loads restricted
    nets = [ckpt[k] for k in ("model", "ema") if ckpt.get(k) is not None]
    assert nets  # a final checkpoint keeps one of the two (Ultralytics strips the other)
    for net in nets:
        assert net.yaml["method"] == "tmppd"
        assert net.yaml["method_options"] == {"min_conf": 0.15, "inset": 0.8}
    with pytest.raises(CheckpointError):
        store_method_options(tmp_path / "missing.pt", tmp_path / "x.pt", "tmppd", {})


def test_trained_imgsz_reads_the_training_arguments():
    from types import SimpleNamespace

    from pickpoint.models.checkpoints import trained_imgsz

    assert trained_imgsz(SimpleNamespace(ckpt={"train_args": {"imgsz": 256}})) == 256
    assert trained_imgsz(SimpleNamespace(ckpt={"train_args": {"imgsz": [192, 256]}})) == 192
    assert trained_imgsz(SimpleNamespace(ckpt={"train_args": {"imgsz": None}})) == 640
    assert trained_imgsz(SimpleNamespace(ckpt=None), default=320) == 320
    assert trained_imgsz(object()) == 640
    assert trained_imgsz(_shipped_model()) == 320  # stage 4 of docs/default-model-command.txt


def _shipped_model():
    """The shipped StarBL-YOLO as Ultralytics loads it (its last stage trained at 320 px)."""
    from pickpoint.models import PickpointYOLO
    from pickpoint.pipeline.weights import default_weights

    return PickpointYOLO(str(default_weights()))
