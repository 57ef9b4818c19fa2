"""``pickpoint obstacles scene | watch | evaluate`` (seed 002 §2.2.1; docs/obstacles.md)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from pickpoint.cli import main

_SEVERITY = {"go": 0, "slow": 1, "stop": 2}


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """12 frames of one aisle driven through at 0.5 m/s, 10 frames/s, with their truth."""
    folder = tmp_path_factory.mktemp("aisle") / "drive"
    assert main(["obstacles", "scene", "--out", str(folder), "--frames", "12", "--sequence",
                 "--seed", "0"]) == 0  # fmt: skip
    return folder


def test_scene_writes_frames_a_source_reads_and_their_truth(drive):
    from pickpoint.rgbd.sources import open_source

    items = list(open_source(drive))
    assert [i.frame_id for i in items] == [f"aisle_{k:04d}" for k in range(12)]
    frame = items[0].load()
    assert frame.color.shape == (480, 640, 3) and frame.depth.dtype == np.uint16
    truth = json.loads((drive / "aisle_0000_truth.json").read_text())
    assert truth["command"] in _SEVERITY and truth["objects"]
    # the drive: every object comes 5 cm closer per frame
    first = json.loads((drive / "aisle_0000_truth.json").read_text())["objects"][0]
    last = json.loads((drive / "aisle_0011_truth.json").read_text())["objects"][0]
    assert last["distance_m"] == pytest.approx(first["distance_m"] - 11 * 0.05, abs=1e-6)


def test_watch_is_never_less_safe_than_the_truth(drive, tmp_path, capsys):
    code = main(["obstacles", "watch", str(drive), "--config", str(drive / "obstacles.yaml"),
                 "--out", str(tmp_path)])  # fmt: skip
    assert code == 0
    lines = (tmp_path / "decisions.jsonl").read_text().splitlines()
    assert len(lines) == 12
    agree = 0
    for k, line in enumerate(lines):
        rec = json.loads(line)
        truth = json.loads((drive / f"aisle_{k:04d}_truth.json").read_text())
        counted = [o["distance_m"] for o in truth["objects"] if o["expected_zone"] != "none"]
        # ToF range noise is ~1 % (2 cm at 2 m): within 5 cm of a zone boundary either zone is
        # a correct reading; elsewhere the monitor is never less safe than the truth
        near_edge = any(abs(d - b) < 0.05 for d in counted for b in (1.0, 2.0))
        if not near_edge:
            assert _SEVERITY[rec["command"]] >= _SEVERITY[truth["command"]], (k, rec)
        agree += rec["command"] == truth["command"]
    assert agree >= 11
    assert "aisle_0011:" in capsys.readouterr().out


def test_watch_reports_a_blind_sensor_as_stop(drive, tmp_path):
    folder = tmp_path / "blind"
    folder.mkdir()
    for name in ("aisle_0000_color.png", "rig.yaml"):
        (folder / name).write_bytes((drive / name).read_bytes())
    cv2.imwrite(str(folder / "aisle_0000_depth.png"), np.zeros((480, 640), np.uint16))
    assert main(["obstacles", "watch", str(folder), "--out", str(tmp_path / "w")]) == 0
    rec = json.loads((tmp_path / "w" / "decisions.jsonl").read_text())
    assert rec["command"] == "stop" and rec["blind"] and "sensor blind" in rec["reason"]


def test_watch_refuses_frames_without_depth(drive, tmp_path, capsys):
    image = tmp_path / "only_color.png"
    image.write_bytes((drive / "aisle_0000_color.png").read_bytes())
    assert main(["obstacles", "watch", str(image), "--rig", str(drive / "rig.yaml")]) == 2
    assert "the obstacle monitor needs depth" in capsys.readouterr().err


def test_evaluate_writes_the_report(tmp_path):
    assert main(["obstacles", "evaluate", "--out", str(tmp_path), "--frames", "6"]) == 0
    data = json.loads((tmp_path / "records.json").read_text())
    assert data["n_frames"] == 6
    assert (tmp_path / "table.md").read_text().startswith("#")
    assert (tmp_path / "command.txt").read_text().split() == [
        "pickpoint", "obstacles", "evaluate", "--out", str(tmp_path), "--frames", "6", "--seed",
        "0"]  # fmt: skip


def test_evaluate_and_scene_refuse_zero_frames(tmp_path, capsys):
    assert main(["obstacles", "evaluate", "--out", str(tmp_path), "--frames", "0"]) == 2
    assert "--frames >= 1" in capsys.readouterr().err
    assert main(["obstacles", "scene", "--out", str(tmp_path / "s"), "--frames", "0"]) == 2
