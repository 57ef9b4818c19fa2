"""Which fruit-geometry estimator to default to: errors on pickpoint's synthetic scenes.

    python scripts/fruit_geometry_study.py --frames 40 --seed 11

For the ripe ("red") fruits of each frame with ``visible_fraction >= 0.85`` and centre depth
0.3-1.0 m, runs :func:`pickpoint.rgbd.fruit.fruit_geometry` with every method on the ground-truth
box (the tight box of the visible part), on that box shrunk and grown by 1 px on every side, and
on it with every edge moved by an independent random -1, 0 or +1 px (a detector's jitter), and
prints a Markdown table of the median and 90th-percentile absolute diameter error and 3D centre
error in millimetres, with the share of fruits that got no estimate ("none") and the share
estimated by the method itself rather than its fallback ("own"; the sphere fit falls back to
"cone").
"""

from __future__ import annotations

import argparse

import numpy as np

from pickpoint.data.synth import SceneGenerator, SynthParams
from pickpoint.rgbd.fruit import FRUIT_METHODS, fruit_geometry

BOXES = ("exact", "shrunk 1 px", "grown 1 px", "jitter +-1 px")


def perturb(boxes: np.ndarray, kind: str, rng: np.random.Generator) -> np.ndarray:
    if kind == "shrunk 1 px":
        return boxes + [1, 1, -1, -1]
    if kind == "grown 1 px":
        return boxes + [-1, -1, 1, 1]
    if kind == "jitter +-1 px":
        return boxes + rng.integers(-1, 2, boxes.shape)
    return boxes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--seed", type=int, default=11)
    args = ap.parse_args()
    gen = SceneGenerator(SynthParams(), seed=args.seed)
    rng = np.random.default_rng(0)
    err: dict[tuple[str, str], list[np.ndarray]] = {}
    n_fruit = 0
    for i in range(args.frames):
        f = gen.frame(i)
        fruits = [
            x
            for x in f.labels.fruits
            if x.ripeness == "red"
            and x.box_xyxy is not None
            and x.visible_fraction >= 0.85
            and 0.3 <= x.center_xyz_m[2] <= 1.0
        ]
        if not fruits:
            continue
        n_fruit += len(fruits)
        gt_boxes = np.array([x.box_xyxy for x in fruits], np.float64)
        gt_c = np.array([x.center_xyz_m for x in fruits])
        gt_d = np.array([2 * x.radius_m for x in fruits])
        for kind in BOXES:
            boxes = perturb(gt_boxes, kind, rng)
            for m in FRUIT_METHODS:
                g = fruit_geometry(f.depth_mm, boxes, f.intrinsics, method=m)
                d_err = np.abs(g.diameter_m - gt_d) * 1e3
                c_err = np.linalg.norm(g.centre_xyz_m - gt_c, axis=1) * 1e3
                own = np.array([u == m for u in g.method_used], np.float64)
                err.setdefault((kind, m), []).append(np.stack([d_err, c_err, own], 1))
    print(f"{n_fruit} fruits, {args.frames} frames, generator seed {args.seed}\n")
    head = ("box", "method", "diameter median", "diameter p90", "centre median", "centre p90")
    print("| " + " | ".join(head + ("none", "own")) + " |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for kind in BOXES:
        for m in FRUIT_METHODS:
            e = np.concatenate(err[(kind, m)])
            ok = np.isfinite(e[:, :2]).all(1)
            d_med, d_90 = np.percentile(e[ok, 0], [50, 90])
            c_med, c_90 = np.percentile(e[ok, 1], [50, 90])
            print(
                f"| {kind} | {m} | {d_med:.2f} | {d_90:.2f} | {c_med:.2f} | {c_90:.2f} "
                f"| {100 * (1 - ok.mean()):.1f} % | {100 * e[:, 2].mean():.0f} % |"
            )


if __name__ == "__main__":
    main()
