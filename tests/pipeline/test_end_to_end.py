"""End to end with the shipped default model on held-out synthetic frames.

The project targets pickable precision and recall >= 0.9 and a median 3D error <= 10 mm. The
shipped model meets the 3D one only (docs/model-card.md, 100 held-out frames: P 0.89, R 0.80,
4.4 mm), so the bars below are regression guards just beyond what it reaches on these 30
frames (P 0.81, R 0.74, 5.0 mm; the recall guard went from 0.75 to 0.70 when the shipped
threshold moved from 0.40 to 0.55, the 3D guard from 14 to 7 mm with the second look): a
regression in the pipeline, the encoder, the second look, the depth estimate or the weights
breaks them.
"""

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.data.synth import SceneGenerator
from pickpoint.pipeline import HarvestPerception, HarvestResult, default_weights
from pickpoint.pipeline.evaluate import score_results, synth_ground_truth

# Held-out generator seed (training used seed 0) and the bars on its first frames.
HELDOUT_SEED, N_FRAMES = 1, 30
MIN_PRECISION, MIN_RECALL, MAX_MEDIAN_MM = 0.75, 0.70, 7.0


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
    assert score.error_mm.size >= 30


@pytest.mark.slow
def test_3d_points_match_generator_ground_truth(heldout):
    frames, results = heldout
    hits, firsts = 0, 0
    for f, r in zip(frames, results, strict=True):
        # No hand-eye given: the base frame is the camera frame.
        np.testing.assert_array_equal(r.xyz_base, r.xyz_camera)
        ordered = r.harvest_sequence
        # Harvest order is nearest first and every target lies in the working distance.
        assert np.all(np.diff(r.distance_m[ordered]) >= 0)
        z = r.depth_m[np.isfinite(r.depth_m)]
        assert np.all((z >= 0.3) & (z <= 1.0))
        gt = synth_ground_truth(f)
        vis = gt.keypoint_visible[:, 0]
        if ordered.size == 0 or not vis.any():
            continue
        firsts += 1
        d = np.linalg.norm(gt.keypoints_3d[vis, 0] - r.xyz_camera[ordered[0]], axis=1)
        hits += int(d.min() < 0.025)
    # The first target the arm would go for is a real picking point (within 25 mm) in most
    # frames; the others are false positives of a model with precision ~0.8.
    assert firsts >= 20 and hits / firsts >= 0.7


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
