"""Label readers refuse bad input with file + field (no traceback, nothing silently accepted);
``clip=True`` clips and counts exactly; file names cannot escape the image folder."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.data.formats import ImageAnn, ObjectAnn, coco, labelme, voc, yolo_pose
from pickpoint.data.formats.common import ClipCounts, safe_file_name
from pickpoint.data.synth import SynthParams
from pickpoint.errors import ConfigError, FileFormatError

NAMES = ["pickable", "non-pickable"]
KPTS = ["p1"]


def _lm(shapes: list, w: object = 640, h: object = 480) -> dict:
    return {"imageWidth": w, "imageHeight": h, "imagePath": "a.png", "shapes": shapes}


def _rect(pts: object, label: object = "pickable", gid: object = None) -> dict:
    return {"label": label, "points": pts, "group_id": gid, "shape_type": "rectangle"}


def _pt(x: float, y: float, label: str = "p1", gid: object = None) -> dict:
    return {"label": label, "points": [[x, y]], "group_id": gid, "shape_type": "point"}


LABELME_BAD = [
    (
        _lm([_rect([[0, 0], [712.0, 10]])]),
        r"a.json: shapes\[0\]: box x1=712.0 outside image width 640",
    ),
    (
        _lm([_rect([[float("nan"), 0], [1, 1]])]),
        r"a.json: shapes\[0\]: points\[0\] x=nan is not finite",
    ),
    (_lm([_rect([[0, 0], [1, float("inf")]])]), r"shapes\[0\]: points\[1\] y=inf is not finite"),
    (_lm([], w=0), r"a.json: imageWidth must be a positive integer"),
    (_lm([], h=-480), r"a.json: imageHeight must be a positive integer"),
    (_lm([], w="640"), r"a.json: imageWidth must be a positive integer"),
    (_lm([], w=640.5), r"imageWidth must be a positive integer"),
    (_lm(["x"]), r"a.json: shapes\[0\]: expected an object"),
    (_lm([_rect([["a", "b"], [1, 2]])]), r"shapes\[0\]: points\[0\] x must be a number, got 'a'"),
    (_lm([_rect([[0, 0], [1, 1]], label=["x"])]), r"shapes\[0\]: label must be a string"),
    (
        _lm([_rect([[0, 0], [9, 9]], gid=[1])]),
        r"shapes\[0\]: group_id must be an integer or null, got \[1\]",
    ),
    (_lm([_rect([[0, 0], [9, 9]], gid=True)]), r"group_id must be an integer or null"),
    (_lm([_rect(5)]), r"shapes\[0\]: points must be a list"),
    (_lm([_rect([[0, 0, 0], [1, 1]])]), r"shapes\[0\]: points\[0\] must be \[x, y\]"),
    (_lm([_rect([[5, 5], [5, 9]])]), r"shapes\[0\]: box has non-positive size"),
    (_lm(5), r"a.json: field 'shapes' missing or not a list"),
    (
        _lm([_rect([[0, 0], [9, 9]]), _pt(700.0, 5)]),
        r"shapes\[1\]: point x=700.0 outside image width 640",
    ),
    (
        _lm([_rect([[0, 0], [9, 9]], gid=1), _pt(5, 5, gid=2)]),
        r"shapes\[1\]: point group_id 2 matches no rectangle",
    ),
    (
        _lm([_rect([[0, 0], [9, 9]], gid=1), _rect([[0, 0], [8, 8]], gid=1)]),
        r"shapes\[1\]: group_id 1 already used by the rectangle shapes\[0\]",
    ),
    ({**_lm([]), "imagePath": 7}, r"a.json: imagePath must be a string"),
    ({**_lm([]), "imagePath": ".."}, r"imagePath '..' does not name a file"),
    ([1, 2], r"a.json: expected a LabelMe JSON object, got list"),
]


@pytest.mark.parametrize(("doc", "message"), LABELME_BAD)
def test_labelme_refusals_name_file_shape_and_field(doc: object, message: str) -> None:
    with pytest.raises(FileFormatError, match=message):
        labelme.from_labelme(doc, NAMES, KPTS, "a.json")


def _coco(**over: object) -> dict:
    doc = {
        "images": [{"id": 1, "file_name": "a.png", "width": 640, "height": 480}],
        "categories": [{"id": 1, "name": "pickable", "keypoints": ["p1"]}],
        "annotations": [
            {
                "id": 1,
                "image_id": 1,
                "category_id": 1,
                "bbox": [10, 10, 20, 20],
                "keypoints": [15, 15, 2],
            }
        ],
    }
    for path, value in over.items():
        section, i, key = path.split("__")
        if value is KeyError:
            del doc[section][int(i)][key]
        else:
            doc[section][int(i)][key] = value
    return doc


COCO_BAD = [
    (
        _coco(annotations__0__bbox=[float("nan"), 0, 1, 1]),
        r"c.json: annotations\[0\]: bbox\[0\]=nan is not finite",
    ),
    (
        _coco(annotations__0__bbox=[600, 10, 4000, 20]),
        r"c.json: annotations\[0\]: box x1=4600.0 outside image width 640",
    ),
    (_coco(annotations__0__bbox=[10, 10, -5, 20]), r"annotations\[0\]: box has non-positive size"),
    (
        _coco(annotations__0__bbox=["a", "b", "c", "d"]),
        r"annotations\[0\]: bbox\[0\] must be a number, got 'a'",
    ),
    (_coco(annotations__0__bbox=[1, 2, 3]), r"annotations\[0\]: bbox must be \[x, y, w, h\]"),
    (
        _coco(annotations__0__keypoints=["x", "y", "z"]),
        r"annotations\[0\]: keypoints\[0\] must be a number",
    ),
    (
        _coco(annotations__0__keypoints=[15, 15, 3]),
        r"annotations\[0\]: keypoint 0 visibility 3.0 not in 0/1/2",
    ),
    (
        _coco(annotations__0__keypoints=[15, 500, 2]),
        r"annotations\[0\]: keypoint 0 y=500.0 outside image height 480",
    ),
    (_coco(annotations__0__keypoints="abc"), r"annotations\[0\]: keypoints must be a list"),
    (
        _coco(annotations__0__image_id=KeyError),
        r"annotations\[0\]: image_id must be an integer, got None",
    ),
    (_coco(annotations__0__image_id=9), r"annotations\[0\]: image_id 9 not in images"),
    (_coco(annotations__0__category_id="1"), r"annotations\[0\]: category_id must be an integer"),
    (_coco(images__0__id=KeyError), r"c.json: images\[0\]: id must be an integer, got None"),
    (_coco(images__0__id=[1]), r"images\[0\]: id must be an integer, got \[1\]"),
    (_coco(images__0__width=0), r"images\[0\]: width must be a positive integer"),
    (_coco(images__0__height=-3), r"images\[0\]: height must be a positive integer"),
    (_coco(images__0__file_name=None), r"images\[0\]: file_name must be a string"),
    (
        _coco(categories__0__id=KeyError),
        r"c.json: categories\[0\]: id must be an integer, got None",
    ),
    (_coco(categories__0__name=KeyError), r"categories\[0\]: name must be a non-empty string"),
    (_coco(categories__0__keypoints=5), r"categories\[0\]: keypoints must be a list of names"),
]


@pytest.mark.parametrize(("doc", "message"), COCO_BAD)
def test_coco_refusals_name_file_entry_and_field(doc: dict, message: str) -> None:
    with pytest.raises(FileFormatError, match=message):
        coco.from_coco(doc, "c.json")


def test_coco_structure_refusals() -> None:
    doc = _coco()
    doc["annotations"] = [5]
    with pytest.raises(FileFormatError, match=r"annotations\[0\]: expected an object, got 5"):
        coco.from_coco(doc, "c.json")
    doc = _coco()
    doc["images"].append(dict(doc["images"][0]))
    with pytest.raises(FileFormatError, match=r"images\[1\]: id 1 used twice"):
        coco.from_coco(doc, "c.json")
    doc = _coco()
    doc["categories"].append({"id": 2, "name": "non-pickable", "keypoints": ["a", "b"]})
    with pytest.raises(FileFormatError, match=r"categories\[1\]: keypoints \['a', 'b'\] differ"):
        coco.from_coco(doc, "c.json")
    with pytest.raises(FileFormatError, match="c.json: expected a JSON object"):
        coco.from_coco([], "c.json")


def _voc(
    body: str, w: object = 640, h: object = 480, fn: str = "a.png", root: str = "annotation"
) -> str:
    return (
        f"<{root}><filename>{fn}</filename><size><width>{w}</width><height>{h}</height>"
        f"</size>{body}</{root}>"
    )


def _obj(a: object, b: object, c: object, d: object, name: str = "pickable") -> str:
    return (
        f"<object><name>{name}</name><bndbox><xmin>{a}</xmin><ymin>{b}</ymin>"
        f"<xmax>{c}</xmax><ymax>{d}</ymax></bndbox></object>"
    )


VOC_BAD = [
    (_voc(_obj(1, 1, "nan", 5)), r"v.xml: object\[0\]: <xmax>=nan is not finite"),
    (_voc(_obj(1, 1, 9999, 5)), r"v.xml: object\[0\]: box x1=9999.0 outside image width 640"),
    (_voc(_obj(1, 1, "abc", 5)), r"v.xml: object\[0\]: <xmax> must be a number, got 'abc'"),
    (_voc(_obj(9, 1, 5, 5)), r"object\[0\]: box has non-positive size"),
    (_voc("<object><name>pickable</name></object>"), r"object\[0\]: <bndbox> missing"),
    (_voc("", w=0), r"v.xml: <size><width> must be a positive integer"),
    (_voc("", h="abc"), r"v.xml: <size><height> must be a positive integer"),
    (_voc("", root="foo"), r"v.xml: root element must be <annotation>, got <foo>"),
    ("garbage", r"v.xml: not valid XML"),
    ("", r"v.xml: not valid XML"),
]


@pytest.mark.parametrize(("text", "message"), VOC_BAD)
def test_voc_refusals_name_file_object_and_field(text: str, message: str) -> None:
    with pytest.raises(FileFormatError, match=message):
        voc.from_voc_xml(text, NAMES, 1, "v.xml")


YOLO_BAD = [
    ("0 7.6 0.5 0.1 0.1 0.5 0.5 2", r"l.txt:1: box x0=75.5 outside image width 10"),
    ("1.5 0.5 0.5 0.1 0.1 0.5 0.5 2", r"l.txt:1: class id '1.5' is not a non-negative integer"),
    ("-1 0.5 0.5 0.1 0.1 0.5 0.5 2", r"class id '-1' is not a non-negative integer"),
    ("0 0.5 0.5 0 0.1 0.5 0.5 2", r"l.txt:1: box has non-positive size"),
    ("0 0.5 0.5 0.1 0.1 0.5 0.5 7", r"l.txt:1: keypoint 0 visibility 7.0 not in 0/1/2"),
    ("0 0.5 0.5 0.1 0.1 1.5 0.5 2", r"l.txt:1: keypoint 0 x=15.0 outside image width 10"),
    ("0 0.5 0.5 0.1 0.1 0.5 inf 2", r"l.txt:1: NaN or infinite value"),
]


@pytest.mark.parametrize(("line", "message"), YOLO_BAD)
def test_yolo_line_refusals(line: str, message: str) -> None:
    with pytest.raises(FileFormatError, match=message):
        yolo_pose.parse_line(line, 10, 10, (1, 3), "l.txt:1")


def test_yolo_kpt_shape_image_size_and_class_range() -> None:
    for bad in [(1,), (0, 3), (1, 3, 5), (1, 4), ("1", "3"), None]:
        with pytest.raises(ConfigError, match="expected \\[K, D\\]"):
            yolo_pose.parse_line("0 0.5 0.5 0.1 0.1 0.5 0.5 2", 10, 10, bad)
    with pytest.raises(FileFormatError, match="width must be a positive integer"):
        yolo_pose.parse_line("0 0.5 0.5 0.1 0.1 0.5 0.5 2", 0, 10, (1, 3), "l.txt:1")
    with pytest.raises(FileFormatError, match=r"l.txt:1: class id 2 outside names \(0..1\)"):
        yolo_pose.parse_line("2 0.5 0.5 0.1 0.1 0.5 0.5 2", 10, 10, (1, 3), "l.txt:1", n_classes=2)
    # round-off of 6-decimal labels at the image edge (< 1e-6 of the size) is accepted unchanged
    obj = yolo_pose.parse_line("0 0.9500004 0.5 0.1000004 0.1 0 0 0", 640, 480, (1, 3))
    assert obj is not None and obj.box[2] == pytest.approx(640.000384)
    with pytest.raises(FileFormatError, match="box x1=640.00128 outside image width 640"):
        yolo_pose.parse_line("0 0.950001 0.5 0.100002 0.1 0 0 0", 640, 480, (1, 3))


def test_yolo_writer_refuses_nan_and_out_of_image(tmp_path: Path) -> None:
    nan = ImageAnn("a.png", 10, 10, [ObjectAnn(0, (float("nan"), 0, 1, 1), np.zeros((1, 3)))])
    target = tmp_path / "a.txt"
    with pytest.raises(FileFormatError, match=r"a.txt: objects\[0\]: box x0=nan is not finite"):
        yolo_pose.write_labels(target, nan)
    out = ImageAnn("a.png", 10, 10, [ObjectAnn(0, (0, 0, 76, 1), np.zeros((1, 3)))])
    with pytest.raises(FileFormatError, match=r"objects\[0\]: box x1=76.0 outside image width 10"):
        yolo_pose.write_labels(target, out)
    assert not target.exists()  # nothing half-written
    with pytest.raises(FileFormatError, match="width must be a positive integer"):
        yolo_pose.format_labels(ImageAnn("a.png", 0, 10, []))


def test_clip_counts_are_exact_on_a_hand_built_labelme_file() -> None:
    doc = _lm(
        [
            _rect([[-5, 10], [100, 50]], gid=1),  # box 1: x0 clipped
            _rect([[600, 400], [700, 500]], gid=2),  # box 2: x1 and y1 clipped (one box)
            _rect([[700, 10], [800, 20]], gid=3),  # box 3: wholly outside -> dropped
            _rect([[10, 100], [50, 200]], gid=4),  # inside: untouched
            _pt(-2.0, 20, gid=1),  # keypoint clipped to x = 0
            _pt(650, 490, "p1_NO", gid=2),  # keypoint clipped to (640, 480)
            _pt(750, 15, gid=3),  # point of the dropped box: dropped with it, not counted
            _pt(640.0005, 150, gid=4),  # round-off (< 1e-6 of 640 px): accepted, not counted
        ]
    )
    with pytest.raises(FileFormatError, match=r"shapes\[0\]: box x0=-5.0 outside image width"):
        labelme.from_labelme(copy.deepcopy(doc), NAMES, KPTS, "a.json")
    ann = labelme.from_labelme(doc, NAMES, KPTS, "a.json", clip=True)
    assert ann.clipped == ClipCounts(boxes=2, keypoints=2, dropped=1)
    assert [o.box for o in ann.objects] == [
        (0, 10, 100, 50),
        (600, 400, 640, 480),
        (10, 100, 50, 200),
    ]
    np.testing.assert_array_equal(ann.objects[0].keypoints, [[0, 20, 2]])
    np.testing.assert_array_equal(ann.objects[1].keypoints, [[640, 480, 1]])
    assert str(ann.clipped).startswith("clipped 2 box(es) and 2 keypoint(s)")


def test_clip_counts_coco_voc_yolo(tmp_path: Path) -> None:
    doc = _coco(annotations__0__bbox=[630, 10, 20, 20], annotations__0__keypoints=[645, 15, 2])
    doc["annotations"].append({"id": 2, "image_id": 1, "category_id": 1, "bbox": [-50, 0, 10, 10]})
    (im,), _, _ = coco.from_coco(doc, "c.json", clip=True)
    assert im.clipped == ClipCounts(1, 1, 1) and im.objects[0].box == (630, 10, 640, 30)
    ann = voc.from_voc_xml(
        _voc(_obj(0, 1, 641, 5) + _obj(1, 1, 5, 5)), NAMES, 1, "v.xml", clip=True
    )
    assert ann.clipped == ClipCounts(1, 0, 0) and ann.objects[0].box == (0, 0, 640, 5)
    lab = tmp_path / "l.txt"
    lab.write_text("0 0.95 0.5 0.2 0.2 1.02 0.5 2\n0 0.5 0.5 0.1 0.1 0.5 0.5 2\n")
    got = yolo_pose.read_labels(lab, 100, 100, (1, 3), clip=True)
    assert got.clipped == ClipCounts(1, 1, 0)
    np.testing.assert_allclose(got.objects[0].box, (85, 40, 100, 60))
    np.testing.assert_allclose(got.objects[0].keypoints, [[100, 50, 2]])


def test_file_names_are_normalised_alike() -> None:
    for raw in ["../../etc/x.png", "/abs/x.png", "C:\\labels\\..\\x.png", "sub/dir/x.png", "x.png"]:
        assert safe_file_name(raw, "f", "name") == "x.png"
    lm = labelme.from_labelme({**_lm([]), "imagePath": "..\\..\\x.png"}, NAMES, KPTS, "a.json")
    (im,), _, _ = coco.from_coco(_coco(images__0__file_name="../../x.png"), "c.json")
    vo = voc.from_voc_xml(_voc("", fn="/etc/x.png"), NAMES, 1, "v.xml")
    assert lm.file_name == im.file_name == vo.file_name == "x.png"


def test_data_yaml_wrong_types(tmp_path: Path) -> None:
    p = tmp_path / "data.yaml"
    for text, message in [
        ("names: [a]\nkpt_shape: [x, 3]\n", "kpt_shape"),
        ("names: {0: a, 2: b}\n", "map 0..n-1"),
        ("names: [[a]]\n", "must hold strings"),
        ("names: [a]\nkpt_shape: [1, 3]\nkpt_names: [p1, p2]\n", "kpt_names"),
    ]:
        p.write_text(text)
        with pytest.raises(FileFormatError, match=message):
            yolo_pose.read_data_yaml(p)
    p.write_text("names: [a]\nkpt_shape: [1, 3]\nkpt_names: {0: [tip]}\n")
    assert yolo_pose.read_data_yaml(p)["kpt_names"] == ["tip"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("- a\n- b\n", r"p.yaml: SynthParams: expected a mapping of field: value, got list"),
        ("5\n", r"p.yaml: SynthParams: expected a mapping of field: value, got int"),
        ("width: abc\n", r"p.yaml: SynthParams.width: expected an int in \[16, 8192\], got 'abc'"),
        ("occlusion_rate: abc\n", r"p.yaml: SynthParams.occlusion_rate: expected a number"),
        ("ambient: [a, b]\n", r"p.yaml: SynthParams.ambient: expected a pair"),
        ("fruits: 3\n", r"p.yaml: SynthParams: unknown field\(s\) 'fruits'"),
        ("width: [1, 2\n", r"p.yaml: .*not valid YAML"),
    ],
)
def test_synth_params_file_refusals_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str
) -> None:
    p = tmp_path / "p.yaml"
    p.write_text(text)
    rc = main(["synth", "--out", str(tmp_path / "o"), "--n", "1", "--params", str(p), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "Traceback" not in err
    assert re.search(message, err), err
    assert not (tmp_path / "o").exists()


def test_synth_params_from_dict_keeps_defaults_and_types() -> None:
    assert SynthParams.from_dict({}) == SynthParams()
    assert SynthParams.from_dict({"width": 320, "height": 240}).size == (320, 240)
    with pytest.raises(ConfigError, match="min_visible_px"):
        SynthParams.from_dict({"min_visible_px": "80"})
    with pytest.raises(ConfigError, match=r"unknown field\(s\) 'a', 1"):
        SynthParams.from_dict({1: 2, "a": 3})
