"""``pickpoint convert``: round trips, collisions, safe output, clip report, check-labels."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.data import convert as convert_mod
from pickpoint.data.check import check_dataset
from pickpoint.data.convert import convert
from pickpoint.data.formats import ImageAnn, ObjectAnn, labelme, yolo_pose
from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.files import INCOMPLETE_MARKER

NAMES = ["pickable", "non-pickable"]
KPTS = ["p1", "p2"]
W, H = 64, 48


def _anns() -> list[ImageAnn]:
    kp = np.array
    return [
        ImageAnn(
            "a.png",
            W,
            H,
            [
                ObjectAnn(0, (10.25, 5.5, 30.125, 40.0), kp([[12.5, 6.0, 2], [0, 0, 0]])),
                ObjectAnn(1, (40.0, 10.0, 64.0, 48.0), kp([[41.0, 11.0, 1], [63.5, 47.0, 2]])),
            ],
        ),
        ImageAnn("b.png", W, H, []),
        ImageAnn("c.png", W, H, [ObjectAnn(1, (0.0, 0.0, 8.0, 8.0), kp([[4, 4, 2], [1, 1, 2]]))]),
    ]


def _image(path: Path, w: int = W, h: int = H) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((h, w, 3), 90, np.uint8))


def _yolo(root: Path, anns: list[ImageAnn] | None = None) -> Path:
    anns = _anns() if anns is None else anns
    yolo_pose.write_data_yaml(root / "data.yaml", NAMES, (2, 3), [1, 0], 3, splits=("train", "val"))
    for i, a in enumerate(anns):
        split = "val" if i == 1 else "train"
        _image(root / "images" / split / a.file_name)
        yolo_pose.write_labels(root / "labels" / split / (Path(a.file_name).stem + ".txt"), a)
    return root


def _labels(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root / "labels")): p.read_text() for p in (root / "labels").rglob("*.txt")
    }


def test_yolo_coco_yolo_round_trip_gives_identical_labels(tmp_path: Path) -> None:
    src = _yolo(tmp_path / "src")
    rep = convert(src, tmp_path / "coco", "yolo", "coco", kpt_names=KPTS)
    assert rep.images == 3 and rep.objects == 3 and rep.per_split == {"train": 2, "val": 1}
    doc = json.loads((tmp_path / "coco/annotations/train.json").read_text())
    assert doc["categories"][0]["keypoints"] == KPTS
    assert {i["file_name"] for i in doc["images"]} == {"a.png", "c.png"}
    back = tmp_path / "back"
    for split in ("train", "val"):
        rep = convert(
            tmp_path / f"coco/annotations/{split}.json",
            back / split,
            "coco",
            "yolo",
            images=tmp_path / f"coco/images/{split}",
            flip_idx=[1, 0],
        )
        assert rep.defects == []
        assert yolo_pose.read_data_yaml(back / split / "data.yaml")["kpt_names"] == KPTS
    orig = _labels(src)
    for rel, text in orig.items():
        split, name = rel.split("/")
        assert (back / split / "labels/train" / name).read_text() == text


def test_yolo_labelme_yolo_round_trip_gives_identical_labels(tmp_path: Path) -> None:
    src = _yolo(tmp_path / "src")
    convert(src, tmp_path / "lm", "yolo", "labelme", kpt_names=KPTS)
    doc = json.loads((tmp_path / "lm/train/a.json").read_text())
    assert doc["imagePath"] == "a.png" and (tmp_path / "lm/train/a.png").is_file()
    rep = convert(
        tmp_path / "lm/train", tmp_path / "back", "labelme", "yolo", names=NAMES, kpt_names=KPTS
    )
    assert rep.defects == [] and rep.images == 2
    for name in ("a.txt", "c.txt"):
        assert (tmp_path / "back/labels/train" / name).read_text() == (
            src / "labels/train" / name
        ).read_text()


def test_voc_boxes_round_trip_and_losses_are_reported(tmp_path: Path) -> None:
    anns = _anns()
    anns[0].objects[0].box = (10.0, 5.0, 30.0, 40.0)  # integer boxes round-trip exactly
    src = _yolo(tmp_path / "src", anns)
    rep = convert(src, tmp_path / "voc", "yolo", "voc", kpt_names=KPTS)
    assert "5 labelled keypoint(s) not written (VOC has no keypoints)" in rep.notes
    assert not any("rounded" in n for n in rep.notes)
    rep = convert(
        tmp_path / "voc/train", tmp_path / "back", "voc", "yolo", names=NAMES, kpt_names=KPTS
    )
    for name in ("a.txt", "c.txt"):
        a = yolo_pose.read_labels(src / "labels/train" / name, W, H, (2, 3))
        b = yolo_pose.read_labels(tmp_path / "back/labels/train" / name, W, H, (2, 3))
        assert [o.box for o in a.objects] == [o.box for o in b.objects]
        assert [o.cls for o in a.objects] == [o.cls for o in b.objects]
        assert all((o.keypoints == 0).all() for o in b.objects)
    anns[0].objects[0].box = (10.25, 5.0, 30.0, 40.0)
    rep = convert(_yolo(tmp_path / "src2", anns), tmp_path / "voc2", "yolo", "voc")
    assert any(n.startswith("1 box(es) with fractional edges rounded") for n in rep.notes)


def _labelme_folder(root: Path, docs: dict[str, dict], images: dict[str, tuple[int, int]]) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for name, doc in docs.items():
        (root / name).write_text(json.dumps(doc))
    for name, (w, h) in images.items():
        _image(root / name, w, h)
    return root


def _lm_doc(image: str, shapes: list | None = None) -> dict:
    ann = ImageAnn(image, W, H, _anns()[0].objects)
    doc = labelme.to_labelme(ann, NAMES, KPTS)
    if shapes is not None:
        doc["shapes"] = shapes
    return doc


def test_cli_labelme_to_yolo_copies_images_and_checks(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    src = _labelme_folder(
        tmp_path / "lm", {"a.json": _lm_doc("a.png")}, {"a.png": (W, H), "x.png": (W, H)}
    )
    out = tmp_path / "out"
    args = [
        "convert",
        str(src),
        "--from",
        "labelme",
        "--to",
        "yolo",
        "--out",
        str(out),
        "--names",
        "pickable,non-pickable",
        "--kpt-names",
        "p1,p2",
    ]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "wrote 1 images, 2 objects" in text and "no defects" in text
    assert "1 image(s) in" in text and "first: x.png" in text  # unlabelled image: said, not hidden
    img = out / "images/train/a.png"
    assert img.is_file() and not img.is_symlink() and not (out / INCOMPLETE_MARKER).exists()
    data = yolo_pose.read_data_yaml(out / "data.yaml")
    assert data["channels"] == 3 and data["kpt_shape"] == (2, 3) and data["kpt_names"] == KPTS
    assert main(args) == 2  # --out not empty
    assert "is not empty" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0


def test_clip_is_opt_in_and_counted(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    shapes = [
        {
            "label": "pickable",
            "points": [[-3, 2], [20, 20]],
            "group_id": 0,
            "shape_type": "rectangle",
        },
        {"label": "p1", "points": [[-2, 10]], "group_id": 0, "shape_type": "point"},
        {
            "label": "pickable",
            "points": [[70, 2], [90, 20]],
            "group_id": 1,
            "shape_type": "rectangle",
        },
    ]
    src = _labelme_folder(tmp_path / "lm", {"f.json": _lm_doc("f.png", shapes)}, {"f.png": (W, H)})
    args = [
        "convert",
        str(src),
        "--from",
        "labelme",
        "--to",
        "yolo",
        "--out",
        str(tmp_path / "o"),
        "--names",
        "pickable,non-pickable",
        "--kpt-names",
        "p1",
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "f.json: shapes[0]: box x0=-3.0 outside image width 64" in err
    assert not (tmp_path / "o").exists()  # refused before anything was written
    assert main([*args, "--clip"]) == 0
    out = capsys.readouterr().out
    assert "--clip: clipped 1 box(es) and 1 keypoint(s) to the image, dropped 1 object(s)" in out
    assert (tmp_path / "o/labels/train/f.txt").read_text().splitlines() == [
        "0 0.156250 0.229167 0.312500 0.375000 0 0.208333 2"
    ]


def test_same_stem_collisions_name_both_files(tmp_path: Path) -> None:
    docs = {"one.json": _lm_doc("f0.png"), "two.json": _lm_doc("f0.jpg")}
    src = _labelme_folder(tmp_path / "lm", docs, {"f0.png": (W, H), "f0.jpg": (W, H)})
    with pytest.raises(FileFormatError, match=r"one.json \(f0.png\) and .*two.json \(f0.jpg\)"):
        convert(src, tmp_path / "o", "labelme", "yolo", NAMES, KPTS)
    docs = {"one.json": _lm_doc("f0.png"), "two.json": _lm_doc("../x/f0.png")}
    src = _labelme_folder(tmp_path / "lm2", docs, {"f0.png": (W, H)})
    with pytest.raises(FileFormatError, match=r"one.json \(f0.png\) and .*two.json \(f0.png\)"):
        convert(src, tmp_path / "o", "labelme", "yolo", NAMES, KPTS)
    assert not (tmp_path / "o").exists()


def test_image_problems_are_refused(tmp_path: Path) -> None:
    src = _labelme_folder(tmp_path / "lm", {"a.json": _lm_doc("a.png")}, {})
    with pytest.raises(FileFormatError, match=r"a.json: image 'a.png' not found in .*--images"):
        convert(src, tmp_path / "o", "labelme", "yolo", NAMES, KPTS)
    _image(src / "a.png", 32, 48)
    with pytest.raises(FileFormatError, match=r"a.json: image size 64x48 in the labels differs"):
        convert(src, tmp_path / "o", "labelme", "yolo", NAMES, KPTS)
    (src / "a.png").write_bytes(b"not a png")
    with pytest.raises(FileFormatError, match=r"a.png: not a readable image"):
        convert(src, tmp_path / "o", "labelme", "yolo", NAMES, KPTS)


def test_argument_refusals(tmp_path: Path) -> None:
    src = _yolo(tmp_path / "src")
    (tmp_path / "file").write_text("x")
    cases = [
        (dict(src_format="yolo", dst_format="yolo"), "exactly one of --from/--to must be yolo"),
        (dict(dst_format="coco", names=["x", "y"]), r"--names x,y differ from \['pickable'"),
        (dict(dst_format="coco", kpt_names=["p1"]), "has 1 names, kpt_shape has 2"),
        (dict(dst_format="coco", images=src), "--images is not used"),
        (dict(dst_format="coco", flip_idx=[0, 1]), "--flip-idx only applies"),
        (dict(dst_format="coco", out=tmp_path / "file"), "exists and is not a folder"),
        (dict(dst_format="coco", out=tmp_path), "contains the source"),
        (dict(dst_format="coco", split="8:1"), "split ratios"),
    ]
    for kw, message in cases:
        kw = {"src": src, "out": tmp_path / "o", "src_format": "yolo", **kw}
        with pytest.raises(ConfigError, match=message):
            convert(**kw)
    lm = _labelme_folder(tmp_path / "lm", {"a.json": _lm_doc("a.png")}, {"a.png": (W, H)})
    with pytest.raises(ConfigError, match="--from labelme: --names is required"):
        convert(lm, tmp_path / "o", "labelme", "yolo", kpt_names=KPTS)
    with pytest.raises(FileFormatError, match="--channels 4 but the image does not have 4"):
        convert(lm, tmp_path / "o", "labelme", "yolo", NAMES, KPTS, channels=4)


def test_split_redistributes_and_check_labels_defects_give_exit_1(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    docs = {f"i{i}.json": _lm_doc(f"i{i}.png") for i in range(10)}
    src = _labelme_folder(tmp_path / "lm", docs, {f"i{i}.png": (W, H) for i in range(10)})
    rep = convert(src, tmp_path / "o", "labelme", "yolo", NAMES, KPTS, split="8:1:1", seed=3)
    assert rep.per_split == {"train": 8, "val": 1, "test": 1} and rep.defects == []
    # a keypoint inside the image but outside its box: valid geometry, but check-labels objects
    bad = _lm_doc("k.png")
    bad["shapes"][1]["points"] = [[60.0, 2.0]]  # p1 of the first object, outside its box
    src = _labelme_folder(tmp_path / "lm2", {"k.json": bad}, {"k.png": (W, H)})
    args = [
        "convert",
        str(src),
        "--from",
        "labelme",
        "--to",
        "yolo",
        "--out",
        str(tmp_path / "o2"),
        "--names",
        "pickable,non-pickable",
        "--kpt-names",
        "p1,p2",
    ]
    assert main(args) == 1
    cap = capsys.readouterr()
    assert "k.txt:1: keypoint 0" in cap.out and "outside its box" in cap.out
    assert "check-labels: 1 defect(s)" in cap.err


def test_interrupted_output_keeps_the_marker_and_is_refused(tmp_path: Path, monkeypatch) -> None:  # noqa: ANN001
    src = _yolo(tmp_path / "src")
    lm = tmp_path / "lm"
    convert(src, lm, "yolo", "labelme", kpt_names=KPTS)

    def boom(*a, **k):  # noqa: ANN002, ANN003, ANN202
        raise KeyboardInterrupt

    monkeypatch.setattr(convert_mod.yolo_pose, "write_data_yaml", boom)
    with pytest.raises(KeyboardInterrupt, match="left incomplete"):
        convert(lm / "train", tmp_path / "o", "labelme", "yolo", NAMES, KPTS)
    monkeypatch.undo()
    assert (tmp_path / "o" / INCOMPLETE_MARKER).exists()
    yolo_pose.write_data_yaml(tmp_path / "o/data.yaml", NAMES, (2, 3))
    with pytest.raises(FileFormatError, match="is incomplete"):
        check_dataset(tmp_path / "o")
    with pytest.raises(FileFormatError, match="is incomplete"):
        convert(tmp_path / "o", tmp_path / "o3", "yolo", "coco")
    assert main(["check-labels", str(tmp_path / "o")]) == 2
    with pytest.raises(ConfigError, match="holds an interrupted run; .* --overwrite"):
        convert(lm / "train", tmp_path / "o", "labelme", "yolo", NAMES, KPTS)
    # --overwrite replaces the interrupted output and removes the marker
    convert(lm / "train", tmp_path / "o", "labelme", "yolo", NAMES, KPTS, overwrite=True)
    assert not (tmp_path / "o" / INCOMPLETE_MARKER).exists() and check_dataset(tmp_path / "o") == []


def test_coco_without_keypoints_needs_kpt_names(tmp_path: Path) -> None:
    _image(tmp_path / "imgs/a.png")
    doc = {
        "images": [{"id": 1, "file_name": "a.png", "width": W, "height": H}],
        "categories": [{"id": 3, "name": "bunch"}],
        "annotations": [{"id": 1, "image_id": 1, "category_id": 3, "bbox": [1, 2, 10, 10]}],
    }
    (tmp_path / "c.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="--kpt-names is required"):
        convert(tmp_path / "c.json", tmp_path / "o", "coco", "yolo", images=tmp_path / "imgs")
    rep = convert(
        tmp_path / "c.json",
        tmp_path / "o",
        "coco",
        "yolo",
        kpt_names=["p1"],
        images=tmp_path / "imgs",
    )
    assert rep.defects == [] and any("1 unlabelled keypoint(s) added" in n for n in rep.notes)
    assert (tmp_path / "o/labels/train/a.txt").read_text().endswith(" 0 0 0\n")
