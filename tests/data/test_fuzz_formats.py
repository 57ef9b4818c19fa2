"""Fuzzing every label reader: any input parses into a valid annotation (finite geometry inside
the image) or raises a :class:`PickpointError`; never another exception.

Two kinds of input per reader: structured-but-wrong (a valid document with a few fields replaced
by values of any type, deleted, or pushed out of range: this reaches deep into the parser) and
arbitrary JSON-ish values / text / bytes.
"""

from __future__ import annotations

import copy
import json
import math
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pickpoint.data.formats import ImageAnn, coco, labelme, voc, yolo_pose
from pickpoint.data.formats.common import tolerance
from pickpoint.data.synth import SynthParams
from pickpoint.errors import PickpointError

NAMES = ["pickable", "non-pickable"]
KPTS = ["p1", "p2"]
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# --------------------------------------------------------------------------------------------
# building blocks

specials = st.sampled_from(
    [math.nan, math.inf, -math.inf, 0.0, -0.0, -1e-7, 1e-7, 640.0005, 640.01, 1e308, -1e308, 2**64]
)
numbers = st.one_of(st.floats(-50, 800), st.integers(-5, 700), specials, st.floats())
scalars = st.none() | st.booleans() | numbers | st.text(max_size=8)
json_values = st.recursive(
    scalars,
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=4),
    max_leaves=16,
)
sizes = st.sampled_from([(640, 480), (64, 48), (1, 1)])


def _paths(obj: Any, prefix: tuple = ()) -> Iterator[tuple]:
    yield prefix
    items = (
        obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    )
    for k, v in items:
        yield from _paths(v, (*prefix, k))


@st.composite
def mutated(draw: st.DrawFn, valid: st.SearchStrategy, values: st.SearchStrategy) -> Any:
    """A valid document with 0-3 random nodes replaced by ``values`` or deleted."""
    doc = copy.deepcopy(draw(valid))
    for _ in range(draw(st.integers(0, 3))):
        paths = list(_paths(doc))[1:]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if draw(st.integers(0, 4)) == 0:
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(values)
    return doc


def _check_ann(ann: ImageAnn, n_classes: int, k: int | None = None) -> None:
    """The property every successful parse must satisfy."""
    w, h = ann.width, ann.height
    assert isinstance(w, int) and isinstance(h, int) and 1 <= w <= 65535 and 1 <= h <= 65535
    assert isinstance(ann.file_name, str) and "/" not in ann.file_name and "\\" not in ann.file_name
    assert ann.file_name not in ("", ".", "..")
    tol = tolerance(w, h)
    for o in ann.objects:
        assert isinstance(o.cls, int) and 0 <= o.cls < n_classes
        x0, y0, x1, y1 = o.box
        assert all(math.isfinite(v) for v in o.box)
        assert -tol <= x0 < x1 <= w + tol and -tol <= y0 < y1 <= h + tol
        if k is not None:
            assert o.keypoints.shape == (k, 3)
        for x, y, v in o.keypoints:
            assert v in (0.0, 1.0, 2.0)
            if v == 0:
                assert x == 0 and y == 0
            else:
                assert -tol <= x <= w + tol and -tol <= y <= h + tol


@pytest.fixture(scope="module")
def scratch() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


@st.composite
def boxes(draw: st.DrawFn, w: int, h: int) -> tuple[float, float, float, float]:
    x0, y0 = draw(st.floats(0, w * 0.9)), draw(st.floats(0, h * 0.9))
    return x0, y0, draw(st.floats(x0 + w * 0.05, w)), draw(st.floats(y0 + h * 0.05, h))


@st.composite
def inside(draw: st.DrawFn, box: tuple[float, float, float, float]) -> list[float]:
    return [draw(st.floats(box[0], box[2])), draw(st.floats(box[1], box[3]))]


# --------------------------------------------------------------------------------------------
# LabelMe


@st.composite
def labelme_valid(draw: st.DrawFn) -> dict:
    w, h = draw(sizes)
    shapes = []
    for g in range(draw(st.integers(0, 3))):
        b = draw(boxes(w, h))
        gid = draw(st.sampled_from([g, g, None]))
        rect = [[b[0], b[1]], [b[2], b[3]]]
        shapes.append(
            {
                "label": draw(st.sampled_from(NAMES)),
                "points": rect,
                "group_id": gid,
                "shape_type": "rectangle",
                "flags": {},
            }
        )
        for kn in KPTS:
            if draw(st.booleans()):
                shapes.append(
                    {
                        "label": kn + draw(st.sampled_from(["", "_NO"])),
                        "points": [draw(inside(b))],
                        "group_id": gid,
                        "shape_type": "point",
                    }
                )
    path = draw(st.sampled_from(["a.png", "../../a.png", "C:\\img\\a.jpg", "/abs/a.png"]))
    return {"version": "5", "imagePath": path, "imageWidth": w, "imageHeight": h, "shapes": shapes}


labelme_doc = mutated(labelme_valid(), scalars | json_values)


def _labelme(doc: object, clip: bool) -> None:
    try:
        ann = labelme.from_labelme(doc, NAMES, KPTS, "f.json", clip=clip)
    except PickpointError:
        return
    _check_ann(ann, len(NAMES), len(KPTS))


@FAST
@given(doc=labelme_doc, clip=st.booleans())
def test_fuzz_labelme_structured(doc: dict, clip: bool) -> None:
    _labelme(doc, clip)


@FAST
@given(doc=json_values)
def test_fuzz_labelme_arbitrary(doc: object) -> None:
    _labelme(doc, False)


@FAST
@given(data=st.binary(max_size=200) | labelme_doc.map(lambda d: json.dumps(d).encode()))
def test_fuzz_labelme_files(scratch: Path, data: bytes) -> None:
    p = scratch / "f.json"
    p.write_bytes(data)
    try:
        ann = labelme.load_labelme(p, NAMES, KPTS)
    except PickpointError:
        return
    _check_ann(ann, len(NAMES), len(KPTS))


# --------------------------------------------------------------------------------------------
# COCO


@st.composite
def coco_valid(draw: st.DrawFn) -> dict:
    images, anns = [], []
    for i in range(1, draw(st.integers(1, 2)) + 1):
        w, h = draw(sizes)
        images.append({"id": i, "file_name": f"sub/../{i}.png", "width": w, "height": h})
        for _ in range(draw(st.integers(0, 2))):
            b = draw(boxes(w, h))
            kp: list = []
            for _k in KPTS:
                v = draw(st.sampled_from([0, 1, 2]))
                kp += [*draw(inside(b)), v] if v else [0, 0, 0]
            cat = draw(st.sampled_from([1, 2]))
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i,
                    "category_id": cat,
                    "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]],
                    "keypoints": kp,
                    "iscrowd": 0,
                }
            )
    cats = [{"id": j + 1, "name": n, "keypoints": list(KPTS)} for j, n in enumerate(NAMES)]
    return {"images": images, "annotations": anns, "categories": cats}


coco_doc = mutated(coco_valid(), scalars | json_values)


def _coco(doc: object, clip: bool) -> None:
    try:
        images, names, kpts = coco.from_coco(doc, "c.json", clip=clip)
    except PickpointError:
        return
    assert all(isinstance(n, str) for n in names) and all(isinstance(k, str) for k in kpts)
    for im in images:
        _check_ann(im, len(names), len(kpts))


@FAST
@given(doc=coco_doc, clip=st.booleans())
def test_fuzz_coco_structured(doc: dict, clip: bool) -> None:
    _coco(doc, clip)


@FAST
@given(doc=json_values)
def test_fuzz_coco_arbitrary(doc: object) -> None:
    _coco(doc, False)


@FAST
@given(data=st.binary(max_size=200) | coco_doc.map(lambda d: json.dumps(d).encode()))
def test_fuzz_coco_files(scratch: Path, data: bytes) -> None:
    p = scratch / "c.json"
    p.write_bytes(data)
    try:
        images, names, kpts = coco.load_coco(p)
    except PickpointError:
        return
    for im in images:
        _check_ann(im, len(names), len(kpts))


# --------------------------------------------------------------------------------------------
# Pascal VOC: a valid spec, mutated, then rendered as XML text

text_values = st.one_of(numbers.map(str), st.text(max_size=8), st.sampled_from(["", " 7 ", "1e3"]))


@st.composite
def voc_valid(draw: st.DrawFn) -> dict:
    w, h = draw(sizes)
    objs = []
    for _ in range(draw(st.integers(0, 3))):
        b = draw(boxes(w, h))
        vals = [
            round(b[0]) + 1,
            round(b[1]) + 1,
            max(round(b[2]), round(b[0]) + 1),
            max(round(b[3]), round(b[1]) + 1),
        ]
        objs.append(
            {
                "name": draw(st.sampled_from(NAMES)),
                **{
                    t: str(min(v, w if t[0] == "x" else h))
                    for t, v in zip(("xmin", "ymin", "xmax", "ymax"), vals, strict=True)
                },
            }
        )
    return {
        "root": "annotation",
        "filename": "../a.png",
        "width": str(w),
        "height": str(h),
        "objects": objs,
    }


def _render_voc(spec: Any) -> str:
    if not isinstance(spec, dict):
        return escape(str(spec))

    def tag(name: str, d: dict) -> str:
        return f"<{name}>{escape(str(d[name]))}</{name}>" if name in d else ""

    objs = spec.get("objects")
    body = "".join(
        (
            f"<object>{tag('name', o)}<bndbox>"
            + "".join(tag(t, o) for t in ("xmin", "ymin", "xmax", "ymax"))
            + "</bndbox></object>"
        )
        if isinstance(o, dict)
        else escape(str(o))
        for o in (objs if isinstance(objs, list) else [])
    )
    root = str(spec.get("root", "annotation")) or "annotation"
    root = root if root.isidentifier() else "x"
    size = f"<size>{tag('width', spec)}{tag('height', spec)}</size>"
    return f"<{root}>{tag('filename', spec)}{size}{body}</{root}>"


voc_text = mutated(voc_valid(), text_values).map(_render_voc)


@FAST
@given(text=voc_text | st.text(max_size=80), clip=st.booleans())
def test_fuzz_voc(text: str, clip: bool) -> None:
    try:
        ann = voc.from_voc_xml(text, NAMES, 1, "v.xml", clip=clip)
    except PickpointError:
        return
    _check_ann(ann, len(NAMES), 1)


# --------------------------------------------------------------------------------------------
# YOLO-pose labels: a valid line with 0-3 tokens replaced, removed or added

junk_tokens = st.one_of(
    st.sampled_from(["0", "1", "2", "3", "1.0", "1.5", "-1", "nan", "inf", "x", "1e400", "1.2"]),
    st.floats(-2, 3).map(lambda v: f"{v:.6f}"),
    st.text(alphabet="0123456789.-+eE", min_size=1, max_size=6),
)


@st.composite
def yolo_line(draw: st.DrawFn) -> str:
    cx, cy = draw(st.floats(0.1, 0.9)), draw(st.floats(0.1, 0.9))
    bw, bh = draw(st.floats(0.01, 0.2)), draw(st.floats(0.01, 0.2))
    tokens = [str(draw(st.integers(0, 1))), *(f"{v:.6f}" for v in (cx, cy, bw, bh))]
    tokens += [f"{cx:.6f}", f"{cy:.6f}", str(draw(st.sampled_from([0, 1, 2])))]
    for _ in range(draw(st.integers(0, 3))):
        i = draw(st.integers(0, len(tokens) - 1))
        op = draw(st.integers(0, 5))
        if op == 0:
            del tokens[i]
        elif op == 1:
            tokens.insert(i, draw(junk_tokens))
        else:
            tokens[i] = draw(junk_tokens)
    return " ".join(tokens)


kpt_shapes = st.one_of(
    *[st.just((1, 3)) for _ in range(4)],
    st.sampled_from([(2, 3), (1, 2), (3, 2), (0, 3), (1, 4), (1,), ("1", "3"), None]),
)


@FAST
@given(
    line=yolo_line() | st.text(max_size=40),
    w=st.sampled_from([640, 640, 640, 1, 0, -5, 65536]),
    kpt=kpt_shapes,
    clip=st.booleans(),
)
def test_fuzz_yolo_lines(line: str, w: int, kpt: object, clip: bool) -> None:
    try:
        obj = yolo_pose.parse_line(line, w, 480, kpt, "l.txt:1", clip=clip, n_classes=2)
    except PickpointError:
        return
    if obj is not None:
        _check_ann(ImageAnn("a.png", w, 480, [obj]), 2, kpt[0])


@FAST
@given(
    data=st.binary(max_size=120)
    | st.lists(yolo_line(), max_size=4).map(lambda ls: "\n".join(ls).encode())
)
def test_fuzz_yolo_files(scratch: Path, data: bytes) -> None:
    p = scratch / "l.txt"
    p.write_bytes(data)
    try:
        ann = yolo_pose.read_labels(p, 64, 48, (1, 3), "a.png")
    except PickpointError:
        return
    _check_ann(ann, 10**9, 1)
    assert yolo_pose.format_labels(ann).count("\n") == len(ann.objects)  # writes back, validated


data_yaml_valid = st.fixed_dictionaries(
    {
        "train": st.just("images/train"),
        "names": st.sampled_from([NAMES, {0: "a", 1: "b"}]),
        "kpt_shape": st.just([2, 3]),
    },
    optional={"kpt_names": st.just(KPTS) | st.just({0: KPTS, 1: KPTS})},
)


@FAST
@given(doc=mutated(data_yaml_valid, scalars | json_values) | json_values)
def test_fuzz_data_yaml(scratch: Path, doc: object) -> None:
    p = scratch / "data.yaml"
    p.write_text(yaml.safe_dump(doc))
    try:
        data = yolo_pose.read_data_yaml(p)
    except PickpointError:
        return
    assert data["names"] and all(isinstance(n, str) for n in data["names"])
    if data.get("kpt_shape") is not None:
        k, d = data["kpt_shape"]
        assert k >= 1 and d in (2, 3)


# --------------------------------------------------------------------------------------------
# SynthParams (the --params YAML)


@st.composite
def params_valid(draw: st.DrawFn) -> dict:
    full = SynthParams().to_dict()
    keys = draw(st.lists(st.sampled_from(sorted(full)), max_size=6, unique=True))
    return {k: full[k] for k in keys}


param_values = st.one_of(
    scalars, json_values, st.lists(numbers, min_size=2, max_size=2), st.floats(0, 1)
)


@FAST
@given(doc=mutated(params_valid(), param_values) | json_values)
def test_fuzz_synth_params(doc: object) -> None:
    try:
        p = SynthParams.from_dict(doc, where="p.yaml")
    except PickpointError as exc:
        assert str(exc).startswith("p.yaml: ") and "\n" not in str(exc)
        return
    assert isinstance(p.width, int) and 16 <= p.width <= 8192
    for v in p.to_dict().values():
        for x in v if isinstance(v, list) else [v]:
            assert isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
