"""Seed 003 end to end: fruits, clusters, branches and the cut point, scored against the truth.

One pass of :class:`pickpoint.pipeline.HarvestPerception` with the ``scm`` method
(:mod:`pickpoint.pipeline.methods.scm`) over the frames of a lychee dataset (``pickpoint synth
--task lychee``: ``raw/`` colour, depth, rig and ground truth, ``masks/`` branch masks) gives
every figure of the seed's evaluation on our data:

* **fruit detection** (§3.1): the fruit targets matched one-to-one to the labelled fruits at
  IoU >= 0.5 (:func:`pickpoint.eval.matching.match_instances`): precision, recall, F1;
* **grouping** (§3.2): the adjusted Rand index of the predicted cluster ids of the matched fruits
  against their true cluster ids (:func:`pickpoint.eval.segmentation.clustering_ari`), per frame
  with >= 2 matched fruits, mean and standard deviation;
* **branch segmentation** (§3.3): mIoU and fwIoU of the segmenter's mask against ``masks/``
  over all frames (:func:`pickpoint.eval.segmentation.segmentation_iou`);
* **picking point** (§3.4): for each true cluster whose branch is visible (``branch_visible``)
  and that has a labelled fruit, the predicted cluster most of its matched fruits belong to; the
  distance of that cluster's cut point to the true cut (the fork of the fruit-bearing branch),
  in pixels and, where both have depth, in millimetres in 3D. A cluster without a predicted
  cluster or cut point counts as a miss. Reported: the share within :data:`CUT_TOLERANCE_PX`
  (the bar), the median error of the found ones.

**Framework ablation** (seed 003 Table 10, "detector only -> + clustering -> + segmentation";
the table's numbers are not in our copy): the same pass scored three ways -
``detector``: every fruit its own group (ARI of singletons) and no cut point; ``+ clustering``:
MeanShift groups and, without a branch mask, the middle of the cluster rectangle's top edge as
the cut (pickpoint's naive stand-in, so the row has a cut point to compare); ``+ segmentation``:
the cut of §3.4 on the branch mask. Fruit detection is the same in all three rows.

Pixel conventions: the ground truth's ``*_px`` are pixel centres at integers, results are
corner-origin (x = u + 0.5); the scores compare in the results' convention.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.eval.instances import Instances
from pickpoint.eval.matching import match_instances
from pickpoint.eval.seed003_grouping import labelled_fruits
from pickpoint.eval.segmentation import clustering_ari, segmentation_iou

__all__ = ["CUT_TOLERANCE_PX", "FRAMEWORK_ROWS", "LycheeImage", "RecordingSegmenter",
           "SCMScore", "TruthSegmenter", "load_lychee_images", "run_framework",
           "run_framework_command", "score_scm_frames"]  # fmt: skip

#: The bar's tolerance on the cut point, pixels at the frame's resolution (640 x 480 here).
CUT_TOLERANCE_PX = 10.0
#: Rows of the framework ablation (seed 003 Table 10), in order.
FRAMEWORK_ROWS = ("detector", "+ clustering", "+ segmentation")


@dataclass
class LycheeImage:
    """One frame of a lychee dataset: ``color`` (H, W, 3) uint8 RGB, ``depth_mm`` (H, W)
    uint16, ``rig`` (:class:`pickpoint.rgbd.CameraRig`), ``truth`` (the ``lychee`` object of
    ``raw/<fid>.json``, docs/data.md) and ``branch_mask`` (H, W) uint8 (None without masks/)."""

    frame_id: str
    color: np.ndarray
    depth_mm: np.ndarray
    rig: Any
    truth: dict[str, Any]
    branch_mask: np.ndarray | None = None


def _dataset_root(data: str | Path) -> Path:
    p = Path(data)
    root = p.parent if p.suffix in (".yaml", ".yml") else p
    if not (root / "raw").is_dir():
        raise FileFormatError(f"{root}: not a lychee dataset (no raw/ folder); make one with "
                              "`pickpoint synth --task lychee`")  # fmt: skip
    return root


def load_lychee_images(data: str | Path, split: str = "test", limit: int | None = None
                       ) -> list[LycheeImage]:  # fmt: skip
    """The frames of ``split`` (``images/<split>/*.png`` stems) with their raw colour, depth,
    rig, ground truth and branch mask. Errors name the missing file."""
    import cv2

    from pickpoint.rgbd import CameraRig

    root = _dataset_root(data)
    stems = sorted(p.stem for p in (root / "images" / split).glob("*.png"))
    if not stems:
        raise FileFormatError(f"{root / 'images' / split}: no images of split {split!r}")
    rig = CameraRig.load(root / "raw" / "rig.yaml")
    frames = []
    for fid in stems[:limit]:
        gt_path = root / "raw" / f"{fid}.json"
        try:
            truth = json.loads(gt_path.read_text(encoding="utf-8"))["lychee"]
        except FileNotFoundError:
            raise FileFormatError(f"{gt_path}: ground truth missing") from None
        except (KeyError, json.JSONDecodeError) as exc:
            raise FileFormatError(f"{gt_path}: not lychee ground truth ({exc})") from None
        color = cv2.imread(str(root / "raw" / f"{fid}_color.png"), cv2.IMREAD_COLOR)
        depth = cv2.imread(str(root / "raw" / f"{fid}_depth.png"), cv2.IMREAD_UNCHANGED)
        if color is None or depth is None:
            raise FileFormatError(f"{root / 'raw'}: colour or depth of {fid} missing or unreadable")
        mask_path = root / "masks" / split / f"{fid}.png"
        mask = cv2.imread(str(mask_path), cv2.IMREAD_UNCHANGED) if mask_path.is_file() else None
        frames.append(LycheeImage(fid, color[..., ::-1].copy(), depth, rig, truth, mask))
    return frames


@dataclass
class SCMScore:
    """Seed 003's figures over a set of frames (module docstring). ``cut_*`` per framework row
    (:data:`FRAMEWORK_ROWS`); ``None`` where nothing was measured."""

    frames: int = 0
    fruits_true: int = 0
    fruits_pred: int = 0
    fruits_matched: int = 0
    ari: dict[str, list[float]] = field(default_factory=dict)
    cut_errors_px: dict[str, list[float]] = field(default_factory=dict)
    cut_errors_mm: list[float] = field(default_factory=list)
    clusters_scored: int = 0
    seg_gt: list[np.ndarray] = field(default_factory=list, repr=False)
    seg_pred: list[np.ndarray] = field(default_factory=list, repr=False)

    def to_dict(self) -> dict[str, Any]:
        p = self.fruits_matched / self.fruits_pred if self.fruits_pred else float("nan")
        r = self.fruits_matched / self.fruits_true if self.fruits_true else float("nan")
        f1 = 2 * p * r / (p + r) if p + r > 0 else float("nan")
        rows = {}
        for row in FRAMEWORK_ROWS:
            ari = np.asarray(self.ari.get(row, []), float)
            err = np.asarray(self.cut_errors_px.get(row, []), float)
            found = err[np.isfinite(err)]
            rows[row] = {
                "ari_mean": float(ari.mean()) if ari.size else None,
                "ari_std": float(ari.std(ddof=1)) if ari.size > 1 else None,
                "ari_frames": int(ari.size),
                "cut_within_tol": float((err <= CUT_TOLERANCE_PX).mean()) if err.size else None,
                "cut_found": float(np.isfinite(err).mean()) if err.size else None,
                "cut_median_px": float(np.median(found)) if found.size else None,
            }
        seg = None
        if self.seg_gt:
            s = segmentation_iou(np.concatenate([m.ravel() for m in self.seg_gt]),
                                 np.concatenate([m.ravel() for m in self.seg_pred]), 2)  # fmt: skip
            seg = {"miou": s["miou"], "fwiou": s["fwiou"],
                   "iou": [None if not np.isfinite(v) else float(v) for v in s["iou"]]}  # fmt: skip
        mm = np.asarray(self.cut_errors_mm, float)
        return {
            "frames": self.frames, "fruits_true": self.fruits_true,
            "fruits_pred": self.fruits_pred, "fruits_matched": self.fruits_matched,
            "precision": p, "recall": r, "f1": f1, "clusters_scored": self.clusters_scored,
            "rows": rows, "segmentation": seg, "cut_tolerance_px": CUT_TOLERANCE_PX,
            "cut_median_mm_3d": float(np.median(mm)) if mm.size else None,
            "cut_mm_pairs": int(mm.size),
        }  # fmt: skip


def score_frame(score: SCMScore, result: Any, frame: LycheeImage, pred_mask: np.ndarray | None,
                fruit_class: int = 0) -> None:  # fmt: skip
    """Add one frame's result (a ``scm`` :class:`~pickpoint.pipeline.HarvestResult`) to
    ``score``. ``pred_mask``: the segmenter's (H, W) class mask of the frame, or None."""
    truth = labelled_fruits(frame.truth, frame.frame_id, frame.frame_id)
    gt_boxes, gt_cluster = truth.boxes, truth.clusters
    cls = np.asarray(result.class_id)
    fruit = np.flatnonzero(cls == fruit_class)
    cl_rows = np.flatnonzero(cls != fruit_class)
    pred_boxes = np.asarray(result.xyxy, float)[fruit]
    m = match_instances(Instances(pred_boxes, np.zeros(len(fruit), np.int64), np.ones(len(fruit))),
                        Instances(gt_boxes, np.zeros(len(gt_boxes), np.int64)), 0.5)  # fmt: skip
    score.frames += 1
    score.fruits_true += len(gt_boxes)
    score.fruits_pred += len(fruit)
    score.fruits_matched += len(m.pred)
    pred_cluster = np.asarray(result.attributes["cluster_id"])[fruit]
    if len(m.pred) >= 2:
        t = gt_cluster[m.gt]
        score.ari.setdefault("detector", []).append(clustering_ari(t, np.arange(len(t))))
        ari = clustering_ari(t, pred_cluster[m.pred])
        score.ari.setdefault("+ clustering", []).append(ari)
        score.ari.setdefault("+ segmentation", []).append(ari)
    # which predicted cluster target stands for cluster id j
    x_cluster = np.asarray(result.attributes["x_cluster"])
    target_of = {int(x_cluster[i]): i for i in cl_rows}
    cut = result.point("cut")
    for c in frame.truth.get("clusters", []):
        if not (c.get("branch_visible") and c.get("labelled_fruits", 0) > 0):
            continue
        score.clusters_scored += 1
        true_xy = np.asarray(c["cut_point_px"], float) + 0.5
        members = m.pred[gt_cluster[m.gt] == c["id"]]
        votes = pred_cluster[members]
        votes = votes[votes >= 0]
        i = target_of.get(int(np.bincount(votes).argmax())) if votes.size else None
        score.cut_errors_px.setdefault("detector", []).append(np.inf)
        if i is None:
            for row in FRAMEWORK_ROWS[1:]:
                score.cut_errors_px.setdefault(row, []).append(np.inf)
            continue
        x1, y1, x2, _ = np.asarray(result.xyxy[i], float)
        naive = np.array([(x1 + x2) / 2, y1])
        score.cut_errors_px.setdefault("+ clustering", []).append(
            float(np.linalg.norm(naive - true_xy))
        )
        xy = np.asarray(cut["xy"][i], float)
        err = float(np.linalg.norm(xy - true_xy)) if np.isfinite(xy).all() else np.inf
        score.cut_errors_px.setdefault("+ segmentation", []).append(err)
        p3 = np.asarray(cut["xyz_camera"][i], float)
        if np.isfinite(err) and np.isfinite(p3).all():
            score.cut_errors_mm.append(float(np.linalg.norm(p3 - np.asarray(c["cut_point_m"]))
                                             * 1000))  # fmt: skip
    if pred_mask is not None and frame.branch_mask is not None:
        score.seg_gt.append(frame.branch_mask)
        score.seg_pred.append(pred_mask)


class TruthSegmenter:
    """A stand-in branch segmenter that returns the dataset's own branch mask of each frame
    (looked up by the colour image's bytes): scoring with it isolates what the segmentation
    costs the picking point (a diagnostic, ``branch_model="truth"`` in :func:`run_framework`)."""

    names = ("background", "branch")
    num_classes = 2

    def __init__(self, frames: list[LycheeImage]) -> None:
        self._masks = {hash(f.color.tobytes()): f.branch_mask for f in frames}

    def predict(self, color_rgb: np.ndarray) -> np.ndarray:
        mask = self._masks.get(hash(np.ascontiguousarray(color_rgb).tobytes()))
        if mask is None:
            raise ConfigError("TruthSegmenter: a frame that is not in the dataset")
        return mask


class RecordingSegmenter:
    """Wraps the ``scm`` method's segmenter and keeps the class mask of its last ``predict``,
    so that scoring reads the mask the method used instead of segmenting the frame again."""

    def __init__(self, segmenter: Any) -> None:
        self.segmenter, self.last = segmenter, None

    def __getattr__(self, name: str) -> Any:  # names, num_classes, ...
        return getattr(self.segmenter, name)

    def predict(self, color_rgb: np.ndarray) -> np.ndarray:
        self.last = np.asarray(self.segmenter.predict(color_rgb))
        return self.last

    @classmethod
    def install(cls, perceive: Any) -> RecordingSegmenter | None:
        """Wrap ``perceive.method``'s segmenter in place; ``None`` when it has none."""
        seg = perceive.method.segmenter
        if seg is None:
            return None
        rec = seg if isinstance(seg, cls) else cls(seg)
        perceive.method.segmenter = rec
        return rec


def score_scm_frames(perceive: Any, frames: list[LycheeImage],
                     progress: bool = True) -> tuple[SCMScore, list[Any]]:  # fmt: skip
    """Run ``perceive`` (a ``scm`` HarvestPerception) on every frame and score it; mIoU is
    scored on the masks its segmenter produced (none: segmentation not scored)."""
    from pickpoint.progress import progress as bar
    from pickpoint.rgbd import RGBDFrame

    score, results = SCMScore(), []
    fruit_class = next((k for k, v in perceive.names.items() if v == "lychee"), 0)
    seg = RecordingSegmenter.install(perceive)
    for f in bar(frames, desc="scm eval", enabled=progress):
        if seg is not None:
            seg.last = None
        res = perceive(RGBDFrame(f.color, f.depth_mm, f.rig, frame_id=f.frame_id), f.frame_id)
        score_frame(score, res, f, None if seg is None else seg.last, fruit_class)
        results.append(res)
    return score, results


def _fmt(v: Any, nd: int = 3) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{nd}f}"


def framework_table(d: dict[str, Any]) -> str:
    """Markdown of seed 003 Table 10's layout with our figures (:meth:`SCMScore.to_dict`)."""
    lines = ["| Framework | P | R | F1 | ARI (mean ± std) | cut within "
             f"{CUT_TOLERANCE_PX:.0f} px | cut found | median cut error (px) |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for row in FRAMEWORK_ROWS:
        r = d["rows"][row]
        ari = f"{_fmt(r['ari_mean'])} ± {_fmt(r['ari_std'])}" if r["ari_mean"] is not None else "-"
        lines.append(f"| {row} | {_fmt(d['precision'])} | {_fmt(d['recall'])} | {_fmt(d['f1'])} "
                     f"| {ari} | {_fmt(r['cut_within_tol'])} | {_fmt(r['cut_found'])} | "
                     f"{_fmt(r['cut_median_px'], 1)} |")  # fmt: skip
    return "\n".join(lines)


def run_framework(data: str | Path, model: str, branch_model: str | None, out: str | Path,
                  split: str = "test", limit: int | None = None, device: str = "cpu",
                  options: dict[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
    """Score a detector + branch segmenter on a lychee dataset split; writes ``table.md`` and
    ``records.json`` into ``out`` and returns the records."""
    from pickpoint.models.segmentation import load_segmenter
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig
    from pickpoint.pipeline.methods.scm import WORKING_DISTANCE_MM

    frames = load_lychee_images(data, split, limit)
    if branch_model == "truth":
        seg = TruthSegmenter(frames)
    else:
        seg = load_segmenter(branch_model, num_classes=2, device=device) if branch_model else None
    near, far = WORKING_DISTANCE_MM
    cfg = PerceptionConfig(method="scm", near_mm=near, far_mm=far, device=device,
                           method_options={**(options or {}), "branch_model":
                                           "off" if branch_model in (None, "truth")
                                           else branch_model})  # fmt: skip
    perceive = HarvestPerception(model, frames[0].rig, config=cfg)
    if seg is not None:
        perceive.method.segmenter = seg
    score, _ = score_scm_frames(perceive, frames)
    rec = score.to_dict()
    rec.update({"split": split, "model": Path(model).name,
                "branch_model": Path(branch_model).name if branch_model else None})  # fmt: skip
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "records.json").write_text(json.dumps(rec, indent=1), encoding="utf-8")
    table = framework_table(rec)
    seg_line = ("" if rec["segmentation"] is None else
                f"\n\nBranch segmentation: mIoU {rec['segmentation']['miou']:.3f}, fwIoU "
                f"{rec['segmentation']['fwiou']:.3f}.")  # fmt: skip
    (out / "table.md").write_text(
        f"# Seed 003 framework (Table 10 layout), {rec['frames']} frames of split {split}\n\n"
        f"{table}{seg_line}\n\nCut points scored on {rec['clusters_scored']} clusters with a "
        f"visible branch; 3D median error {_fmt(rec['cut_median_mm_3d'], 1)} mm over "
        f"{rec['cut_mm_pairs']} cuts.\n", encoding="utf-8")  # fmt: skip
    return rec


def run_framework_command(args: Any) -> int:
    """``pickpoint experiment scm-framework --data D --model DET.pt --branch-model SEG.pt``."""
    if not getattr(args, "model", None):
        raise ConfigError("scm-framework: --model (the trained yolo-scm detector) is required")
    out = Path(args.out or "runs/experiment/scm-framework")
    rec = run_framework(args.data, args.model, getattr(args, "branch_model", None), out,
                        args.split, getattr(args, "limit", None), args.device)  # fmt: skip
    print((out / "table.md").read_text())
    print(json.dumps({k: rec[k] for k in ("precision", "recall", "clusters_scored")}))
    return 0


def asdict_score(score: SCMScore) -> dict[str, Any]:
    """Everything but the masks (for debugging and tests)."""
    d = asdict(score)
    d.pop("seg_gt"), d.pop("seg_pred")
    return d
