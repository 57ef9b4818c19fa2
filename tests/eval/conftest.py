import numpy as np
import pytest

from pickpoint.eval import Instances


def make_dataset(seed: int = 0, n_images: int = 25, n_classes: int = 2, n_kpts: int = 1):
    """Random ground truth and noisy, partly wrong predictions with one or more keypoints."""
    rng = np.random.default_rng(seed)
    gts, preds = [], []
    for _ in range(n_images):
        n = int(rng.integers(0, 6))
        xy = rng.uniform(0, 500, (n, 2))
        wh = rng.uniform(20, 140, (n, 2))
        boxes = np.c_[xy, xy + wh]
        cls = rng.integers(0, n_classes, n)
        kp = xy[:, None, :] + rng.uniform(0.2, 0.8, (n, n_kpts, 2)) * wh[:, None, :]
        vis = rng.random((n, n_kpts)) > 0.25
        gts.append(Instances(boxes, cls, None, kp, vis))
        keep = rng.random(n) > 0.15  # some missed
        jitter = rng.normal(0, 6, (n, 4))
        pb = (boxes + jitter)[keep]
        pb = np.c_[np.minimum(pb[:, :2], pb[:, 2:]), np.maximum(pb[:, :2], pb[:, 2:])]
        pk = (kp + rng.normal(0, 8, kp.shape))[keep]
        pc = np.where(rng.random(keep.sum()) > 0.1, cls[keep], (cls[keep] + 1) % n_classes)
        m = int(rng.integers(0, 3))  # false positives
        fxy = rng.uniform(0, 500, (m, 2))
        fwh = rng.uniform(20, 140, (m, 2))
        pb = np.r_[pb, np.c_[fxy, fxy + fwh]]
        pk = np.r_[pk, fxy[:, None, :] + rng.uniform(0, 1, (m, n_kpts, 2)) * fwh[:, None, :]]
        pc = np.r_[pc, rng.integers(0, n_classes, m)]
        scores = rng.uniform(0.05, 1.0, len(pb))
        preds.append(Instances(pb, pc, scores, pk))
    return preds, gts


@pytest.fixture
def dataset():
    return make_dataset()
