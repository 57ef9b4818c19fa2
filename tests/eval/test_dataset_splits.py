"""Reading a labelled split (pickpoint.eval.dataset.load_split): one folder or a list of folders."""

from __future__ import annotations

import numpy as np
import pytest

from pickpoint.errors import FileFormatError
from pickpoint.eval.dataset import load_split

NAMES = "names:\n  0: pickable\n  1: non-pickable\n"
POSE = "kpt_shape: [1, 3]\n"


def _image(path, w=40, h=30):
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.zeros((h, w, 3), np.uint8))


def _label(path, line):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(line + "\n")


@pytest.fixture
def two_sets(tmp_path):
    # set a: a_0, a_1; set b: b_0 - one bunch each, box centred at x = 0.25 / 0.5 / 0.75
    for name, x in (("a/images/train/a_0.png", 0.25), ("a/images/train/a_1.png", 0.5),
                    ("b/images/val/b_0.png", 0.75)):  # fmt: skip
        _image(tmp_path / name)
        label = tmp_path / name.replace("images", "labels").replace(".png", ".txt")
        _label(label, f"0 {x} 0.5 0.2 0.2 {x} 0.4 2")
    return tmp_path


def test_a_list_of_folders_reads_every_image_in_file_name_order(two_sets):
    y = two_sets / "data.yaml"
    y.write_text(f"train: [b/images/val, a/images/train]\nval: a/images/train\n{POSE}{NAMES}")
    split = load_split(y, "train")
    assert [p.name for p in split.images] == ["a_0.png", "a_1.png", "b_0.png"]
    # boxes in pixels of the 40 x 30 images: centre x 0.25 / 0.5 / 0.75 of 40 px
    centres = [float(g.boxes[0, [0, 2]].mean()) for g in split.ground_truth]
    np.testing.assert_allclose(centres, [10, 20, 30])
    np.testing.assert_allclose(split.ground_truth[2].keypoints[0, 0], [30, 12])
    assert [p.name for p in load_split(y, "val").images] == ["a_0.png", "a_1.png"]


@pytest.mark.parametrize(
    ("train", "message"),
    [
        ("[a/images/train, a/images/nothing]", "a/images/nothing: image folder of split 'train'"),
        ("[]", r"split 'train' must be a folder or a list of folders, got \[\]"),
        ("[a/images/train, 3]", "must be a folder or a list of folders"),
    ],
)
def test_bad_folder_lists_are_refused(two_sets, train, message):
    y = two_sets / "data.yaml"
    y.write_text(f"train: {train}\n{POSE}{NAMES}")
    with pytest.raises(FileFormatError, match=message):
        load_split(y, "train")


def test_one_name_in_two_folders_is_refused(two_sets):
    _image(two_sets / "c/images/a_0.png")
    y = two_sets / "data.yaml"
    y.write_text(f"train: [a/images/train, c/images]\n{POSE}{NAMES}")
    with pytest.raises(FileFormatError, match="two images named a_0.png"):
        load_split(y, "train")
