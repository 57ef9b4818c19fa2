"""End to end with the shipped default model on held-out synthetic frames (issue 6 §5).

The bars are the numbers the shipped model reaches on this small set (docs/model-card.md has
the 100-frame evaluation); a regression in the pipeline, the encoder or the weights breaks them.
"""

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.data.synth import SceneGenerator
from pickpoint.pipeline import HarvestPerception, HarvestResult, default_weights
from pickpoint.pipeline.evaluate import score_results, synth_ground_truth

# Held-out generator seed (training used seed 0) and the bars on its first frames.
HELDOUT_SEED, N_FRAMES = 1, 12
MIN_PRECISION, MIN_RECALL, MAX_MEDIAN_MM = 0.9, 0.9, 10.0


@pytest.fixture(scope="module")
def heldout():
    gen = SceneGenerator(seed=HELDOUT_SEED)
    perceive = HarvestPerception("default")
    frames = [gen.frame(i) for i in range(N_FRAMES)]
    results = [perceive(f.rgbd_frame()) for f in frames]
    return frames, results


def test_shipped_weights_are_small_and_load():
    path = default_weights()
    assert path.stat().st_size <= 8e6


@pytest.mark.slow
def test_accuracy_bars_on_heldout_frames(heldout):
    frames, results = heldout
    score = score_results(results, [synth_ground_truth(f) for f in frames])
    assert score.pickable_precision >= MIN_PRECISION
    assert score.pickable_recall >= MIN_RECALL
    assert score.median_mm <= MAX_MEDIAN_MM
    assert score.error_mm.size >= 10


@pytest.mark.slow
def test_3d_points_match_generator_ground_truth(heldout):
    frames, results = heldout
    for f, r in zip(frames, results, strict=True):
        # No hand-eye given: the base frame is the camera frame.
        np.testing.assert_array_equal(r.xyz_base, r.xyz_camera)
        gt = synth_ground_truth(f)
        ordered = r.harvest_sequence
        if ordered.size == 0 or not gt.keypoint_visible.any():
            continue
        # The first target to pick is a real pickable bunch: within 25 mm of a true point.
        first = r.xyz_camera[ordered[0]]
        d = np.linalg.norm(gt.keypoints_3d[gt.keypoint_visible[:, 0], 0] - first, axis=1)
        assert d.min() < 0.025
        # Harvest order is nearest first and every target lies in the working distance.
        dist = r.distance_m[ordered]
        assert np.all(np.diff(dist) >= 0)
        z = r.depth_m[np.isfinite(r.depth_m)]
        assert np.all((z >= 0.3) & (z <= 1.0))


@pytest.mark.slow
def test_demo_command(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--frames", "2"]) == 0
    out = capsys.readouterr().out
    assert "pickable precision" in out and "mm" in out
    assert (tmp_path / "results.jsonl").read_text().count("\n") == 2
    res = HarvestResult.from_json(tmp_path / "synth_s2026_000000.json")
    assert res.model == "starbl-yolo-synth"
    assert (tmp_path / "synth_s2026_000000.png").is_file()
    assert (tmp_path / "core" / "normal_angle.png").is_file()
