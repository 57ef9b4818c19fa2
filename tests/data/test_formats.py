"""Converters: YOLO-pose, COCO keypoints, LabelMe (seed 001 §2.2), Pascal VOC."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pickpoint.data.formats import ImageAnn, ObjectAnn, coco, labelme, voc, yolo_pose
from pickpoint.data.formats.common import label_to_pixel, pixel_to_label
from pickpoint.errors import ConfigError, FileFormatError, ShapeError

NAMES = ["pickable", "non-pickable"]
KPTS = ["p1"]


def _sample() -> ImageAnn:
    return ImageAnn(
        "a.png",
        640,
        480,
        [
            ObjectAnn(0, (100.0, 50.0, 220.0, 300.0), np.array([[150.5, 60.25, 2.0]])),
            ObjectAnn(1, (300.0, 200.0, 360.0, 420.0), np.array([[0.0, 0.0, 0.0]])),
            ObjectAnn(1, (400.0, 10.0, 480.0, 100.0), np.array([[410.0, 20.0, 1.0]])),
        ],
    )


def _same(a: ImageAnn, b: ImageAnn, atol: float = 1e-3) -> None:
    assert (a.width, a.height) == (b.width, b.height)
    assert len(a.objects) == len(b.objects)
    for oa, ob in zip(a.objects, b.objects, strict=True):
        assert oa.cls == ob.cls
        np.testing.assert_allclose(oa.box, ob.box, atol=atol)
        np.testing.assert_allclose(oa.keypoints, ob.keypoints, atol=atol)


YOLO_TEXT = """0 0.250000 0.364583 0.187500 0.520833 0.235156 0.125521 2
1 0.515625 0.645833 0.093750 0.458333 0 0 0
1 0.687500 0.114583 0.125000 0.187500 0.640625 0.041667 1
"""


def test_yolo_hand_written_sample_and_round_trip(tmp_path) -> None:
    assert yolo_pose.format_labels(_sample()) == YOLO_TEXT
    p = tmp_path / "a.txt"
    p.write_text(YOLO_TEXT)
    back = yolo_pose.read_labels(p, 640, 480, (1, 3))
    _same(back, _sample(), atol=1e-3)
    assert yolo_pose.format_labels(back) == YOLO_TEXT


def test_yolo_errors_name_file_and_line(tmp_path) -> None:
    p = tmp_path / "bad.txt"
    p.write_text("0 0.5 0.5 0.1 0.1 0.5 0.5 2\n0 0.5 0.5 0.1\n")
    with pytest.raises(FileFormatError, match=r"bad.txt:2: expected 8 columns"):
        yolo_pose.read_labels(p, 100, 100, (1, 3))
    p.write_text("0 0.5 x 0.1 0.1 0.5 0.5 2\n")
    with pytest.raises(FileFormatError, match=r"bad.txt:1: non-numeric"):
        yolo_pose.read_labels(p, 100, 100, (1, 3))
    with pytest.raises(FileFormatError, match="cannot read"):
        yolo_pose.read_labels(tmp_path / "missing.txt", 100, 100, (1, 3))


def test_data_yaml_round_trip_and_errors(tmp_path) -> None:
    p = yolo_pose.write_data_yaml(tmp_path / "data.yaml", NAMES, (1, 3), [0])
    d = yolo_pose.read_data_yaml(p)
    assert d["names"] == NAMES and d["kpt_shape"] == (1, 3) and d["channels"] == 4
    assert "path" not in d and d["train"] == "images/train" and d["flip_idx"] == [0]
    with pytest.raises(ConfigError, match="flip_idx"):
        yolo_pose.write_data_yaml(tmp_path / "x.yaml", NAMES, (2, 3), [0, 0])
    (tmp_path / "bad.yaml").write_text("names: []\n")
    with pytest.raises(FileFormatError, match="bad.yaml: field 'names'"):
        yolo_pose.read_data_yaml(tmp_path / "bad.yaml")
    (tmp_path / "bad2.yaml").write_text("names: [a]\nkpt_shape: [1, 5]\n")
    with pytest.raises(FileFormatError, match="kpt_shape"):
        yolo_pose.read_data_yaml(tmp_path / "bad2.yaml")


COCO_DOC = {
    "images": [{"id": 7, "file_name": "a.png", "width": 640, "height": 480}],
    "categories": [
        {"id": 1, "name": "pickable", "keypoints": ["p1"], "skeleton": []},
        {"id": 2, "name": "non-pickable", "keypoints": ["p1"], "skeleton": []},
    ],
    "annotations": [
        {
            "id": 1,
            "image_id": 7,
            "category_id": 1,
            "bbox": [100, 50, 120, 250],
            "keypoints": [150.5, 60.25, 2],
            "num_keypoints": 1,
            "iscrowd": 0,
            "area": 30000,
        },
        {
            "id": 2,
            "image_id": 7,
            "category_id": 2,
            "bbox": [300, 200, 60, 220],
            "keypoints": [0, 0, 0],
            "num_keypoints": 0,
            "iscrowd": 0,
            "area": 13200,
        },
        {
            "id": 3,
            "image_id": 7,
            "category_id": 2,
            "bbox": [400, 10, 80, 90],
            "keypoints": [410, 20, 1],
            "num_keypoints": 1,
            "iscrowd": 0,
            "area": 7200,
        },
    ],
}


def test_coco_both_directions_lossless() -> None:
    images, names, kpts = coco.from_coco(COCO_DOC)
    assert names == NAMES and kpts == KPTS
    _same(images[0], _sample(), atol=0)
    doc = coco.to_coco(images, names, kpts)
    again, _, _ = coco.from_coco(doc)
    _same(again[0], _sample(), atol=0)
    a = doc["annotations"][0]
    assert a["bbox"] == [100.0, 50.0, 120.0, 250.0] and a["num_keypoints"] == 1
    assert a["category_id"] == 1 and doc["annotations"][1]["keypoints"] == [0.0, 0.0, 0]


def test_coco_errors() -> None:
    bad = json.loads(json.dumps(COCO_DOC))
    bad["annotations"][1]["category_id"] = 9
    with pytest.raises(FileFormatError, match=r"annotations\[1\].*category_id 9"):
        coco.from_coco(bad, "x.json")
    bad = json.loads(json.dumps(COCO_DOC))
    bad["annotations"][0]["keypoints"] = [1, 2]
    with pytest.raises(FileFormatError, match="expected 3 keypoint values"):
        coco.from_coco(bad)
    with pytest.raises(FileFormatError, match="'images' missing"):
        coco.from_coco({"annotations": [], "categories": []})


LABELME_DOC = {
    "version": "4.5.10",
    "flags": {},
    "imagePath": "a.png",
    "imageData": None,
    "imageHeight": 480,
    "imageWidth": 640,
    "shapes": [
        {
            "label": "pickable",
            "points": [[220, 300], [100, 50]],
            "group_id": None,
            "shape_type": "rectangle",
            "flags": {},
        },
        {
            "label": "non-pickable",
            "points": [[300, 200], [360, 420]],
            "group_id": 4,
            "shape_type": "rectangle",
            "flags": {},
        },
        {
            "label": "non-pickable",
            "points": [[400, 10], [480, 100]],
            "group_id": 5,
            "shape_type": "rectangle",
            "flags": {},
        },
        # no group id: goes to the rectangle that contains it
        {
            "label": "p1",
            "points": [[150.5, 60.25]],
            "group_id": None,
            "shape_type": "point",
            "flags": {},
        },
        # seed 001 §2.2: occluded keypoints are labelled "pi_NO" -> v = 1
        {
            "label": "p1_NO",
            "points": [[410, 20]],
            "group_id": 5,
            "shape_type": "point",
            "flags": {},
        },
    ],
}


def test_labelme_hand_written_sample_and_round_trip() -> None:
    ann = labelme.from_labelme(LABELME_DOC, NAMES, KPTS)
    _same(ann, _sample(), atol=0)
    doc = labelme.to_labelme(ann, NAMES, KPTS)
    labels = [s["label"] for s in doc["shapes"]]
    assert labels == ["pickable", "p1", "non-pickable", "non-pickable", "p1_NO"]
    _same(labelme.from_labelme(doc, NAMES, KPTS), _sample(), atol=0)


def test_labelme_errors() -> None:
    bad = json.loads(json.dumps(LABELME_DOC))
    bad["shapes"][0]["label"] = "tomato"
    with pytest.raises(FileFormatError, match=r"f.json: shapes\[0\]: rectangle label 'tomato'"):
        labelme.from_labelme(bad, NAMES, KPTS, "f.json")
    bad = json.loads(json.dumps(LABELME_DOC))
    bad["shapes"][3]["label"] = "p7"
    with pytest.raises(FileFormatError, match=r"shapes\[3\]: point label 'p7'"):
        labelme.from_labelme(bad, NAMES, KPTS)
    bad = json.loads(json.dumps(LABELME_DOC))
    bad["shapes"][3]["points"] = [[630, 470]]
    with pytest.raises(FileFormatError, match="lies in no rectangle"):
        labelme.from_labelme(bad, NAMES, KPTS)
    bad = json.loads(json.dumps(LABELME_DOC))
    bad["shapes"][0]["shape_type"] = "polygon"
    with pytest.raises(FileFormatError, match="shape_type 'polygon'"):
        labelme.from_labelme(bad, NAMES, KPTS)


VOC_XML = """<annotation>
  <filename>a.png</filename>
  <size><width>640</width><height>480</height><depth>3</depth></size>
  <object><name>pickable</name><bndbox><xmin>101</xmin><ymin>51</ymin><xmax>220</xmax><ymax>300</ymax></bndbox></object>
  <object><name>non-pickable</name><bndbox><xmin>301</xmin><ymin>201</ymin><xmax>360</xmax><ymax>420</ymax></bndbox></object>
</annotation>
"""


def test_voc_hand_written_sample_and_round_trip() -> None:
    ann = voc.from_voc_xml(VOC_XML, NAMES, num_keypoints=1)
    assert [o.box for o in ann.objects] == [(100, 50, 220, 300), (300, 200, 360, 420)]
    assert all((o.keypoints == 0).all() for o in ann.objects)  # detection only
    again = voc.from_voc_xml(voc.to_voc_xml(ann, NAMES), NAMES)
    _same(again, ann, atol=0)
    # into YOLO-pose: keypoints written as unlabelled
    assert yolo_pose.format_labels(ann).splitlines()[0].endswith(" 0 0 0")


def test_voc_errors() -> None:
    with pytest.raises(FileFormatError, match=r"v.xml: object\[0\]: <name> 'apple'"):
        voc.from_voc_xml(VOC_XML.replace(">pickable<", ">apple<"), NAMES, where="v.xml")
    with pytest.raises(FileFormatError, match="not valid XML"):
        voc.from_voc_xml("<annotation>", NAMES)
    with pytest.raises(FileFormatError, match="width"):
        voc.from_voc_xml("<annotation><size/></annotation>", NAMES)


def test_object_ann_shape_checks_and_pixel_convention() -> None:
    with pytest.raises(ShapeError, match="keypoints"):
        ObjectAnn(0, (0, 0, 1, 1), np.zeros((1, 2)))
    with pytest.raises(ShapeError, match="box"):
        ObjectAnn(0, (0, 0, 1), np.zeros((1, 3)))
    assert pixel_to_label(0.0) == 0.5 and label_to_pixel(0.5) == 0.0


@settings(max_examples=60, deadline=None)
@given(
    w=st.integers(16, 4096),
    h=st.integers(16, 4096),
    boxes=st.lists(
        st.tuples(st.floats(0, 0.98), st.floats(0, 0.98), st.floats(0.01, 1), st.floats(0.01, 1),
                  st.floats(0, 1), st.floats(0, 1), st.sampled_from([0, 1, 2]), st.integers(0, 1)),
        max_size=6,
    ),
)  # fmt: skip
def test_yolo_coco_labelme_round_trips_property(w: int, h: int, boxes: list) -> None:
    objs = []
    for x0, y0, fw, fh, kx, ky, v, cls in boxes:
        bx0, by0 = x0 * w, y0 * h
        bx1, by1 = bx0 + fw * (w - bx0), by0 + fh * (h - by0)
        kp = [[bx0 + kx * (bx1 - bx0), by0 + ky * (by1 - by0), float(v)]] if v else [[0, 0, 0]]
        objs.append(ObjectAnn(cls, (bx0, by0, bx1, by1), np.array(kp, dtype=float)))
    ann = ImageAnn("x.png", w, h, objs)
    text = yolo_pose.format_labels(ann)
    back = [yolo_pose.parse_line(line, w, h, (1, 3)) for line in text.splitlines()]
    tol = 1e-6 * max(w, h) + 1e-9
    for a, b in zip(objs, back, strict=True):
        assert a.cls == b.cls
        np.testing.assert_allclose(a.box, b.box, atol=tol)
        np.testing.assert_allclose(a.keypoints, b.keypoints, atol=tol)
    images, _, _ = coco.from_coco(coco.to_coco([ann], NAMES, KPTS))
    _same(images[0], ann, atol=1e-9)
    _same(labelme.from_labelme(labelme.to_labelme(ann, NAMES, KPTS), NAMES, KPTS), ann, atol=1e-9)
