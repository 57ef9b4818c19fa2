"""Property tests of the pipeline's readers: whatever document comes in, the answer is a valid
object or a ``PickpointError`` - never another exception (docs/trust.md)."""

import copy
import json
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pickpoint.errors import PickpointError
from pickpoint.pipeline import SCHEMA, HarvestResult, PerceptionConfig

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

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


def _valid_doc():
    nan = np.nan
    return HarvestResult(
        class_id=[0, 1, 0], confidence=[0.9, 0.8, 0.7],
        xyxy=[[10, 10, 50, 80], [100, 20, 160, 90], [200, 30, 240, 100]],
        pick_xy=[[30, 12], [nan, nan], [220, 33]], pick_confidence=[0.95, nan, 0.9],
        depth_m=[0.55, 0.6, 0.5], xyz_camera=[[0.1, -0.2, 0.55], [nan] * 3, [0.2, -0.2, 0.5]],
        xyz_base=[[0.5, 0.1, 1.0], [nan] * 3, [0.6, 0.1, 1.0]], distance_m=[0.59, nan, 0.57],
        order=[1, -1, 0], names={0: "pickable", 1: "non-pickable"}, frame_id="f1",
        image_size=(640, 480), timings_ms={"model": 12.5},
    ).to_dict()  # fmt: skip


VALID = _valid_doc()


def _paths(node, prefix=()):
    """Every (path) to a value inside the document."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


PATHS = [p for p in _paths(VALID) if p]


def _check(result):
    """A loaded result is internally consistent and writes strict JSON that loads back."""
    assert isinstance(result, HarvestResult)
    assert set(result.class_id.tolist()) <= set(result.names)
    doc = result.to_dict()
    text = json.dumps(doc, allow_nan=False)
    assert HarvestResult.from_json(text).to_dict() == doc


@FUZZ
@given(st.sampled_from(PATHS), st.one_of(jsonish, st.just(...)), st.integers(0, 2))
def test_mutated_documents_are_valid_or_a_pickpoint_error(path, value, extra):
    doc = copy.deepcopy(VALID)
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value is ...:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    targets = doc.get("targets")
    if extra == 1 and isinstance(targets, list) and targets:  # one more target, a copy
        targets.append(copy.deepcopy(targets[-1]))
    try:
        result = HarvestResult.from_dict(doc)
    except PickpointError:
        return
    _check(result)


@FUZZ
@given(
    st.one_of(
        jsonish,
        st.fixed_dictionaries(
            {
                "schema": st.just(SCHEMA),
                "targets": st.lists(jsonish, max_size=3),
                "names": jsonish,
                "pickable_ids": jsonish,
                "image_size": jsonish,
            },
            optional={"frame_id": jsonish, "timings_ms": jsonish, "dropped_out_of_range": jsonish},
        ),  # fmt: skip
    )
)
def test_arbitrary_documents_are_valid_or_a_pickpoint_error(doc):
    try:
        result = HarvestResult.from_dict(doc)
    except PickpointError:
        return
    _check(result)


@FUZZ
@given(
    st.one_of(
        st.text(max_size=40).map(lambda t: "{" + t),
        jsonish.map(lambda v: json.dumps(v)),  # NaN / Infinity tokens included
        st.sampled_from(PATHS).flatmap(
            lambda p: jsonish.map(lambda v: json.dumps(_replace(VALID, p, v)))
        ),
    )
)
def test_from_json_text_is_valid_or_a_pickpoint_error(text):
    try:
        result = HarvestResult.from_json(text)
    except PickpointError:
        return
    _check(result)


def _replace(doc, path, value):
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


def test_the_unmutated_document_loads():
    _check(HarvestResult.from_dict(copy.deepcopy(VALID)))
