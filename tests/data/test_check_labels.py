"""``pickpoint check-labels`` on a crafted broken dataset: every defect, with file and line."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.data.check import check_dataset
from pickpoint.data.formats.yolo_pose import write_data_yaml
from pickpoint.errors import ConfigError, FileFormatError

GOOD = "0 0.5 0.5 0.2 0.2 0.5 0.45 2\n1 0.2 0.2 0.1 0.1 0 0 0\n"


def _dataset(root: Path, labels: dict[str, str], images: list[str]) -> Path:
    write_data_yaml(
        root / "data.yaml", ["pickable", "non-pickable"], (1, 3), [0], splits=("train", "val")
    )
    for split in ("train", "val"):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
    img = np.zeros((8, 8, 4), np.uint8)
    for name in images:
        cv2.imwrite(str(root / "images" / name), img)
    for name, text in labels.items():
        (root / "labels" / name).write_text(text)
    return root


BROKEN = {
    "train/cols.txt": GOOD + "0 0.5 0.5 0.2 0.2\n",  # line 3: wrong column count
    "train/range.txt": "0 1.2 0.5 0.2 0.2 0.5 0.5 0\n",  # line 1: cx outside [0, 1]
    "train/kptout.txt": "0 0.5 0.5 0.2 0.2 0.9 0.9 2\n",  # keypoint outside its box
    "train/kptrange.txt": "0 0.5 0.5 0.2 0.2 1.5 0.5 2\n",  # keypoint outside [0, 1]
    "train/cls.txt": "\n2 0.5 0.5 0.2 0.2 0.5 0.5 2\n",  # line 2: class id outside names
    "train/dup.txt": GOOD + "0 0.5 0.5 0.2 0.2 0.5 0.5 2\n",  # line 3 duplicates line 1
    "train/vis.txt": "0 0.5 0.5 0.2 0.2 0.5 0.5 3\n",  # visibility not 0/1/2
    "train/nan.txt": "0 nan 0.5 0.2 0.2 0.5 0.5 2\n",
    "train/orphan.txt": GOOD,  # label without image
    "val/ok.txt": GOOD,
}
IMAGES = [
    f"train/{n}.png"
    for n in ("cols", "range", "kptout", "kptrange", "cls", "dup", "vis", "nan", "lonely")
] + ["val/ok.png"]


def test_every_defect_is_reported_with_file_and_line(tmp_path: Path) -> None:
    root = _dataset(tmp_path, BROKEN, IMAGES)
    found = [str(d) for d in check_dataset(root)]
    expect = [
        ("labels/train/cols.txt:3:", "5 columns, expected 8"),
        ("labels/train/range.txt:1:", "box cx = 1.2 outside [0, 1]"),
        ("labels/train/range.txt:1:", "box edges"),
        ("labels/train/kptout.txt:1:", "keypoint 0 (0.900000, 0.900000) outside its box"),
        ("labels/train/kptrange.txt:1:", "keypoint 0 (1.5, 0.5) outside [0, 1]"),
        ("labels/train/cls.txt:2:", "class id 2 outside names"),
        ("labels/train/dup.txt:3:", "duplicate box: same class and IoU >= 0.98 as line 1"),
        ("labels/train/vis.txt:1:", "visibility 3.0 not in 0/1/2"),
        ("labels/train/nan.txt:1:", "NaN"),
        ("labels/train/orphan.txt:", "label file without an image"),
        ("images/train/lonely.png:", "image without a label file"),
    ]
    for where, what in expect:
        assert any(where in f and what in f for f in found), (where, what, found)
    assert not any("val/ok" in f for f in found)
    assert len(found) == len(expect)


def test_cli_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = _dataset(tmp_path / "bad", BROKEN, IMAGES)
    assert main(["check-labels", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "cols.txt:3:" in out and "lonely.png" in out
    good = _dataset(
        tmp_path / "good", {"train/a.txt": GOOD, "val/b.txt": ""}, ["train/a.png", "val/b.png"]
    )
    assert main(["check-labels", str(good)]) == 0
    assert "no defects" in capsys.readouterr().out


def test_without_data_yaml_needs_kpt_shape(tmp_path: Path) -> None:
    root = _dataset(tmp_path, {"train/a.txt": GOOD}, ["train/a.png"])
    (root / "data.yaml").unlink()
    with pytest.raises(ConfigError, match="kpt_shape and names"):
        check_dataset(root)
    assert check_dataset(root, kpt_shape=(1, 3), names=["a", "b"]) == []
    # the same labels are wrong for kpt_shape [2, 3]
    assert check_dataset(root, kpt_shape=(2, 3), names=["a", "b"])
    assert main(["check-labels", str(root), "--kpt-shape", "1,3", "--names", "a,b"]) == 0
    with pytest.raises(FileFormatError, match="no such dataset"):
        check_dataset(tmp_path / "nope")


@pytest.mark.parametrize("bad", ["abc", "1,x", "0,3", "1,3,5", "1,4", ""])
def test_kpt_shape_argument_gives_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], bad: str
) -> None:
    root = _dataset(tmp_path, {"train/a.txt": GOOD}, ["train/a.png"])
    (root / "data.yaml").unlink()
    rc = main(["check-labels", str(root), "--kpt-shape", bad, "--names", "a,b"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "Traceback" not in err
    assert f"--kpt-shape {bad!r}" in err and "K" in err
    with pytest.raises(ConfigError, match="kpt_shape"):
        check_dataset(root, kpt_shape=(0, 3), names=["a", "b"])
    assert main(["check-labels", str(root), "--kpt-shape", "1,3", "--names", "a,,b"]) == 2


def test_incomplete_dataset_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pickpoint.files import INCOMPLETE_MARKER

    root = _dataset(tmp_path, {"train/a.txt": GOOD}, ["train/a.png"])
    (root / INCOMPLETE_MARKER).write_text("")
    with pytest.raises(FileFormatError, match="incomplete"):
        check_dataset(root)
    with pytest.raises(FileFormatError, match="incomplete"):
        check_dataset(root / "data.yaml")
    assert main(["check-labels", str(root)]) == 2
    assert "incomplete" in capsys.readouterr().err


def test_two_images_with_one_stem_are_a_defect(tmp_path: Path) -> None:
    root = _dataset(tmp_path, {"train/f0.txt": GOOD}, ["train/f0.png", "train/f0.jpg"])
    found = [str(d) for d in check_dataset(root)]
    assert len(found) == 1 and "images/train/f0.png: same stem as f0.jpg" in found[0]
