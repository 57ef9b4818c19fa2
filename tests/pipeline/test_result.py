import copy
import hashlib
import json

import numpy as np
import pytest

from pickpoint.errors import FileFormatError, PickpointError, ShapeError
from pickpoint.eval.instances import Instances
from pickpoint.pipeline import SCHEMA, HarvestResult, draw_result
from pickpoint.pipeline.evaluate import result_instances, score_results
from pickpoint.pipeline.result import ATTRIBUTE_UNITS, SCHEMA_V1, UnknownPointError
from tests.pipeline._result_samples import (
    POINTS,
    RLE_0,
    multi_point_result,
    single_point_result,
    v1_document,
)

nan = np.nan
ARRAYS = ("class_id", "confidence", "xyxy", "points_xy", "points_conf", "points_depth_m",
          "points_xyz_camera", "points_xyz_base", "distance_m", "order")  # fmt: skip


def _same(a: HarvestResult, b: HarvestResult) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.attributes.keys() == b.attributes.keys()
    for name, col in a.attributes.items():
        assert col.dtype == b.attributes[name].dtype and col.shape == b.attributes[name].shape
        if col.dtype == object:
            assert col.tolist() == b.attributes[name].tolist()
        else:
            np.testing.assert_array_equal(col, b.attributes[name], err_msg=name)


# ---- v2: named points, attributes, round trips ---------------------------------------------------
def test_v2_round_trip_is_exact(tmp_path):
    r = multi_point_result()
    doc = r.to_dict()
    assert doc["schema"] == SCHEMA == "pickpoint.harvest_result/2"
    back = HarvestResult.from_json(r.to_json(tmp_path / "r.json"))
    assert back.to_dict() == doc
    assert HarvestResult.from_dict(json.loads(json.dumps(doc))).to_dict() == doc
    _same(back, r)
    assert (back.point_names, back.primary_point, back.method) == (POINTS, "cut", "tmppd")
    assert back.counts == {"unripe": 3, "ripe": 2} and back.ripeness_names == r.ripeness_names
    assert back.clusters == [{"id": 0, "members": [0, 2], "xyz_base": [0.55, 0.1, 1.0]}]
    assert back.attributes["x_votes"].dtype == np.int64 and back.attributes["x_votes"].shape == (
        3,
        2,
    )
    assert back.attributes["x_stalk_angle_deg"].dtype == np.float64


def test_v2_document_layout():
    doc = multi_point_result().to_dict()
    t0, t1 = doc["targets"][0], doc["targets"][1]
    assert list(t0) == ["class_id", "class_name", "pickable", "confidence", "xyxy", "order",
                        "distance_m", "points", "attributes"]  # fmt: skip
    assert list(t0["points"]) == list(POINTS)
    assert t0["points"]["grasp_1"]["xy"] == [20.0, 40.0]
    assert t0["points"]["grasp_3"] == {"xy": None, "confidence": None, "depth_m": None,
                                       "xyz_camera": None, "xyz_base": None}  # fmt: skip
    assert t1["points"]["cut"]["xy"] is None and t1["points"]["cut"]["depth_m"] == pytest.approx(
        0.6
    )
    assert t0["attributes"]["mask_rle"] == RLE_0 and t1["attributes"]["mask_rle"] is None
    assert t0["attributes"]["ripeness"] == 2 and t1["attributes"]["diameter_m"] is None
    units = doc["attribute_units"]
    assert units["diameter_m"] == {"unit": "m", "description": ATTRIBUTE_UNITS["diameter_m"][1]}
    assert doc["attribute_units"]["x_votes"]["unit"] == ""
    assert doc["primary_point"] == "cut" and doc["point_names"] == list(POINTS)
    assert doc["clusters"] == [{"id": 0, "members": [0, 2], "xyz_base": [0.55, 0.1, 1.0]}]
    assert doc["conventions"]["xyz"].startswith("metres")
    json.dumps(doc, allow_nan=False)


def test_legacy_properties_are_the_primary_points_columns():
    r = multi_point_result()
    np.testing.assert_array_equal(r.pick_xy, r.points_xy[:, 0])
    np.testing.assert_array_equal(r.pick_confidence, r.points_conf[:, 0])
    np.testing.assert_array_equal(r.depth_m, r.points_depth_m[:, 0])
    np.testing.assert_array_equal(r.xyz_camera, r.points_xyz_camera[:, 0])
    np.testing.assert_array_equal(r.xyz_base, r.points_xyz_base[:, 0])
    assert r.pick_xy.shape == (3, 2) and r.xyz_base.shape == (3, 3) and r.depth_m.shape == (3,)
    with pytest.raises(ValueError, match="read-only"):
        r.pick_xy[0, 0] = 1.0
    g = HarvestResult(**{**r.__dict__, "primary_point": "grasp_2"})
    np.testing.assert_array_equal(g.pick_xy, r.points_xy[:, 2])
    np.testing.assert_array_equal(g.xyz_camera, r.points_xyz_camera[:, 2])
    p = r.point("grasp_1")
    assert set(p) == {"xy", "confidence", "depth_m", "xyz_camera", "xyz_base"}
    np.testing.assert_array_equal(p["xy"], r.points_xy[:, 1])
    with pytest.raises(UnknownPointError, match=r"no point 'stalk'; its points are \['cut'"):
        r.point("stalk")
    assert isinstance(UnknownPointError("x"), KeyError | PickpointError)


def test_harvest_sequence_pickable_and_class_names():
    r = multi_point_result()
    assert r.harvest_sequence.tolist() == [2, 0] and r.pickable.tolist() == [True, False, True]
    assert r.class_names() == ["pickable", "non-pickable", "pickable"] and len(r) == 3


def test_empty_results_are_valid_and_round_trip():
    r = HarvestResult.empty(names={0: "pickable"}, frame_id="none")
    assert len(r) == 0 and r.harvest_sequence.size == 0 and r.point_names == ("cut",)
    back = HarvestResult.from_json(r.to_json())
    assert len(back) == 0 and back.frame_id == "none" and back.xyz_base.shape == (0, 3)
    e = HarvestResult.empty(
        POINTS, "grasp_1", attributes={"diameter_m": [], "x_k": np.zeros((0, 2))}
    )
    assert e.points_xy.shape == (0, 4, 2) and e.pick_xy.shape == (0, 2)
    doc = e.to_dict()
    assert HarvestResult.from_dict(doc).to_dict() == doc and doc["primary_point"] == "grasp_1"
    empty = HarvestResult.empty().to_dict()  # default names {} and pickable_ids (0,)
    assert HarvestResult.from_dict(empty).to_dict() == empty


def test_single_point_results_and_bytes_masks():
    r = single_point_result()
    assert r.point_names == ("cut",) and r.points_xy.shape == (3, 1, 2) and r.method == "starbl"
    np.testing.assert_array_equal(r.pick_xy, [[30, 12], [nan, nan], [220, 33]])
    masks = [{"size": [480, 640], "counts": RLE_0["counts"].encode()}, None, None]
    m = HarvestResult(**{**r.__dict__, "attributes": {"mask_rle": masks}})
    assert m.attributes["mask_rle"][0] == RLE_0  # pycocotools' bytes counts become text


def test_non_finite_numbers_are_written_null():
    r = HarvestResult(
        class_id=[0], confidence=[nan], xyxy=[[1, 2, np.inf, 4]], points_xy=[[[np.inf, 3]]],
        points_conf=[[np.inf]], points_depth_m=[[-np.inf]], points_xyz_camera=[[[np.inf, nan, 1]]],
        points_xyz_base=[[[nan] * 3]], distance_m=[np.inf], order=[-1], names={0: "pickable"},
        timings_ms={"model": np.inf}, attributes={"x_a": [np.inf]},
    )  # fmt: skip
    doc = json.loads(r.to_json(), parse_constant=pytest.fail)
    t = doc["targets"][0]
    assert t["confidence"] is None and t["xyxy"] == [1.0, 2.0, None, 4.0]
    assert t["points"]["cut"] == {"xy": [None, 3.0], "confidence": None, "depth_m": None,
                                  "xyz_camera": [None, None, 1.0], "xyz_base": None}  # fmt: skip
    assert doc["timings_ms"] == {"model": None} and t["attributes"] == {"x_a": None}
    assert HarvestResult.from_dict(doc).to_dict() == doc


# ---- v1 documents ------------------------------------------------------------------------------
def test_v1_documents_load_migrated():
    doc = v1_document()
    r = HarvestResult.from_dict(copy.deepcopy(doc))
    assert (r.point_names, r.primary_point, r.method) == (("cut",), "cut", "starbl")
    expect = single_point_result()
    _same(r, expect)
    np.testing.assert_array_equal(r.pick_xy, [[30, 12], [nan, nan], [220, 33]])
    assert r.depth_m[1] == np.float32(0.6) and r.dropped_out_of_range == 2
    assert r.to_dict() == expect.to_dict() and r.to_dict()["schema"] == SCHEMA
    assert HarvestResult.from_json(json.dumps(doc)).frame_id == "f1"
    doc["targets"][2]["pick_xy"] = [220, "x"]
    with pytest.raises(FileFormatError, match=r"targets\[2\]\.pick_xy\[1\] must be a finite"):
        HarvestResult.from_dict(doc)
    doc = v1_document()
    del doc["targets"][0]["depth_m"]
    with pytest.raises(FileFormatError, match=r"targets\[0\] has no field 'depth_m'"):
        HarvestResult.from_dict(doc)


@pytest.mark.parametrize("schema", ["pickpoint.harvest_result/0", "pickpoint.harvest_result/3",
                                    None, 2])  # fmt: skip
def test_unknown_schema_versions_are_refused(schema):
    doc = multi_point_result().to_dict()
    doc["schema"] = schema
    with pytest.raises(FileFormatError, match=rf"not a {SCHEMA} document .*reads {SCHEMA} and "
                                              rf"{SCHEMA_V1}"):  # fmt: skip
        HarvestResult.from_dict(doc)


# ---- validation in the constructor --------------------------------------------------------------
def _with(**changes):
    return lambda: HarvestResult(**{**multi_point_result().__dict__, **changes})


def _attrs(**changes):
    a = dict(multi_point_result().attributes)
    a.update(changes)
    return {k: v for k, v in a.items() if v is not None}


_RLE = {"size": [480, 640], "counts": "0"}
CONSTRUCTOR_BAD = {
    "xyxy shape": (_with(xyxy=np.zeros((3, 3))),
                   r"HarvestResult.xyxy must have shape \(N, 4\), got \(3, 3\)"),
    "rows": (_with(confidence=np.zeros(2)), "HarvestResult.confidence has 2 rows, expected 3"),
    "P vs names": (_with(point_names=("cut", "grasp_1")),
                   r"HarvestResult.points_xy must have shape \(N, 2, 2\), got \(3, 4, 2\)"),
    "dup names": (_with(point_names=("cut", "g", "g", "h")), "point_names has 'g' twice"),
    "bad name": (_with(point_names=("cut", "grasp 1", "g2", "g3")),
                 r"point_names\[1\] must be a name"),
    "no names": (_with(point_names=()), "must name at least one point"),
    "primary": (_with(primary_point="stalk"), "primary_point 'stalk' is not one of point_names"),
    "class id": (_with(class_id=[0, 5, 0]),
                 r"class_id\[1\] = 5 is not a key of names \(\[0, 1\]\)"),
    "class id float": (_with(class_id=[0, 1.5, 0]), r"class_id\[1\] must be an integer, got 1.5"),
    "confidence": (_with(confidence=[0.9, 1.5, 0.7]),
                   r"confidence\[1\] = 1.5 must be \[0.0, 1.0\]"),
    "point conf": (_with(points_conf=np.full((3, 4), 2.0)),
                   r"points_conf\[0, 'cut'\] = 2.0 must be \[0.0, 1.0\]"),
    "depth": (_with(points_depth_m=-np.ones((3, 4))),
              r"points_depth_m\[0, 'cut'\] = -1.0 must be >= 0"),
    "distance": (_with(distance_m=[0.5, -1, nan]), r"distance_m\[1\] = -1.0 must be >= 0"),
    "box": (_with(xyxy=[[10, 10, 5, 80], [0, 0, 1, 1], [0, 0, 1, 1]]), r"xyxy\[0\] = .* x0 <= x1"),
    "order": (_with(order=[0, -1, 0]), "order must number the ordered targets 0..k-1"),
    "order -2": (_with(order=[0, -2, 1]), r"order\[1\] must be in \[-1"),
    "f32": (_with(confidence=np.array([1e300, 0, 0])),
            r"confidence\[0\] = 1e\+300 is outside float32"),
    "counts": (_with(counts={"unripe": -1}), r"counts\['unripe'\] must be an integer in \[0"),
    "counts bool": (_with(counts={"unripe": True}), r"counts\['unripe'\] must be an integer"),
    "names": (_with(names={"0": "pickable"}), r"names key '0' must be an integer"),
    "image_size": (_with(image_size=(640,)), r"image_size must be \(width, height\)"),
    "method": (_with(method=3), "HarvestResult.method must be a string, got 3"),
    "attr unknown": (_with(attributes=_attrs(diameter=[1, 2, 3])),
                     r"attributes\['diameter'\]: unknown attribute; the known ones are .*'x_'"),
    "attr rows": (_with(attributes=_attrs(diameter_m=[0.1, 0.2])),
                  r"attributes\['diameter_m'\] must have shape \(3,\), got \(2,\)"),
    "attr 2d": (_with(attributes=_attrs(diameter_m=np.zeros((3, 2)))), r"must have shape \(3,\)"),
    "attr negative": (_with(attributes=_attrs(diameter_m=[0.1, -0.2, 0.1])),
                      r"attributes\['diameter_m'\]\[1\] = -0.2.* must be >= 0"),
    "attr text": (_with(attributes=_attrs(x_note=["a", "b", "c"])), "must hold numbers"),
    "ripeness": (_with(attributes=_attrs(ripeness=[0, 3, 1])),
                 r"attributes\['ripeness'\]\[1\] = 3 is out of range \[-1, 2\]"),
    "score": (_with(attributes=_attrs(pickable_score=[0.5, 1.5, 0.1])),
              r"\[1\] = 1.5 must be \[0.0, 1.0\]"),
    "mask size": (_with(attributes=_attrs(mask_rle=[{**_RLE, "size": [48, 64]}, None, None])),
                  r"mask_rle'\]\[0\].size \[48, 64\] is not the image's \[height, width\] "
                  r"\[480, 640\]"),
    "mask runs": (_with(attributes=_attrs(mask_rle=[{**_RLE, "counts": [5, 5]}, None, None])),
                  r"counts must add up to height x width = 307200, got 10"),
    "mask chars": (_with(attributes=_attrs(mask_rle=[{**_RLE, "counts": "~~"}, None, None])),
                   "compressed RLE string"),
    "mask count": (_with(attributes=_attrs(mask_rle=[None, None])),
                   "one RLE dict or None per target"),
    "cluster member": (_with(clusters=[{"id": 0, "members": [0, 7]}]),
                       r"clusters\[0\].members\[1\] must be an integer in \[0, 2\], got 7"),
    "cluster twice": (_with(clusters=[{"id": 0, "members": [0, 2]}, {"id": 1, "members": [2]}],
                            attributes=_attrs(cluster_id=None)),
                      r"clusters\[1\].members\[0\]: target 2 is already in cluster 0"),
    "cluster id dup": (_with(clusters=[{"id": 0, "members": [0]}, {"id": 0, "members": [2]}]),
                       r"clusters\[1\].id 0 is used by an earlier cluster"),
    "cluster key": (_with(clusters=[{"id": 0, "members": [0, 2], "centre": [1, 2, 3]}]),
                    r"unknown field\(s\) \['centre'\]"),
    "cluster_id": (_with(attributes=_attrs(cluster_id=[0, 0, 0])),
                   r"attributes\['cluster_id'\]\[1\] = 0 disagrees with clusters \(target 1 is "
                   "in no"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(CONSTRUCTOR_BAD))
def test_constructor_refuses_inconsistent_results_naming_field_and_target(case):
    make, expected = CONSTRUCTOR_BAD[case]
    with pytest.raises(ShapeError, match=expected):
        make()


def test_unknown_attributes_need_the_x_prefix():
    r = multi_point_result()
    ok = HarvestResult(**{**r.__dict__, "attributes": {"x_leaf_cover": [0.1, 0.5, 0.0]}})
    assert ok.to_dict()["attribute_units"]["x_leaf_cover"]["description"].startswith("user")
    for name in ("leaf_cover", "x_", "X_leaf", "x_leaf cover"):
        with pytest.raises(ShapeError, match="unknown attribute"):
            HarvestResult(**{**r.__dict__, "attributes": {name: [0, 0, 0]}})
    assert {"ripeness", "diameter_m", "gripper_opening_m", "cluster_id", "pickable_score",
            "mask_rle"} <= set(ATTRIBUTE_UNITS)  # fmt: skip
    assert ATTRIBUTE_UNITS["diameter_m"][0] == ATTRIBUTE_UNITS["gripper_opening_m"][0] == "m"


# ---- validation on load ---------------------------------------------------------------------
def _doc():
    return multi_point_result().to_dict()


def _set(path, value):
    """A mutation of the valid document: set ``doc[path...]`` to ``value`` (``...`` deletes)."""

    def apply(doc):
        node = doc
        for key in path[:-1]:
            node = node[key]
        if value is ...:
            del node[path[-1]]
        else:
            node[path[-1]] = value
        return doc

    return apply


T, P = "targets", "points"
BAD = {
    "class_id float": (_set((T, 1, "class_id"), 1.7),
                       "targets[1].class_id must be an integer in [0, 2147483647], got 1.7"),
    "class_id text": (_set((T, 0, "class_id"), "3"),
                      "targets[0].class_id must be an integer in [0, 2147483647], got '3' (str)"),
    "class_id bool": (_set((T, 0, "class_id"), True), "targets[0].class_id must be an integer"),
    "class_id unknown": (_set((T, 2, "class_id"), 99),
                         "targets[2].class_id 99 is not a key of names ([0, 1])"),
    "order float": (_set((T, 0, "order"), 0.5), "targets[0].order must be an integer"),
    "order gap": (_set((T, 0, "order"), 3), "order must number the ordered targets 0..k-1"),
    "targets mapping": (_set((T,), {"a": 1}), "targets must be a list of targets, got"),
    "target not mapping": (_set((T, 0), 5), "targets[0] must be a mapping"),
    "xyxy strings": (_set((T, 0, "xyxy"), ["a", "b", "c", "d"]),
                     "targets[0].xyxy[0] must be a finite number or null (float32 range), got 'a'"),
    "xyxy short": (_set((T, 1, "xyxy"), [1, 2, 3]),
                   "targets[1].xyxy must be a list of 4 numbers (null for missing)"),
    "xyxy inverted": (_set((T, 1, "xyxy"), [9, 2, 3, 4]), "targets[1].xyxy must be [x0, y0, x1, "
                      "y1] with x0 <= x1"),
    "confidence list": (_set((T, 0, "confidence"), [0.9]),
                        "targets[0].confidence must be a finite number in [0, 1] or null"),
    "confidence huge": (_set((T, 0, "confidence"), 1e300), "targets[0].confidence must be a finite "
                        "number in [0, 1] or null (float32 range)"),
    "confidence 1.5": (_set((T, 0, "confidence"), 1.5), "targets[0].confidence must be a finite "
                       "number in [0, 1]"),
    "distance negative": (_set((T, 2, "distance_m"), -0.5), "targets[2].distance_m must be a "
                          "finite number >= 0 or null"),
    "missing field": (_set((T, 2, "xyxy"), ...), "targets[2] has no field 'xyxy'"),
    "unknown target field": (_set((T, 2, "pick_xy"), [1, 2]),
                             "targets[2] has unknown field(s) ['pick_xy']"),
    "class_name wrong": (_set((T, 0, "class_name"), "non-pickable"),
                         "targets[0].class_name must be 'pickable' (names[0])"),
    "pickable wrong": (_set((T, 1, "pickable"), True), "targets[1].pickable must be False"),
    "points list": (_set((T, 0, P), []), "targets[0].points must be a mapping of point name"),
    "point missing": (_set((T, 0, P, "grasp_2"), ...),
                      "targets[0].points has no point 'grasp_2' (point_names ['cut', "),
    "point unknown": (_set((T, 0, P, "stalk"), {}), "targets[0].points['stalk'] is not one of "
                      "point_names"),
    "point null": (_set((T, 1, P, "cut"), None), "targets[1].points['cut'] must be a mapping with "
                   "xy, confidence, depth_m, xyz_camera, xyz_base, got None"),
    "point field": (_set((T, 0, P, "cut", "depth_m"), ...),
                    "targets[0].points['cut'] has no field 'depth_m'"),
    "point extra": (_set((T, 0, P, "cut", "u"), 3), "targets[0].points['cut'] has unknown field"),
    "xy three": (_set((T, 0, P, "grasp_1", "xy"), [1, 2, 3]),
                 "targets[0].points['grasp_1'].xy must be null or a list of 2 numbers"),
    "xy text": (_set((T, 2, P, "grasp_3", "xy"), [1, "2"]),
                "targets[2].points['grasp_3'].xy[1] must be a finite number or null"),
    "xyz scalar": (_set((T, 0, P, "cut", "xyz_camera"), 0.5),
                   "targets[0].points['cut'].xyz_camera must be null or a list of 3 numbers"),
    "point conf": (_set((T, 2, P, "grasp_2", "confidence"), 7),
                   "targets[2].points['grasp_2'].confidence must be a finite number in [0, 1]"),
    "point depth": (_set((T, 2, P, "grasp_2", "depth_m"), -1),
                    "targets[2].points['grasp_2'].depth_m must be a finite number >= 0"),
    "point_names missing": (_set(("point_names",), ...), "missing field 'point_names'"),
    "point_names dup": (_set(("point_names",), ["cut", "cut", "grasp_2", "grasp_3"]),
                        "point_names has 'cut' twice"),
    "point_names type": (_set(("point_names",), "cut"), "point_names must be a non-empty list"),
    "point_names bad": (_set(("point_names", 1), "grasp-1"), "point_names[1] must be a name"),
    "primary": (_set(("primary_point",), "stalk"), "primary_point must be one of point_names"),
    "attributes list": (_set((T, 0, "attributes"), [1]), "targets[0].attributes must be a mapping"),
    "attribute missing": (_set((T, 1, "attributes", "diameter_m"), ...),
                          "targets[1].attributes has no 'diameter_m' (declared in "
                          "attribute_units)"),
    "attribute undeclared": (_set((T, 1, "attributes", "x_new"), 1),
                             "targets[1].attributes['x_new'] is not declared in attribute_units"),
    "attribute unknown": (_set((T, 1, "attributes", "diameter"), 1),
                          "targets[1].attributes: unknown attribute 'diameter'; the known ones"),
    "ripeness text": (_set((T, 0, "attributes", "ripeness"), "red"),
                      "targets[0].attributes['ripeness'] must be an integer in [-1, 2]"),
    "ripeness range": (_set((T, 0, "attributes", "ripeness"), 3),
                       "targets[0].attributes['ripeness'] must be an integer in [-1, 2], got 3"),
    "diameter neg": (_set((T, 0, "attributes", "diameter_m"), -0.01),
                     "targets[0].attributes['diameter_m'] must be a finite number >= 0.0 or null"),
    "extension text": (_set((T, 0, "attributes", "x_stalk_angle_deg"), "12"),
                       "targets[0].attributes['x_stalk_angle_deg'] must be a finite number"),
    "extension shape": (_set((T, 1, "attributes", "x_votes"), 0),
                        "targets[*].attributes['x_votes'] must have the same shape for every "
                        "target"),
    "mask bad": (_set((T, 0, "attributes", "mask_rle"), {"size": [480, 640]}),
                 "targets[0].attributes['mask_rle'] must be a COCO RLE"),
    "mask size": (_set((T, 2, "attributes", "mask_rle", "size"), [480, 64]),
                  "targets[2].attributes['mask_rle'].size [480, 64] is not the image's"),
    "units unit": (_set(("attribute_units", "diameter_m", "unit"), "mm"),
                   "attribute_units['diameter_m'].unit must be 'm', got 'mm'"),
    "units entry": (_set(("attribute_units", "diameter_m"), "m"),
                    "attribute_units['diameter_m'] must be {'unit': text, 'description': text}"),
    "units unknown": (_set(("attribute_units", "size"), {"unit": "", "description": ""}),
                      "attribute_units['size']: unknown attribute 'size'"),
    "units list": (_set(("attribute_units",), []), "attribute_units must be a mapping"),
    "names list": (_set(("names",), ["pickable"]),
                   "names must be a mapping of class id to class name, got ['pickable'] (list)"),
    "names key": (_set(("names",), {"zero": "pickable"}), "names key 'zero' must be an integer"),
    "names value": (_set(("names",), {"0": 5, "1": "x"}), "names['0'] must be a class name"),
    "names missing": (_set(("names",), ...), "missing field 'names'"),
    "targets missing": (_set((T,), ...), "missing field 'targets'"),
    "unknown field": (_set(("extra",), 1), "unknown field(s) ['extra'] (user data belongs in "
                      "targets[*].attributes under an 'x_' name)"),
    "image_size 3": (_set(("image_size",), [640, 480, 3]), "image_size must be [width, height]"),
    "image_size text": (_set(("image_size",), ["640", 480]), "image_size[0] must be an integer"),
    "image_size negative": (_set(("image_size",), [-1, 480]), "image_size[0] must be an integer"),
    "pickable_ids": (_set(("pickable_ids",), 0), "pickable_ids must be a list of class ids"),
    "frame_id": (_set(("frame_id",), 7), "frame_id must be a string, got 7 (int)"),
    "method": (_set(("method",), None), "method must be a string, got None"),
    "timings": (_set(("timings_ms",), [1]), "timings_ms must be a mapping"),
    "timing text": (_set(("timings_ms", "model"), "fast"), "timings_ms['model'] must be a finite "
                    "number"),
    "dropped": (_set(("dropped_out_of_range",), 1.5), "dropped_out_of_range must be an integer"),
    "counts negative": (_set(("counts", "unripe"), -3),
                        "counts['unripe'] must be an integer in [0"),
    "counts list": (_set(("counts",), [3]), "counts must be a mapping of name to count"),
    "ripeness_names": (_set(("ripeness_names",), ["green", 1]), "ripeness_names[1] must be a "
                       "string"),
    "clusters mapping": (_set(("clusters",), {"id": 0}), "clusters must be a list of clusters"),
    "cluster member": (_set(("clusters", 0, "members", 1), 3),
                       "clusters[0].members[1] must be an integer in [0, 2], got 3"),
    "cluster no members": (_set(("clusters", 0, "members"), ...),
                           "clusters[0] must be a mapping with 'id' and 'members'"),
    "cluster xyz": (_set(("clusters", 0, "xyz_base"), [1, 2]), "clusters[0].xyz_base must be [x, "
                    "y, z] metres"),
    "cluster_id mismatch": (_set((T, 1, "attributes", "cluster_id"), 0),
                            "targets[1].attributes['cluster_id'] = 0 disagrees with clusters"),
    "conventions": (_set(("conventions",), {"xy": 1}), "conventions must be a mapping of name to "
                    "text"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD))
def test_wrong_documents_are_refused_naming_field_and_target(case):
    mutate, expected = BAD[case]
    with pytest.raises(FileFormatError) as info:
        HarvestResult.from_dict(mutate(_doc()))
    assert str(info.value).startswith("harvest result: ") and expected in str(info.value)


def test_documents_without_optional_fields_load():
    doc = _doc()
    optional = (
        "frame_id",
        "model",
        "method",
        "ripeness_names",
        "counts",
        "clusters",
        "dropped_out_of_range",
        "timings_ms",
        "attribute_units",
        "conventions",
    )
    for key in optional:
        doc.pop(key)
    for t in doc["targets"]:
        t.pop("class_name"), t.pop("pickable")
        t["attributes"] = {"diameter_m": t["attributes"]["diameter_m"]}  # cluster_id needs clusters
    r = HarvestResult.from_dict(doc)
    assert r.method == "starbl" and r.counts == {} and list(r.attributes) == ["diameter_m"]
    assert r.attributes["diameter_m"].dtype == np.float32


def test_from_json_names_the_file_and_refuses_nan_tokens(tmp_path):
    doc = _doc()
    doc["targets"][1]["class_id"] = 1.7
    (tmp_path / "r.json").write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=r"r\.json: harvest result: targets\[1\]\.class_id"):
        HarvestResult.from_json(tmp_path / "r.json")
    text = multi_point_result().to_json().replace(": null", ": NaN", 1)
    with pytest.raises(FileFormatError, match="non-standard JSON constant NaN"):
        HarvestResult.from_json(text)
    with pytest.raises(FileFormatError, match=r"not a pickpoint.harvest_result/2 document"):
        HarvestResult.from_json("[1, 2]")
    with pytest.raises(FileFormatError):
        HarvestResult.from_json("{broken")


# ---- adapters, overlay, scoring -----------------------------------------------------------------
def test_to_supervision_gives_every_named_point_as_keypoints():
    pytest.importorskip("supervision")
    r = multi_point_result()
    det, kp = r.to_supervision()
    assert len(det) == 3 and kp.xy.shape == (3, 4, 2)
    np.testing.assert_array_equal(kp.xy, r.points_xy)
    np.testing.assert_array_equal(kp.keypoint_confidence, r.points_conf)
    assert det.data["diameter_m"].shape == (3,) and "mask_rle" not in det.data


def _image():
    return (np.arange(240 * 320 * 3) % 251).astype(np.uint8).reshape(240, 320, 3)


def test_overlay_of_a_single_point_result_is_unchanged():
    # sha256 of the overlay drawn by the one-point renderer (before named points) for this input
    out = draw_result(_image(), single_point_result())
    digest = hashlib.sha256(out.tobytes()).hexdigest()
    assert digest == "9daf47a3900ef08f03e9999aede6739fdfc63a61a78c962668046f3ee6f9a184"


def test_overlay_draws_other_points_and_clusters():
    img = _image()
    single = draw_result(img, single_point_result())
    multi = draw_result(img, multi_point_result())
    assert multi.shape == img.shape and multi.dtype == np.uint8
    changed = np.any(multi != single, axis=2)
    for u, v in ((20, 40), (40, 40), (210, 60), (230, 60), (220, 90)):  # the grasp points
        assert changed[v - 1 : v + 2, u - 1 : u + 2].any(), (u, v)
    hub = (125, 55)  # the mean of the box centres of targets 0 and 2 (the cluster)
    assert changed[hub[1] - 2 : hub[1] + 3, hub[0] - 2 : hub[0] + 3].all()
    with pytest.raises(ShapeError, match="RGB image"):
        draw_result(img[..., 0], single_point_result())


def test_scoring_uses_the_primary_point_only():
    gt = Instances(np.array([[10, 10, 50, 80], [200, 30, 240, 100]], float), np.array([0, 0]),
                   None, np.array([[[33, 16]], [[220, 33]]], float), np.ones((2, 1), bool),
                   np.array([[[0.1, -0.2, 0.553]], [[0.2, -0.2, 0.5]]]))  # fmt: skip
    one = score_results([single_point_result()], [gt])
    assert one.pickable_precision == 1.0 and one.pickable_recall == 1.0
    np.testing.assert_allclose(sorted(one.error_px), [0.0, 5.0])  # 3-4-5 px
    np.testing.assert_allclose(sorted(one.error_mm), [0.0, 3.0], atol=1e-9)
    many = score_results([multi_point_result()], [gt])  # grasp points: same numbers
    for name in ("pickable_precision", "pickable_recall", "precision", "recall"):
        assert getattr(many, name) == getattr(one, name)
    np.testing.assert_array_equal(many.error_px, one.error_px)
    inst = result_instances(multi_point_result())
    assert inst.keypoints.shape == (3, 1, 2) and inst.keypoints.flags.writeable
