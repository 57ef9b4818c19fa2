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
