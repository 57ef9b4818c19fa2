import json

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.pipeline import HarvestResult
from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame, fuse_rgbd, write_rgbd_png
from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene


@pytest.fixture(scope="module")
def ckpt(untrained_ckpt):
    return untrained_ckpt


@pytest.fixture
def folder(tmp_path):
    intr = Intrinsics(400.0, 400.0, 159.5, 119.5, 320, 240)
    color, depth, _ = render_toy_scene(ToyScene(), intr)
    d = tmp_path / "frames"
    d.mkdir()
    for stem in ("a", "b"):
        RGBDFrame(color, depth).save(d / f"{stem}_color.png", d / f"{stem}_depth.png")
    (d / "c_color.png").write_bytes(b"corrupt")
    (d / "c_depth.png").write_bytes(b"corrupt")
    CameraRig.from_intrinsics(intr).save(d / "rig.yaml")
    return d


def test_folder_with_a_corrupt_frame(folder, ckpt, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["detect", str(folder), "--model", str(ckpt), "--out", str(out),
                 "--imgsz", "160", "--conf", "0.001"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1
    assert "c_color.png" in err and "1 frame(s) failed" in err
    lines = (out / "results.jsonl").read_text().splitlines()
    assert [json.loads(x)["frame_id"] for x in lines] == ["a", "b"]
    res = HarvestResult.from_json(out / "a.json")
    assert res.image_size == (320, 240) and (out / "overlays" / "b.png").is_file()


def test_four_channel_png_and_single_pair(folder, ckpt, tmp_path):
    frame = RGBDFrame.load(folder / "a_color.png", folder / "a_depth.png")
    png = write_rgbd_png(tmp_path / "x.png", fuse_rgbd(frame))
    assert main(["detect", str(png), "--model", str(ckpt), "--out", str(tmp_path / "o1"),
                 "--imgsz", "160"]) == 0  # fmt: skip
    assert main(["detect", str(folder / "a_color.png"), "--depth", str(folder / "a_depth.png"),
                 "--rig", str(folder / "rig.yaml"), "--model", str(ckpt),
                 "--out", str(tmp_path / "o2"), "--imgsz", "160"]) == 0  # fmt: skip
    assert (tmp_path / "o2" / "a_color.json").is_file()


def test_colour_only_for_rgbd_model_is_a_clear_error(folder, ckpt, tmp_path, capsys):
    code = main(["detect", str(folder / "a_color.png"), "--model", str(ckpt),
                 "--out", str(tmp_path / "o"), "--imgsz", "160"])  # fmt: skip
    assert code == 1  # a failed frame, reported and counted, not an abort
    captured = capsys.readouterr()
    assert f"skipped {folder / 'a_color.png'}: no depth file for this frame" in captured.err
    assert "RGB-D input (4 channels)" in captured.err and "Traceback" not in captured.err
    assert "0 frames, 0 targets, 1 failed" in captured.out


def test_hand_eye_file_errors(tmp_path):
    from pickpoint.errors import CalibrationError, FileFormatError
    from pickpoint.pipeline.commands import load_hand_eye

    (tmp_path / "T.yaml").write_text("T_base_camera: [[1, 0, 0], [0, 1, 0]]\n")
    with pytest.raises(CalibrationError, match="4x4"):
        load_hand_eye(tmp_path / "T.yaml")
    with pytest.raises(FileFormatError, match="not found"):
        load_hand_eye(tmp_path / "missing.yaml")
    (tmp_path / "ok.yaml").write_text(f"T_base_camera: {np.eye(4).tolist()}\n")
    assert np.array_equal(load_hand_eye(tmp_path / "ok.yaml"), np.eye(4))
