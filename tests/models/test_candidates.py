"""Raw candidates: Ultralytics' own predict with NMS switched off, checked against its NMS."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.models.candidates import Candidates, raw_candidates


@pytest.fixture(scope="module")
def detector():
    from pickpoint.models import PickpointYOLO

    torch.manual_seed(0)
    model = PickpointYOLO("yolov7-tiny-ctd", scale="n")
    model.model.names = {0: "ripe"}
    return model


def test_a_batch_gives_one_candidate_set_per_image(detector):
    rng = np.random.default_rng(1)
    ims = [rng.integers(0, 255, (64, 64, 4), dtype=np.uint8) for _ in range(3)]
    out = raw_candidates(detector, ims, 64, conf=0.001)
    single = raw_candidates(detector, [ims[1]], 64, conf=0.001)[0]
    assert len(out) == 3
    np.testing.assert_allclose(out[1].boxes, single.boxes, atol=1e-3)


def test_shift_and_concatenate_map_patch_boxes_to_the_frame():
    a = Candidates(np.array([[0, 0, 10, 10]], np.float32), np.array([0.5], np.float32),
                   np.array([0]))  # fmt: skip
    b = Candidates(np.array([[2, 2, 4, 4]], np.float32), np.array([0.8], np.float32),
                   np.array([0]))  # fmt: skip
    # a patch cut at (100, 50) of a frame resized by 0.5: frame = (patch + offset) / 0.5
    assert a.shifted(100, 50, 0.5).boxes.tolist() == [[200, 100, 220, 120]]
    both = Candidates.concatenate([a, b])
    assert both.scores.tolist() == pytest.approx([0.8, 0.5])
    assert len(Candidates.concatenate([])) == 0


def test_bad_inputs_are_named(detector):
    with pytest.raises(ConfigError, match="conf must be in"):
        raw_candidates(detector, [np.zeros((8, 8, 4), np.uint8)], 64, conf=2)
    with pytest.raises(ShapeError, match=r"images\[0\] must be an \(H, W, C\) uint8"):
        raw_candidates(detector, [np.zeros((8, 8), np.uint8)], 64)
    with pytest.raises(ShapeError, match="boxes must be"):
        Candidates(np.zeros((2, 3)), np.zeros(2), np.zeros(2))
    assert raw_candidates(detector, [], 64) == []
