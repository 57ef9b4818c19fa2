"""Property tests of the pipeline's readers: whatever document comes in, the answer is a valid
object or a ``PickpointError`` - never another exception (docs/trust.md)."""

import copy
import json
import math
import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pickpoint.errors import PickpointError
from pickpoint.pipeline import SCHEMA, HarvestResult, PerceptionConfig
from pickpoint.pipeline.result import SCHEMA_V1, json_schema
from tests.pipeline._result_samples import multi_point_result, v1_document

try:
    import jsonschema
except ImportError:  # pragma: no cover - a dev dependency
    jsonschema = None

# PICKPOINT_FUZZ_EXAMPLES=5000 for a longer hunt than the suite's default
FUZZ = settings(
    max_examples=int(os.environ.get("PICKPOINT_FUZZ_EXAMPLES", "150")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)

# JSON-ish values: what YAML/JSON parsers hand over (plus NaN/inf and huge integers).
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
jsonish = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=6), inner, max_size=5)
    ),
    max_leaves=20,
)

CONFIG_FIELDS = [
    "near_mm", "far_mm", "imgsz", "conf", "iou", "keypoint_conf", "depth_percentile",
    "surface_margin_mm", "depth_window_px", "depth_window_growth", "box_depth_percentile",
    "merge_radius_mm", "ordering", "pickable_names", "device",
]  # fmt: skip
config_values = st.one_of(
    jsonish,
    st.floats(min_value=0, max_value=1200),
    st.integers(min_value=-5, max_value=2000),
    st.sampled_from(["nearest", "top_down", "left_to_right", "cpu"]),
    st.lists(st.text(max_size=10), max_size=3),
)


@FUZZ
@given(
    st.one_of(
        st.dictionaries(st.sampled_from(CONFIG_FIELDS), config_values, max_size=6),
        st.dictionaries(st.one_of(st.text(max_size=6), st.integers()), jsonish, max_size=4),
        jsonish,
    )
)
def test_config_from_dict_is_valid_or_a_pickpoint_error(data):
    try:
        cfg = PerceptionConfig.from_dict(data)
    except PickpointError:
        return
    assert 0 <= cfg.near_mm < cfg.far_mm and math.isfinite(cfg.far_mm)
    assert 0 <= cfg.conf <= 1 and all(isinstance(n, str) for n in cfg.pickable_names)
    assert cfg.imgsz is None or (isinstance(cfg.imgsz, int) and cfg.imgsz >= 32)
    assert PerceptionConfig.from_dict(cfg.to_dict()) == cfg


VALID = multi_point_result().to_dict()
VALID_V1 = v1_document()


def _paths(node, prefix=()):
    """Every (path) to a value inside the document."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


PATHS = [("v2", p) for p in _paths(VALID) if p] + [("v1", p) for p in _paths(VALID_V1) if p]
_SCHEMA = json_schema()


def _check(result, doc=None):
    """A loaded result is internally consistent and writes strict JSON that loads back; a /2
    document that the reader accepted also passes the published JSON Schema (the reader is the
    stricter of the two)."""
    assert isinstance(result, HarvestResult)
    assert not result.names or set(result.class_id.tolist()) <= set(result.names)
    assert result.points_xy.shape == (len(result), len(result.point_names), 2)
    out = result.to_dict()
    text = json.dumps(out, allow_nan=False)
    assert HarvestResult.from_json(text).to_dict() == out
    if jsonschema is not None:
        assert jsonschema.Draft202012Validator(_SCHEMA).is_valid(out)
        if isinstance(doc, dict) and doc.get("schema") == SCHEMA:
            assert jsonschema.Draft202012Validator(_SCHEMA).is_valid(doc)


def _replace(doc, path, value):
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value is ...:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


@FUZZ
@given(st.sampled_from(PATHS), st.one_of(jsonish, st.just(...)), st.integers(0, 2))
def test_mutated_documents_are_valid_or_a_pickpoint_error(where, value, extra):
    version, path = where
    doc = _replace(VALID if version == "v2" else VALID_V1, path, value)
    targets = doc.get("targets")
    if extra == 1 and isinstance(targets, list) and targets:  # one more target, a copy
        targets.append(copy.deepcopy(targets[-1]))
    try:
        result = HarvestResult.from_dict(doc)
    except PickpointError:
        return
    _check(result, doc)


point = st.fixed_dictionaries(
    {k: jsonish for k in ("xy", "confidence", "depth_m", "xyz_camera", "xyz_base")}
)
target = st.fixed_dictionaries(
    {"class_id": st.one_of(st.integers(-1, 3), jsonish), "confidence": jsonish,
     "xyxy": st.one_of(st.lists(st.floats(0, 99), min_size=4, max_size=4), jsonish),
     "order": st.one_of(st.integers(-1, 2), jsonish), "distance_m": jsonish,
     "points": st.one_of(st.fixed_dictionaries({"cut": point}), jsonish)},
    optional={"attributes": st.dictionaries(
        st.sampled_from(["ripeness", "diameter_m", "cluster_id", "mask_rle", "x_a", "bad"]),
        jsonish, max_size=3)},
)  # fmt: skip


@FUZZ
@given(
    st.one_of(
        jsonish,
        st.fixed_dictionaries(
            {
                "schema": st.just(SCHEMA),
                "targets": st.lists(st.one_of(target, jsonish), max_size=3),
                "names": st.one_of(st.just({"0": "a", "1": "b"}), jsonish),
                "pickable_ids": jsonish,
                "image_size": st.one_of(st.just([640, 480]), jsonish),
                "point_names": st.one_of(st.just(["cut"]), jsonish),
                "primary_point": st.one_of(st.just("cut"), jsonish),
            },
            optional={"frame_id": jsonish, "timings_ms": jsonish, "dropped_out_of_range": jsonish,
                      "counts": jsonish, "clusters": jsonish, "attribute_units": jsonish,
                      "method": jsonish, "ripeness_names": jsonish, "conventions": jsonish},
        ),
        st.fixed_dictionaries(
            {
                "schema": st.just(SCHEMA_V1),
                "targets": st.lists(jsonish, max_size=3),
                "names": jsonish,
                "pickable_ids": jsonish,
                "image_size": jsonish,
            },
            optional={"frame_id": jsonish, "timings_ms": jsonish, "dropped_out_of_range": jsonish},
        ),
    )
)  # fmt: skip
def test_arbitrary_documents_are_valid_or_a_pickpoint_error(doc):
    try:
        result = HarvestResult.from_dict(doc)
    except PickpointError:
        return
    _check(result, doc)


@FUZZ
@given(
    st.one_of(
        st.text(max_size=40).map(lambda t: "{" + t),
        jsonish.map(lambda v: json.dumps(v)),  # NaN / Infinity tokens included
        st.sampled_from(PATHS).flatmap(
            lambda w: jsonish.map(
                lambda v: json.dumps(_replace(VALID if w[0] == "v2" else VALID_V1, w[1], v))
            )
        ),
    )
)
def test_from_json_text_is_valid_or_a_pickpoint_error(text):
    try:
        result = HarvestResult.from_json(text)
    except PickpointError:
        return
    _check(result)


def test_the_unmutated_documents_load():
    _check(HarvestResult.from_dict(copy.deepcopy(VALID)), VALID)
    _check(HarvestResult.from_dict(copy.deepcopy(VALID_V1)))
