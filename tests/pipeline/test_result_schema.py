"""The published JSON Schema of ``pickpoint.harvest_result/2`` against real documents."""

import json
from importlib import resources

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pickpoint.errors import FileFormatError
from pickpoint.pipeline import SCHEMA, HarvestResult
from pickpoint.pipeline._result_checks import attribute_unit_text
from pickpoint.pipeline.result import ATTRIBUTE_UNITS, json_schema
from tests.pipeline._result_samples import multi_point_result, single_point_result

jsonschema = pytest.importorskip("jsonschema")


@pytest.fixture(scope="module")
def validator():
    schema = json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_the_schema_ships_in_the_package_and_is_draft_2020_12():
    path = resources.files("pickpoint.pipeline.schemas").joinpath("harvest_result-2.json")
    schema = json.loads(path.read_text(encoding="utf-8"))
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["properties"]["schema"] == {"const": SCHEMA} and schema == json_schema()
    json_schema()["title"] = "changed"  # a copy: callers cannot change the cached schema
    assert json_schema()["title"] == SCHEMA


def test_units_of_the_attributes_are_in_the_schema():
    schema = json_schema()
    props = schema["$defs"]["attributes"]["properties"]
    assert set(props) == set(ATTRIBUTE_UNITS)
    units = schema["properties"]["attribute_units"]["properties"]
    for name, (unit, _) in ATTRIBUTE_UNITS.items():
        assert props[name]["description"] == attribute_unit_text(name)
        assert (f"Unit: {unit}." if unit else "Dimensionless.") in props[name]["description"]
        assert units[name]["properties"]["unit"] == {"const": unit}
    assert attribute_unit_text("diameter_m").endswith("Unit: m.")


@pytest.mark.parametrize(
    "result",
    [
        multi_point_result(),
        multi_point_result("grasp_2"),
        single_point_result(),
        HarvestResult.empty(),
        HarvestResult.empty(("cut", "grasp_1"), "grasp_1", names={0: "a"}, counts={"unripe": 0}),
    ],
    ids=["multi", "primary-grasp", "single", "empty", "empty-2"],
)
def test_documents_of_real_results_conform(validator, result):
    doc = json.loads(result.to_json())
    errors = [e.message for e in validator.iter_errors(doc)]
    assert not errors


def test_documents_of_the_pipeline_conform(validator, untrained, rig):
    """A result made by HarvestPerception itself (fake network output, real post-processing)."""
    from pickpoint.pipeline import HarvestPerception
    from tests.pipeline.conftest import fake_results

    depth = np.full((480, 640), 600, np.uint16)
    depth[300:, :100] = 1400  # beyond the working distance: dropped
    pred = fake_results(
        [[100, 50, 160, 150, 0.9, 0], [200, 60, 260, 160, 0.7, 1], [10, 320, 60, 400, 0.95, 0]],
        [[[130.5, 60.5, 0.9]], [[230, 70, 0.2]], [[30.5, 330.5, 0.9]]],
    )  # fmt: skip
    res = HarvestPerception(untrained, rig).postprocess(pred, depth, rig, 640, 480, "f")
    doc = json.loads(res.to_json())
    assert not [e.message for e in validator.iter_errors(doc)]
    assert HarvestResult.from_dict(doc).to_dict() == doc and doc["dropped_out_of_range"] == 1


def test_migrated_v1_documents_conform(validator):
    from tests.pipeline._result_samples import v1_document

    validator.validate(HarvestResult.from_dict(v1_document()).to_dict())
    assert not validator.is_valid(v1_document())  # a /1 document is not a /2 one


def _mutated(path, value):
    doc = multi_point_result().to_dict()
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value is ...:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


T, A = "targets", "attributes"
BROKEN = {
    "schema /1": (("schema",), "pickpoint.harvest_result/1"),
    "no targets": (("targets",), ...),
    "no point_names": (("point_names",), ...),
    "point_names empty": (("point_names",), []),
    "point name dash": (("point_names", 1), "grasp-1"),
    "class_id text": ((T, 0, "class_id"), "0"),
    "class_id negative": ((T, 0, "class_id"), -1),
    "confidence 1.5": ((T, 0, "confidence"), 1.5),
    "xyxy 3": ((T, 0, "xyxy"), [1, 2, 3]),
    "order -2": ((T, 0, "order"), -2),
    "distance negative": ((T, 0, "distance_m"), -0.1),
    "unknown frame field": (("extra",), 1),
    "unknown target field": ((T, 0, "pick_xy"), [1, 2]),
    "point xy 3": ((T, 0, "points", "cut", "xy"), [1, 2, 3]),
    "point without depth": ((T, 0, "points", "cut", "depth_m"), ...),
    "point extra key": ((T, 0, "points", "cut", "u"), 1),
    "point conf 2": ((T, 0, "points", "grasp_1", "confidence"), 2),
    "point null": ((T, 0, "points", "cut"), None),
    "unknown attribute": ((T, 0, A, "diameter"), 0.02),
    "ripeness text": ((T, 0, A, "ripeness"), "red"),
    "ripeness -2": ((T, 0, A, "ripeness"), -2),
    "diameter negative": ((T, 0, A, "diameter_m"), -0.02),
    "score 1.2": ((T, 0, A, "pickable_score"), 1.2),
    "extension text": ((T, 0, A, "x_stalk_angle_deg"), "12"),
    "mask chars": ((T, 0, A, "mask_rle", "counts"), "~~"),
    "mask no size": ((T, 0, A, "mask_rle", "size"), ...),
    "unit text": (("attribute_units", "diameter_m", "unit"), "mm"),
    "counts negative": (("counts", "unripe"), -1),
    "cluster no members": (("clusters", 0, "members"), ...),
    "cluster member text": (("clusters", 0, "members", 0), "0"),
    "image_size 3": (("image_size",), [640, 480, 3]),
    "names key": (("names",), {"zero": "pickable"}),
    "timings text": (("timings_ms", "model"), "fast"),
    "method number": (("method",), 3),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_documents_fail_the_schema_and_the_reader(validator, case):
    doc = _mutated(*BROKEN[case])
    assert not validator.is_valid(doc)
    if doc["schema"] == SCHEMA:  # the reader refuses them too (it checks more than the schema)
        with pytest.raises(FileFormatError):
            HarvestResult.from_dict(doc)


def _add_point(doc):
    doc[T][0]["points"]["stalk"] = dict(doc[T][0]["points"]["cut"])
    return doc


READER_ONLY = {
    "class id not in names": lambda: _mutated((T, 2, "class_id"), 7),
    "order not 0..k-1": lambda: _mutated((T, 0, "order"), 5),
    "cluster member beyond the targets": lambda: _mutated(("clusters", 0, "members", 1), 9),
    "cluster_id disagrees": lambda: _mutated((T, 1, A, "cluster_id"), 0),
    "point not in point_names": lambda: _add_point(_mutated(("frame_id",), "f")),
    "primary not in point_names": lambda: _mutated(("primary_point",), "stalk"),
    "ripeness beyond ripeness_names": lambda: _mutated((T, 0, A, "ripeness"), 3),
    "mask size not the image's": lambda: _mutated((T, 0, A, "mask_rle", "size"), [48, 64]),
    "box beyond float32": lambda: _mutated((T, 0, "xyxy", 0), 1e300),
}


@pytest.mark.parametrize("case", sorted(READER_ONLY))
def test_the_reader_checks_what_the_schema_cannot(validator, case):
    doc = READER_ONLY[case]()
    assert validator.is_valid(doc)
    with pytest.raises(FileFormatError):
        HarvestResult.from_dict(doc)


finite = st.floats(-1e3, 1e3, allow_nan=False, width=32)
maybe = st.one_of(finite, st.just(float("nan")), st.just(float("inf")))


@st.composite
def results(draw):
    """Valid results of any size and point set, with random NaN holes and attributes."""
    n = draw(st.integers(0, 4))
    names = tuple(draw(st.lists(st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True),
                                min_size=1, max_size=4, unique=True)))  # fmt: skip
    p = len(names)

    def arr(shape, lo=-1e3, hi=1e3):
        size = int(np.prod(shape))
        elems = st.one_of(st.floats(lo, hi), st.just(float("nan")))
        return np.array(draw(st.lists(elems, min_size=size, max_size=size))).reshape(shape)

    x0 = arr((n, 2), 0, 500)
    boxes = np.concatenate([x0, x0 + arr((n, 2), 0, 100)], axis=1)
    k = draw(st.integers(0, n))
    order = np.full(n, -1)
    order[draw(st.permutations(range(n)))[:k]] = np.arange(k)
    attrs = {}
    if draw(st.booleans()):
        attrs["diameter_m"] = arr((n,), 0, 0.1)
        attrs["ripeness"] = np.array(draw(st.lists(st.integers(-1, 3), min_size=n, max_size=n)))
        attrs["x_extra"] = arr((n, 2))
    return HarvestResult(
        class_id=draw(st.lists(st.integers(0, 2), min_size=n, max_size=n)),
        confidence=arr((n,), 0, 1), xyxy=boxes, points_xy=arr((n, p, 2)),
        points_conf=arr((n, p), 0, 1), points_depth_m=arr((n, p), 0, 5),
        points_xyz_camera=arr((n, p, 3)), points_xyz_base=arr((n, p, 3)),
        distance_m=arr((n,), 0, 5), order=order, point_names=names,
        primary_point=draw(st.sampled_from(names)), attributes=attrs,
        names={0: "a", 1: "b", 2: "c"}, method=draw(st.sampled_from(["starbl", "tmppd"])),
        counts=draw(st.dictionaries(st.text(min_size=1, max_size=5), st.integers(0, 99),
                                    max_size=2)),
        timings_ms={"model": draw(maybe)},
    )  # fmt: skip


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(results())
def test_every_result_writes_a_conforming_document_that_reads_back(result):
    v = jsonschema.Draft202012Validator(json_schema())
    doc = json.loads(result.to_json())
    assert v.is_valid(doc), [e.message for e in v.iter_errors(doc)][:3]
    back = HarvestResult.from_dict(doc)
    assert back.to_dict() == doc
