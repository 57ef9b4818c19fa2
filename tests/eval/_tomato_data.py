"""A hand-built tomato pose dataset in the label layout of ``pickpoint synth --task tomato``.

Seed 001 §2.2 / docs of the tomato task: classes 0 tomato_stem (p1..p4), 1 stem (p1),
2 tomato (p2..p4), 3 immature (no keypoints); label line ``cls cx cy w h`` + 4 x ``x y v``,
normalised. Every image holds two pickable tomatoes (a red disc under a green pedicel) and one
immature (green) disc at fixed places, so the counts below are known by construction.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

W, H = 160, 120
#: (centre x, centre y, radius, pedicel dx, pedicel length) of the two pickable tomatoes
PICKABLE = ((45, 70, 18, 6, 22), (112, 66, 16, -5, 20))
IMMATURE = (80, 100, 12)
PICKABLE_PER_IMAGE = len(PICKABLE)


def _box(x0, y0, x1, y1):
    return np.clip([x0, y0, x1, y1], 0, [W, H, W, H]).astype(float)


def _line(cls, box, kpts):
    x0, y0, x1, y1 = box
    vals = [(x0 + x1) / 2 / W, (y0 + y1) / 2 / H, (x1 - x0) / W, (y1 - y0) / H]
    for x, y, v in kpts:
        vals += [x / W, y / H, v] if v else [0, 0, 0]
    return f"{cls} " + " ".join(f"{v:.6f}" if isinstance(v, float) else str(v) for v in vals)


def _image(rng, shift):
    img = np.full((H, W, 3), (60, 110, 70), np.uint8)  # BGR green-grey background
    img = cv2.add(img, rng.integers(0, 20, img.shape, dtype=np.uint8))
    lines = []
    for cx, cy, r, dx, length in PICKABLE:
        cx, cy = cx + shift, cy
        calyx, p1 = (cx, cy - r), (cx + dx, cy - r - length)
        cv2.line(img, calyx, p1, (30, 140, 30), 3)
        cv2.circle(img, (cx, cy), r, (40, 40, 210), -1)
        fruit = _box(cx - r, cy - r, cx + r, cy + r)
        stem = _box(min(calyx[0], p1[0]) - 3, p1[1] - 3, max(calyx[0], p1[0]) + 3, calyx[1] + 2)
        both = _box(*np.minimum(fruit[:2], stem[:2]), *np.maximum(fruit[2:], stem[2:]))
        pts = [(*p1, 2), (*calyx, 2), (cx, cy, 2), (cx, cy + r, 2)]
        lines.append(_line(0, both, pts))
        lines.append(_line(1, stem, [pts[0], (0, 0, 0), (0, 0, 0), (0, 0, 0)]))
        lines.append(_line(2, fruit, [(0, 0, 0), *pts[1:]]))
    cx, cy, r = IMMATURE
    cv2.circle(img, (cx + shift, cy), r, (40, 170, 60), -1)
    lines.append(_line(3, _box(cx + shift - r, cy - r, cx + shift + r, cy + r), [(0, 0, 0)] * 4))
    return img, lines


def write_tomato_dataset(root: Path, counts=(4, 2, 2), seed: int = 0) -> Path:
    """Write ``root/data.yaml`` with train/val/test images and labels; returns the YAML path."""
    rng = np.random.default_rng(seed)
    k = 0
    for split, n in zip(("train", "val", "test"), counts, strict=True):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        for _ in range(n):
            img, lines = _image(rng, int(rng.integers(-4, 5)))
            cv2.imwrite(str(root / "images" / split / f"f{k:03d}.png"), img)
            (root / "labels" / split / f"f{k:03d}.txt").write_text("\n".join(lines) + "\n")
            k += 1
    names = ["tomato_stem", "stem", "tomato", "immature"]
    kpt_names = ["pedicel", "calyx", "centre", "bottom"]
    data = {"train": "images/train", "val": "images/val", "test": "images/test", "channels": 3,
            "kpt_shape": [4, 3], "flip_idx": [0, 1, 2, 3], "names": dict(enumerate(names)),
            "encoding": "rgb", "task": "pose",
            "kpt_names": {i: kpt_names for i in range(4)}}  # fmt: skip
    path = root / "data.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path
