"""``pickpoint synth``: dataset layout, label/ground-truth agreement, determinism."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from pickpoint.cli import main
from pickpoint.data.check import check_dataset
from pickpoint.data.formats import coco, labelme, yolo_pose
from pickpoint.errors import FileFormatError
from pickpoint.rgbd import Intrinsics, encode_depth, project, read_depth, read_rgbd_png

ARGS = ["--n", "4", "--seed", "0", "--size", "320x240", "--quiet"]


def _hash_tree(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "ds"
    rc = main(["synth", "--out", str(out), *ARGS, "--coco", "--labelme", "--contact-sheet"])
    assert rc == 0
    return out


def test_layout_and_data_yaml(dataset: Path) -> None:
    data = yaml.safe_load((dataset / "data.yaml").read_text())
    assert "path" not in data and data["channels"] == 4  # resolved against the yaml's folder
    assert data["kpt_shape"] == [1, 3] and data["flip_idx"] == [0]
    assert data["names"] == {0: "pickable", 1: "non-pickable"}
    assert {data[s] for s in ("train", "val", "test")} == {
        "images/train",
        "images/val",
        "images/test",
    }
    assert "/tmp" not in (dataset / "data.yaml").read_text()
    pngs = sorted((dataset / "images").rglob("*.png"))
    assert len(pngs) == 4
    for p in ["raw/rig.yaml", "contact_sheet.png", "annotations/train.json", "synth.yaml"]:
        assert (dataset / p).is_file(), p
    assert check_dataset(dataset) == []


def test_labels_agree_with_ground_truth_and_images(dataset: Path) -> None:
    intr = None
    n_pick = 0
    for png in sorted((dataset / "images").rglob("*.png")):
        fid = png.stem
        gt = json.loads((dataset / "raw" / f"{fid}.json").read_text())
        w, h = gt["width"], gt["height"]
        if intr is None:
            rig = yaml.safe_load((dataset / "raw" / "rig.yaml").read_text())
            intr = Intrinsics.from_dict(rig["color"])
        lab = (dataset / "labels" / png.parent.name / f"{fid}.txt").read_text().splitlines()
        labelled = [b for b in gt["bunches"] if b["labelled"]]
        assert len(lab) == len(labelled)
        for line, b in zip(lab, labelled, strict=True):
            vals = [float(v) for v in line.split()]
            assert int(vals[0]) == b["class"]
            if b["class"] == 0:
                # the projected 3D picking point equals its 2D label (corner-origin: +0.5)
                uv = project(np.array([b["pick_point_xyz_m"]]), intr)[0]
                assert vals[7] == 2
                assert abs(vals[5] * w - (uv[0] + 0.5)) < 1e-3
                assert abs(vals[6] * h - (uv[1] + 0.5)) < 1e-3
                n_pick += 1
            else:
                assert vals[5:] == [0, 0, 0]
        # the 4th channel is the encoded raw depth
        rgbd = read_rgbd_png(png)
        depth = read_depth(dataset / "raw" / f"{fid}_depth.png")
        np.testing.assert_array_equal(rgbd[..., 3], encode_depth(depth))
        assert rgbd.shape == (h, w, 4)
    assert n_pick >= 1


def test_coco_and_labelme_match_yolo(dataset: Path) -> None:
    images, names, kpts = coco.load_coco(dataset / "annotations" / "train.json")
    assert names == ["pickable", "non-pickable"] and kpts == ["p1"]
    for im in images:
        txt = dataset / "labels" / "train" / (Path(im.file_name).stem + ".txt")
        assert yolo_pose.format_labels(im) == txt.read_text()
        lm = labelme.load_labelme(
            dataset / "labelme" / "train" / (Path(im.file_name).stem + ".json"), names, kpts
        )
        assert yolo_pose.format_labels(lm) == txt.read_text()


def test_determinism_same_seed_same_bytes(tmp_path: Path, dataset: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["synth", "--out", str(a), *ARGS]) == 0
    assert main(["synth", "--out", str(b), "--n", "6", *ARGS[2:]]) == 0
    assert main(["synth", "--out", str(b), *ARGS]) == 2  # not empty
    assert main(["synth", "--out", str(b), *ARGS, "--overwrite"]) == 0  # stale frames removed
    ha, hb = _hash_tree(a), _hash_tree(b)
    assert ha == hb and len(ha) > 20
    ref = {k: v for k, v in _hash_tree(dataset).items() if k in ha}
    assert ref == ha  # the extras (--coco etc.) do not change the common files
    c = tmp_path / "c"
    assert main(["synth", "--out", str(c), *ARGS[:2], "--seed", "1", *ARGS[4:]]) == 0
    assert _hash_tree(c) != ha


def test_augmented_copies_stay_in_their_source_split(tmp_path: Path) -> None:  # x5 and x7
    out = tmp_path / "aug"
    assert (
        main(
            [
                "synth",
                "--out",
                str(out),
                "--n",
                "3",
                "--size",
                "160x120",
                "--augment",
                "x5",
                "--quiet",
            ]
        )
        == 0
    )
    pngs = sorted((out / "images").rglob("*.png"))
    assert len(pngs) == 15
    split_of = {}
    for p in pngs:
        src = "_".join(p.stem.split("_")[:3])
        split_of.setdefault(src, set()).add(p.parent.name)
    assert all(len(s) == 1 for s in split_of.values()) and len(split_of) == 3
    assert check_dataset(out) == []
    out7 = tmp_path / "aug7"
    assert main(["synth", "--out", str(out7), "--n", "2", "--size", "160x120", "--augment", "x7",
                 "--quiet"]) == 0  # fmt: skip
    assert len(list((out7 / "images").rglob("*.png"))) == 14
    assert check_dataset(out7) == []
    for txt in (out7 / "labels").rglob("*.txt"):
        for line in txt.read_text().splitlines():
            v = line.split()
            assert v[0] == "1" or v[7] == "2"  # pickable <=> visible picking point


def test_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", "--out", str(tmp_path / "x"), "--n", "0", "--quiet"]) == 2
    assert "--n must be >= 1" in capsys.readouterr().err
    assert (
        main(["synth", "--out", str(tmp_path / "x"), "--n", "1", "--split", "8:1", "--quiet"]) == 2
    )
    assert "split ratios" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["synth", "--out", str(tmp_path / "x"), "--size", "640by480"])
    bad = tmp_path / "p.yaml"
    bad.write_text("fruit_radius: 3\n")
    assert (
        main(["synth", "--out", str(tmp_path / "x"), "--n", "1", "--params", str(bad), "--quiet"])
        == 2
    )
    assert "unknown field" in capsys.readouterr().err


def test_ultralytics_accepts_the_dataset(dataset: Path, tmp_path: Path, monkeypatch) -> None:  # noqa: ANN001
    """The hook with Ultralytics: its own dataset check and label verifier read our files."""
    from ultralytics.data.utils import check_det_dataset, verify_image_label

    monkeypatch.chdir(tmp_path)  # paths must not depend on the working directory
    data = check_det_dataset(str(dataset / "data.yaml"))
    assert Path(data["train"]) == (dataset / "images" / "train").resolve()
    assert data["channels"] == 4 and data["kpt_shape"] == [1, 3] and data["nc"] == 2
    n_ok = 0
    for png in sorted((dataset / "images").rglob("*.png")):
        lab = dataset / "labels" / png.parent.name / f"{png.stem}.txt"
        out = verify_image_label((str(png), str(lab), "", True, 2, 1, 3, False))
        assert out[0] is not None, out[-1]  # not corrupt
        lb, kpts = out[1], out[4]
        ours = np.loadtxt(lab, ndmin=2)
        np.testing.assert_allclose(lb, ours[:, :5], atol=1e-6)
        np.testing.assert_allclose(kpts.reshape(len(ours), 3), ours[:, 5:], atol=1e-6)
        n_ok += 1
    assert n_ok == 4


def test_ground_truth_masks_match_instance_png(dataset: Path) -> None:
    import cv2

    from pickpoint.data.synth import rle_decode

    gt_path = sorted((dataset / "raw").glob("*.json"))[0]
    gt = json.loads(gt_path.read_text())
    inst = cv2.imread(str(dataset / "raw" / gt["instances_png"]), cv2.IMREAD_UNCHANGED)
    assert inst.dtype == np.uint16
    checked = 0
    for f in gt["fruits"]:
        if "mask_rle" in f:
            mask = rle_decode(f["mask_rle"])
            np.testing.assert_array_equal(mask, inst == f["instance"])
            assert mask.sum() == f["visible_px"]
            assert gt["instances"]["kind"][f["instance"]] == "fruit"
            checked += 1
    assert checked > 5


def test_scene_beyond_sensor_range_still_writes(tmp_path: Path) -> None:
    p = tmp_path / "far.yaml"
    p.write_text("row_distance_m: [3.0, 3.2]\nworking_distance_m: [0.3, 1.0]\n")
    out = tmp_path / "far"
    assert main(["synth", "--out", str(out), "--n", "1", "--size", "96x72", "--params", str(p),
                 "--quiet"]) == 0  # fmt: skip
    png = next((out / "images").rglob("*.png"))
    assert not read_rgbd_png(png)[..., 3].any()
    assert next((out / "labels").rglob("*.txt")).read_text() == ""  # nothing in working range


# ---- input encodings (--encoding) ---------------------------------------------------------------


def test_default_dataset_records_bgrd(dataset: Path) -> None:
    from pickpoint.rgbd import rgbd_png_marker

    data = yaml.safe_load((dataset / "data.yaml").read_text())
    assert (data["encoding"], data["channels"]) == ("bgrd", 4)
    for png in sorted((dataset / "images").rglob("*.png")):
        assert rgbd_png_marker(png)["encoding"] == "bgrd"


def _raw_frame(out: Path, stem: str):
    """The frame of image ``stem`` rebuilt from raw/ (colour, depth and the rig)."""
    from pickpoint.rgbd import CameraRig, RGBDFrame, read_color

    rig = CameraRig.load(out / "raw" / "rig.yaml")
    color = read_color(out / "raw" / f"{stem}_color.png")
    return RGBDFrame(color, read_depth(out / "raw" / f"{stem}_depth.png"), rig, stem)


@pytest.mark.parametrize("name", ["ctd", "rgb"])
def test_synth_encoding_writes_that_encoding(tmp_path: Path, dataset: Path, name: str) -> None:
    """``synth --encoding ctd`` records ``encoding: ctd`` and writes marked PNGs that
    ``read_encoded_image`` reads back as exactly ``encode(frame)`` of the raw frame."""
    from pickpoint.rgbd.encodings import get_encoding, image_encoding, read_encoded_image

    out = tmp_path / name
    assert main(["synth", "--out", str(out), *ARGS, "--encoding", name]) == 0
    enc = get_encoding(name)
    data = yaml.safe_load((out / "data.yaml").read_text())
    assert (data["encoding"], data["channels"]) == (name, enc.channels)
    pngs = sorted((out / "images").rglob("*.png"))
    assert len(pngs) == 4
    for png in pngs:
        x = read_encoded_image(png, name)
        assert x.shape == (240, 320, enc.channels)
        np.testing.assert_array_equal(x, enc.encode(_raw_frame(out, png.stem), 300.0, 1000.0))
        assert image_encoding(png) == (name if enc.channels == 4 else None)
    # the raw ground truth and the labels do not depend on the encoding
    ref = _hash_tree(dataset)
    same = {k: v for k, v in _hash_tree(out).items() if not k.startswith(("images", "data.yaml"))}
    assert same == {k: ref[k] for k in same} and len(same) > 10
    assert check_dataset(out) == []
    if name == "ctd":
        ctd_png = pngs[0]
        with pytest.raises(FileFormatError, match="marked as encoding 'ctd' but 'bgrd'"):
            read_rgbd_png(ctd_png)


def test_unknown_encoding_is_refused_before_writing(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    from pickpoint.data.writer import write_dataset
    from pickpoint.errors import ConfigError

    with pytest.raises(SystemExit):
        main(["synth", "--out", str(tmp_path / "x"), "--n", "1", "--encoding", "lab"])
    assert "invalid choice: 'lab'" in capsys.readouterr().err
    with pytest.raises(
        ConfigError,
        match="--encoding: unknown input encoding 'lab'; known encodings: rgb, bgrd, ctd",
    ):
        write_dataset(tmp_path / "y", 1, encoding="lab", progress=False)
    assert not (tmp_path / "y").exists()


def test_scene_beyond_sensor_range_in_ctd(tmp_path: Path) -> None:
    from pickpoint.rgbd.encodings import read_encoded_image

    p = tmp_path / "far.yaml"
    p.write_text("row_distance_m: [3.0, 3.2]\nworking_distance_m: [0.3, 1.0]\n")
    out = tmp_path / "far"
    assert main(["synth", "--out", str(out), "--n", "1", "--size", "96x72", "--params", str(p),
                 "--quiet", "--encoding", "ctd"]) == 0  # fmt: skip
    png = next((out / "images").rglob("*.png"))
    x = read_encoded_image(png, "ctd")
    assert not x[..., 3].any() and x[..., 0].any()
