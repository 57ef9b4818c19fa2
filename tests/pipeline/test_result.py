import json

import numpy as np
import pytest

from pickpoint.errors import FileFormatError, ShapeError
from pickpoint.pipeline import SCHEMA, HarvestResult


def _result():
    nan = np.nan
    return HarvestResult(
        class_id=[0, 1, 0],
        confidence=[0.9, 0.8, 0.7],
        xyxy=[[10, 10, 50, 80], [100, 20, 160, 90], [200, 30, 240, 100]],
        pick_xy=[[30, 12], [nan, nan], [220, 33]],
        pick_confidence=[0.95, nan, 0.9],
        depth_m=[0.55, 0.6, 0.5],
        xyz_camera=[[0.1, -0.2, 0.55], [nan, nan, nan], [0.2, -0.2, 0.5]],
        xyz_base=[[0.5, 0.1, 1.0], [nan, nan, nan], [0.6, 0.1, 1.0]],
        distance_m=[0.59, nan, 0.57],
        order=[1, -1, 0],
        names={0: "pickable", 1: "non-pickable"},
        frame_id="f1",
        model="starbl-yolo-synth",
        image_size=(640, 480),
        dropped_out_of_range=2,
        timings_ms={"model": 12.5},
    )


def test_json_round_trip_keeps_every_field(tmp_path):
    r = _result()
    back = HarvestResult.from_json(r.to_json(tmp_path / "r.json"))
    assert back.frame_id == "f1" and back.dropped_out_of_range == 2 and back.names == r.names
    for name in ("class_id", "confidence", "xyxy", "pick_xy", "pick_confidence", "depth_m",
                 "xyz_camera", "xyz_base", "distance_m", "order"):  # fmt: skip
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["schema"] == SCHEMA and doc["targets"][1]["pick_xy"] == [None, None]
    assert doc["targets"][1]["pickable"] is False


def test_harvest_sequence_and_pickable():
    r = _result()
    assert r.harvest_sequence.tolist() == [2, 0]
    assert r.pickable.tolist() == [True, False, True]


def test_empty_result_is_valid_and_round_trips():
    r = HarvestResult.empty(names={0: "pickable"}, frame_id="none")
    assert len(r) == 0 and r.harvest_sequence.size == 0
    back = HarvestResult.from_json(r.to_json())
    assert len(back) == 0 and back.frame_id == "none" and back.xyz_base.shape == (0, 3)


def test_validation_errors():
    good = _result()
    with pytest.raises(ShapeError, match="xyxy"):
        HarvestResult(**{**good.__dict__, "xyxy": np.zeros((3, 3))})
    with pytest.raises(ShapeError, match="rows"):
        HarvestResult(**{**good.__dict__, "confidence": np.zeros(2)})
    with pytest.raises(ShapeError, match="order"):
        HarvestResult(**{**good.__dict__, "order": np.array([0, -1, 0])})
    with pytest.raises(FileFormatError, match="schema"):
        HarvestResult.from_dict({"schema": "pickpoint.harvest_result/0"})
    with pytest.raises(FileFormatError):
        HarvestResult.from_json("{broken")


# ---- validation on load ---------------------------------------------------------------------
def _doc():
    return _result().to_dict()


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


BAD = {
    "class_id float": (_set(("targets", 1, "class_id"), 1.7),
                       "targets[1].class_id must be an integer in [0, 2147483647], got 1.7"),
    "class_id text": (_set(("targets", 0, "class_id"), "3"),
                      "targets[0].class_id must be an integer in [0, 2147483647], got '3' (str)"),
    "class_id bool": (_set(("targets", 0, "class_id"), True), "targets[0].class_id must be an "
                      "integer"),
    "class_id unknown": (_set(("targets", 2, "class_id"), 99),
                         "targets[2].class_id 99 is not a key of names ([0, 1])"),
    "order float": (_set(("targets", 0, "order"), 0.5), "targets[0].order must be an integer"),
    "order gap": (_set(("targets", 0, "order"), 3), "order must number the ordered targets 0..k-1"),
    "targets mapping": (_set(("targets",), {"a": 1}), "targets must be a list of targets, got"),
    "target not mapping": (_set(("targets", 0), 5), "targets[0] must be a mapping"),
    "xyxy strings": (_set(("targets", 0, "xyxy"), ["a", "b", "c", "d"]),
                     "targets[0].xyxy[0] must be a finite number or null (float32 range), got 'a'"),
    "xyxy short": (_set(("targets", 1, "xyxy"), [1, 2, 3]),
                   "targets[1].xyxy must be a list of 4 numbers (null for missing)"),
    "xyz scalar": (_set(("targets", 0, "xyz_camera"), 0.5), "targets[0].xyz_camera must be a list "
                   "of 3 numbers"),
    "confidence list": (_set(("targets", 0, "confidence"), [0.9]),
                        "targets[0].confidence must be a finite number or null"),
    "confidence huge": (_set(("targets", 0, "confidence"), 1e300),
                        "targets[0].confidence must be a finite number or null (float32 range)"),
    "missing field": (_set(("targets", 2, "xyxy"), ...), "targets[2] has no field 'xyxy'"),
    "class_name wrong": (_set(("targets", 0, "class_name"), "non-pickable"),
                         "targets[0].class_name must be 'pickable' (names[0])"),
    "pickable wrong": (_set(("targets", 1, "pickable"), True), "targets[1].pickable must be False"),
    "names list": (_set(("names",), ["pickable"]),
                   "names must be a mapping of class id to class name, got ['pickable'] (list)"),
    "names key": (_set(("names",), {"zero": "pickable"}), "names key 'zero' must be an integer"),
    "names value": (_set(("names",), {"0": 5, "1": "x"}), "names['0'] must be a class name"),
    "names missing": (_set(("names",), ...), "missing field 'names'"),
    "targets missing": (_set(("targets",), ...), "missing field 'targets'"),
    "image_size 3": (_set(("image_size",), [640, 480, 3]), "image_size must be [width, height]"),
    "image_size text": (_set(("image_size",), ["640", 480]), "image_size[0] must be an integer"),
    "image_size negative": (_set(("image_size",), [-1, 480]), "image_size[0] must be an integer"),
    "pickable_ids": (_set(("pickable_ids",), 0), "pickable_ids must be a list of class ids"),
    "frame_id": (_set(("frame_id",), 7), "frame_id must be a string, got 7 (int)"),
    "timings": (_set(("timings_ms",), [1]), "timings_ms must be a mapping"),
    "timing text": (_set(("timings_ms", "model"), "fast"), "timings_ms['model'] must be a finite "
                    "number"),
    "dropped": (_set(("dropped_out_of_range",), 1.5), "dropped_out_of_range must be an integer"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD))
def test_wrong_documents_are_refused_naming_field_and_target(case):
    mutate, expected = BAD[case]
    with pytest.raises(FileFormatError) as info:
        HarvestResult.from_dict(mutate(_doc()))
    assert str(info.value).startswith("harvest result: ") and expected in str(info.value)


def test_from_json_names_the_file_and_refuses_nan_tokens(tmp_path):
    doc = _doc()
    doc["targets"][1]["class_id"] = 1.7
    (tmp_path / "r.json").write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=r"r\.json: harvest result: targets\[1\]\.class_id"):
        HarvestResult.from_json(tmp_path / "r.json")
    text = _result().to_json().replace("null", "NaN", 1)
    with pytest.raises(FileFormatError, match="non-standard JSON constant NaN"):
        HarvestResult.from_json(text)
    with pytest.raises(FileFormatError, match=r"not a pickpoint.harvest_result/1 document"):
        HarvestResult.from_json("[1, 2]")


def test_to_dict_from_dict_round_trip_is_exact():
    doc = _doc()
    assert HarvestResult.from_dict(json.loads(json.dumps(doc))).to_dict() == doc
    empty = HarvestResult.empty().to_dict()  # default names {} and pickable_ids (0,)
    assert HarvestResult.from_dict(empty).to_dict() == empty
