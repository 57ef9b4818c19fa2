"""Why a StarBL-YOLO checkpoint with a second look misses pickable bunches, and what its false
pickable targets are, on a labelled pose split (docs/second-look.md; docs/model-card-notes.md).

Targets are matched to the labels one-to-one, as the calibration and the model card score them
(:func:`pickpoint.eval.matching.match_instances`: same class, IoU >= 0.5, Hungarian). Each
labelled pickable bunch left unmatched gets one cause:

- ``no candidate``: no detector candidate (score >= ``candidate_conf``) overlaps it at 0.5;
- ``its target went to a neighbour``: a pickable target overlaps it at 0.5, but the one-to-one
  matching gave that target to another labelled bunch (two bunches, one box);
- ``grouped away``: candidates overlap it, but the bunch groups of the decision (``merge``) or
  the NMS (``classify``) kept only targets that overlap it less;
- ``score under threshold``: the target that overlaps it most scores under ``min_score``;
- ``called non-pickable``: that target passes the threshold with the other class.

Each unmatched (false) pickable target is a ``non-pickable bunch`` (it overlaps one at 0.5), a
``second target of a bunch`` (it overlaps a pickable bunch another target matched) or
``background or a poor box``. Method level: the pipeline's 3D stage (working distance,
duplicates) is not applied. Writes a JSON report and prints it.

    python scripts/starbl_miss_causes.py src/pickpoint/weights/starbl-yolo-synth.pt \\
        --data datasets/second-look.yaml --split val --out runs/miss-causes.json
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path


def causes(weights: str, data_yaml: str, split_name: str) -> dict:
    """The report of the module docstring for ``weights`` on ``split_name`` of ``data_yaml``."""
    import numpy as np

    from pickpoint.boxes import box_iou
    from pickpoint.errors import ConfigError
    from pickpoint.eval.dataset import load_split
    from pickpoint.eval.instances import Instances
    from pickpoint.eval.matching import match_instances
    from pickpoint.eval.second_look_fit import _load_detector
    from pickpoint.eval.second_look_train import class_ids, collect, outputs_of
    from pickpoint.models.checkpoints import trained_imgsz
    from pickpoint.models.second_look import decide, read_state
    from pickpoint.models.second_look_runtime import SecondLook

    det, channels = _load_detector(weights)
    state = read_state(getattr(det, "ckpt", None), weights)
    if state is None:
        raise ConfigError(f"{weights}: carries no second look (train one: pickpoint second-look)")
    split = load_split(data_yaml, split_name)
    pick, other = class_ids(split.names, data_yaml)
    look = SecondLook(state, "torch", weights, pick)
    frames = collect(det, split, trained_imgsz(det), look.window, channels=channels,
                     pickable_id=pick, tta=state["tta"])  # fmt: skip
    outs = outputs_of(look.net, frames, look.window)
    th, how = float(state["min_score"]), state["decision"]
    missed, false = Counter(), Counter()
    n_gt = 0
    for fr, out in zip(frames, outs, strict=True):
        gt, cand = fr.gt, fr.cand
        # every target of the decision, whatever its score (threshold 0), then the kept ones
        keep, cls, score, _ = decide(cand, out, 0.0, decision=how, pickable_id=pick,
                                     non_pickable_id=other)  # fmt: skip
        boxes = cand.xyxy[keep].astype(np.float64)
        kept = (score >= th) & (cls == pick)
        targets = Instances(boxes[kept], cls[kept], score[kept].astype(np.float64), None, None)
        m = match_instances(targets, gt)
        found = set(m.gt.tolist())
        gt_pick = np.flatnonzero(gt.classes == pick)
        n_gt += len(gt_pick)
        for j in gt_pick:
            if j in found:
                continue
            g = gt.boxes[j : j + 1]
            iou = box_iou(boxes, g)[:, 0] if len(boxes) else np.zeros(0)
            if not len(cand) or box_iou(cand.xyxy.astype(np.float64), g).max() < 0.5:
                missed["no candidate"] += 1
            elif (iou[kept] >= 0.5).any():
                missed["its target went to a neighbour"] += 1
            elif not (iou >= 0.5).any():
                missed["grouped away"] += 1
            elif score[int(np.argmax(iou))] < th:
                missed["score under threshold"] += 1
            else:
                missed["called non-pickable"] += 1
        matched = set(m.pred.tolist())
        for i, b in enumerate(targets.boxes):
            if i in matched:
                continue
            over = box_iou(b[None], gt.boxes)[0] if len(gt.boxes) else np.zeros(0)
            if len(over) and over.max() >= 0.5:
                j = int(np.argmax(over))
                kind = "non-pickable bunch" if gt.classes[j] != pick else "second target of a bunch"
                false[kind] += 1
            else:
                false["background or a poor box"] += 1
    return {
        "weights": str(weights), "data": str(data_yaml), "split": split_name,
        "frames": len(frames), "pickable_bunches": int(n_gt), "decision": how,
        "min_score": th, "tta": state["tta"], "missed": dict(missed),
        "false_pickable": dict(false),
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("weights")
    ap.add_argument("--data", required=True, help="pose data.yaml")
    ap.add_argument("--split", default="val", help="split to read (val)")
    ap.add_argument("--out", help="JSON report to write")
    args = ap.parse_args()
    report = causes(args.weights, args.data, args.split)
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
