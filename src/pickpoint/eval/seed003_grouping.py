"""Seed 003 §3.2's grouping study: Table 6 (k-means: k and centroid selection), MeanShift's
bandwidth sensitivity (20-60 px) and, beyond the paper, the same in 3D.

For every frame of a lychee dataset split, the fruits' centres are grouped with the very
functions the ``scm`` method runs (:mod:`pickpoint.pipeline.methods.scm_grouping`) and scored
against the true clusters with the adjusted Rand index (:func:`pickpoint.eval.segmentation.
clustering_ari`); each configuration reports the mean and (population) standard deviation over
the frames. Frames with fewer than two fruits have no grouping to score: they are skipped and
counted.

Data (``pickpoint synth --task lychee``): ``<data>/images/<split>/<fid>.png`` lists the frames of
a split; ``<data>/raw/<fid>.json`` holds ``"lychee": {"fruits": [{"id", "cluster", "labelled",
"box": [x1, y1, x2, y2] | null, "center_px", "center_m", ...}], ...}``; ``<data>/raw/rig.yaml``
the camera.

Sources of the points:

* ``truth``: the labelled fruits with a box; 2D = the box centres (the paper clusters detected
  fruit centres, §3.2), 3D = ``center_m``.
* ``model``: a detector's boxes matched one-to-one to those fruits at IoU >= 0.5
  (:func:`pickpoint.eval.matching.match_instances`); a matched detection takes its fruit's true
  cluster; unmatched ones have none and are left out (detection quality is Table 2-5's
  business). 3D: the detection's box centre back-projected with the rig at the matched fruit's
  true depth (the dataset's depth images are not part of this layout).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.eval.segmentation import clustering_ari
from pickpoint.pipeline.methods.scm_grouping import INITS, effective_k, group_fruits

__all__ = [
    "labelled_fruits",
    "BANDWIDTHS_M",
    "BANDWIDTHS_PX",
    "KS",
    "PAPER_MEANSHIFT_ARI",
    "LycheeFrame",
    "load_lychee_frames",
    "run_grouping_study",
    "write_grouping_report",
]

#: Seed 003 §4: MeanShift's average ARI (the bandwidth is not in our copy).
PAPER_MEANSHIFT_ARI = 0.768
#: Table 6's k values (§3.2).
KS = (4, 8, 16)
#: §3.2's bandwidth sweep: 20 to 60 px in steps of 10.
BANDWIDTHS_PX = (20.0, 30.0, 40.0, 50.0, 60.0)
#: Our 3D sweep, metres (a lychee is about 3-4 cm across).
BANDWIDTHS_M = (0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.10)


@dataclass(frozen=True)
class LycheeFrame:
    """The labelled fruits of one frame: ``boxes`` (N, 4) px, ``xyz_m`` (N, 3) camera metres
    (NaN unknown), ``clusters`` (N,) int64 true cluster ids."""

    frame_id: str
    boxes: np.ndarray
    xyz_m: np.ndarray
    clusters: np.ndarray

    @property
    def centres_px(self) -> np.ndarray:
        """(N, 2) box centres, pixels."""
        return (self.boxes[:, :2] + self.boxes[:, 2:]) / 2


def _fruits(path: Path) -> LycheeFrame:
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read the frame's labels ({exc})") from None
    except ValueError as exc:
        raise FileFormatError(f"{path}: not valid JSON ({exc})") from None
    return labelled_fruits(doc.get("lychee") if isinstance(doc, dict) else None, path.stem, path)


def labelled_fruits(lychee: Any, frame_id: str, path: Any) -> LycheeFrame:
    """The labelled fruits of a frame's ``"lychee"`` ground-truth object (docs/data.md);
    errors name ``path`` and the fruit."""
    fruits = lychee.get("fruits") if isinstance(lychee, dict) else None
    if not isinstance(fruits, list):
        raise FileFormatError(f"{path}: expected a 'lychee': {{'fruits': [...]}} block")
    boxes, xyz, cl = [], [], []
    for k, fr in enumerate(fruits):
        if not isinstance(fr, dict) or not fr.get("labelled") or fr.get("box") is None:
            continue
        try:
            box = [float(v) for v in fr["box"]]
            c = int(fr["cluster"])
            m = fr.get("center_m")
            p = [math.nan] * 3 if m is None else [math.nan if v is None else float(v) for v in m]
        except (KeyError, TypeError, ValueError):
            raise FileFormatError(
                f"{path}: lychee.fruits[{k}] needs box [x1, y1, x2, y2], an integer cluster "
                "and center_m [x, y, z] or null"
            ) from None
        if len(box) != 4 or len(p) != 3:
            raise FileFormatError(f"{path}: lychee.fruits[{k}]: box needs 4 numbers, center_m 3")
        boxes.append(box)
        xyz.append(p)
        cl.append(c)
    return LycheeFrame(frame_id, np.asarray(boxes, np.float64).reshape(-1, 4),
                       np.asarray(xyz, np.float64).reshape(-1, 3),
                       np.asarray(cl, np.int64))  # fmt: skip


def load_lychee_frames(data_dir: str | Path, split: str = "test") -> list[LycheeFrame]:
    """The labelled fruits of every frame of ``split`` (the PNGs of ``images/<split>``)."""
    data = Path(data_dir)
    images = data / "images" / split
    if not images.is_dir():
        raise FileFormatError(f"{images}: no such split folder (expected images/{split}/*.png)")
    fids = sorted(p.stem for p in images.glob("*.png"))
    if not fids:
        raise FileFormatError(f"{images}: no frames (*.png)")
    out = []
    for fid in fids:
        path = data / "raw" / f"{fid}.json"
        if not path.is_file():
            raise FileFormatError(f"{path}: the labels of frame {fid} are missing")
        out.append(_fruits(path))
    return out


def _detections(model: Any, image: Path, conf: float) -> np.ndarray:
    """(M, 4) boxes of a detector (an Ultralytics-like ``predict``) on one image file."""
    res = model.predict(str(image), conf=conf, verbose=False)[0]
    boxes = getattr(res, "boxes", None)
    if boxes is None or len(boxes) == 0:
        return np.zeros((0, 4))
    return np.asarray(boxes.xyxy.cpu().numpy(), np.float64).reshape(-1, 4)


def _model_points(frame: LycheeFrame, det: np.ndarray, rig: Any, iou: float):
    """Matched detections: (M, 2) centres px, (M, 3) xyz m, (M,) true clusters."""
    from pickpoint.eval.instances import Instances
    from pickpoint.eval.matching import match_instances
    from pickpoint.rgbd.geometry import back_project

    zeros = np.zeros
    m = match_instances(Instances(det, zeros(len(det), np.int64)),
                        Instances(frame.boxes, zeros(len(frame.boxes), np.int64)),
                        iou, class_aware=False)  # fmt: skip
    b = det[m.pred]
    c = (b[:, :2] + b[:, 2:]) / 2
    z = frame.xyz_m[m.gt, 2]
    xyz = np.full((len(c), 3), np.nan)
    ok = np.isfinite(z)
    if rig is not None and ok.any():
        xyz[ok] = back_project(c[ok] - 0.5, z[ok], rig.color)
    return c, xyz, frame.clusters[m.gt]


def _configs(ks, inits, bandwidths_px, bandwidths_m, spaces) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for space in spaces:
        for k in ks:
            for init in inits:
                out.append({"algorithm": "kmeans", "space": space, "k": int(k), "init": init,
                            "bandwidth": None})  # fmt: skip
        unit = "px" if space == "2d" else "m"
        for bw in (*(bandwidths_px if space == "2d" else bandwidths_m), None):
            out.append({"algorithm": "meanshift", "space": space, "k": None, "init": None,
                        "bandwidth": None if bw is None else float(bw), "unit": unit})  # fmt: skip
    return out


def run_grouping_study(
    data_dir: str | Path,
    out_dir: str | Path | None,
    split: str = "test",
    source: str = "truth",
    model: Any = None,
    *,
    ks: Sequence[int] = KS,
    inits: Sequence[str] = INITS,
    bandwidths_px: Sequence[float] = BANDWIDTHS_PX,
    bandwidths_m: Sequence[float] = BANDWIDTHS_M,
    spaces: Sequence[str] = ("2d", "3d"),
    seed: int = 0,
    n_init: int = 1,
    iou: float = 0.5,
    conf: float = 0.25,
) -> dict[str, Any]:
    """Table 6 and the bandwidth sweep of seed 003 §3.2 on a dataset split.

    Args:
        data_dir: the lychee dataset (layout in the module docstring).
        out_dir: where :func:`write_grouping_report` writes ``table.md`` and ``records.json``;
            ``None`` writes nothing.
        split: the split whose frames are scored.
        source: ``truth`` (labelled box centres) or ``model`` (matched detections of ``model``,
            an Ultralytics model or a checkpoint path, run at confidence ``conf``).
        ks, inits: k-means settings (Table 6); ``n_init`` initialisations, ``seed`` their seed.
        bandwidths_px, bandwidths_m: the MeanShift sweeps (2D pixels, 3D metres); the
            estimated bandwidth is always added.
        spaces: ``2d`` and/or ``3d``.
        iou: the matching threshold of ``source="model"``.

    Returns:
        ``{"source", "split", "frames", "scored", "skipped", "fruits", "paper", "configs":
        [{"algorithm", "space", "k", "init", "bandwidth", "ari_mean", "ari_std", "frames",
        "k_lowered", "fell_back_2d", "per_frame": {fid: ari}}]}``.
    """
    if source not in ("truth", "model"):
        raise ConfigError(f"grouping study source must be 'truth' or 'model', got {source!r}")
    bad = [s for s in spaces if s not in ("2d", "3d")]
    if bad or not spaces:
        raise ConfigError(f"grouping study spaces must be '2d' and/or '3d', got {list(spaces)}")
    data = Path(data_dir)
    frames = load_lychee_frames(data, split)
    rig, model_name = None, ""
    if source == "model":
        if model is None:
            raise ConfigError("grouping study source 'model' needs a model (a checkpoint path)")
        if isinstance(model, str | Path):
            from pickpoint.models import PickpointYOLO

            model_name, model = Path(str(model)).stem, PickpointYOLO(str(model))
        else:
            model_name = str(getattr(model, "model_name", "") or type(model).__name__)
        rig_path = data / "raw" / "rig.yaml"
        if rig_path.is_file():
            from pickpoint.rgbd import CameraRig

            rig = CameraRig.load(rig_path)
    configs = _configs(ks, inits, bandwidths_px, bandwidths_m, spaces)
    for c in configs:
        c.update(per_frame={}, k_lowered=0, fell_back_2d=0)
    skipped: list[str] = []
    n_fruits = n_det = 0
    for fr in frames:
        if source == "truth":
            px, xyz, truth = fr.centres_px, fr.xyz_m, fr.clusters
        else:
            det = _detections(model, data / "images" / split / f"{fr.frame_id}.png", conf)
            n_det += len(det)
            px, xyz, truth = _model_points(fr, det, rig, iou)
        n_fruits += len(px)
        if len(px) < 2:
            skipped.append(fr.frame_id)
            continue
        for c in configs:
            if c["algorithm"] == "kmeans":
                g = group_fruits(px, xyz if c["space"] == "3d" else None, "kmeans", k=c["k"],
                                 init=c["init"], seed=seed, n_init=n_init)  # fmt: skip
                c["k_lowered"] += int(effective_k(px, c["k"]) < c["k"])
            else:
                bw = c["bandwidth"]
                g = group_fruits(px, xyz if c["space"] == "3d" else None, "meanshift",
                                 bandwidth_px=bw, bandwidth_m=bw)  # fmt: skip
            c["fell_back_2d"] += int(c["space"] == "3d" and g.space == "2d")
            c["per_frame"][fr.frame_id] = clustering_ari(truth, g.labels)
    for c in configs:
        v = np.asarray(list(c["per_frame"].values()), np.float64)
        c["frames"] = int(v.size)
        c["ari_mean"] = float(v.mean()) if v.size else math.nan
        c["ari_std"] = float(v.std()) if v.size else math.nan
    study = {
        "source": source, "split": split, "model": model_name, "frames": len(frames),
        "scored": len(frames) - len(skipped), "skipped": skipped, "fruits": n_fruits,
        "detections": n_det, "seed": seed, "n_init": n_init,
        "paper": {"meanshift_ari": PAPER_MEANSHIFT_ARI}, "configs": configs,
    }  # fmt: skip
    if out_dir is not None:
        write_grouping_report(out_dir, study)
    return study


def _cell(c: dict[str, Any] | None) -> str:
    if c is None or not c["frames"]:
        return "—"
    return f"{c['ari_mean']:.3f} ± {c['ari_std']:.3f}"


def grouping_table(study: dict[str, Any]) -> str:
    """The Markdown tables of a study: Table 6's k-means grid, then the MeanShift sweeps."""
    cfgs = study["configs"]

    def find(**kw: Any) -> dict[str, Any] | None:
        return next((c for c in cfgs if all(c.get(k) == v for k, v in kw.items())), None)

    spaces = [s for s in ("2d", "3d") if find(space=s)]
    ks = sorted({c["k"] for c in cfgs if c["algorithm"] == "kmeans"})
    inits = list(dict.fromkeys(c["init"] for c in cfgs if c["algorithm"] == "kmeans"))
    src = ("labelled fruits' box centres" if study["source"] == "truth"
           else f"detections of {study['model'] or 'the model'} matched at IoU 0.5")  # fmt: skip
    lines = [
        f"Source: {study['source']} ({src}); split `{study['split']}`; {study['scored']} of "
        f"{study['frames']} frames scored ({len(study['skipped'])} with fewer than 2 fruits "
        f"skipped), {study['fruits']} fruits; ARI mean ± std over frames; k-means "
        f"n_init {study['n_init']}, seed {study['seed']}.",
        "",
        "## k-means (seed 003 Table 6: k and centroid selection)",
        "",
    ]
    cols = [(s, i) for s in spaces for i in inits]
    lines.append("| k | " + " | ".join(f"{i} {s.upper()}" for s, i in cols) + " |")
    lines.append("|---" * (len(cols) + 1) + "|")
    lowered = 0
    for k in ks:
        row = [_cell(find(algorithm="kmeans", space=s, k=k, init=i)) for s, i in cols]
        lowered = max([lowered] + [c["k_lowered"] for c in cfgs if c.get("k") == k])
        lines.append(f"| {k} | " + " | ".join(row) + " |")
    lines += ["", "k is lowered to the number of distinct fruits where it exceeds it (then every "
              "fruit is its own group); for the largest k that happened in "
              f"{lowered} frames.", ""]  # fmt: skip
    lines += ["## MeanShift (seed 003 §3.2: ARI stable for 30-50 px; §4: average ARI "
              f"{PAPER_MEANSHIFT_ARI})", ""]  # fmt: skip
    for s in spaces:
        ms = [c for c in cfgs if c["algorithm"] == "meanshift" and c["space"] == s]
        unit = "px" if s == "2d" else "m"
        heads = [f"{c['bandwidth']:g} {unit}" if c["bandwidth"] is not None else "estimated"
                 for c in ms]  # fmt: skip
        paper = f" {PAPER_MEANSHIFT_ARI} |" if s == "2d" else " — |"
        lines += [f"| {s.upper()} bandwidth | " + " | ".join(heads) + " | paper |",
                  "|---" * (len(ms) + 2) + "|",
                  "| ARI | " + " | ".join(_cell(c) for c in ms) + " |" + paper, ""]  # fmt: skip
    fell = max((c["fell_back_2d"] for c in cfgs), default=0)
    if "3d" in spaces:
        lines.append(f"3D: camera-frame fruit centres, metres (the paper had no depth, §3.6); "
                     f"frames without any 3D centre fell back to 2D: {fell}.")  # fmt: skip
    return "\n".join(lines) + "\n"


def write_grouping_report(out_dir: str | Path, study: dict[str, Any]) -> dict[str, Path]:
    """``table.md`` (:func:`grouping_table`, with the command and the machine) and
    ``records.json`` (one record per configuration, with the study's frame counts) in
    ``out_dir``; returns their paths."""
    from pickpoint.eval.report import write_records_table

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = {k: v for k, v in study.items() if k != "configs"}
    records = [{**meta, **c} for c in study["configs"]]
    table = write_records_table(out, "Seed 003 §3.2: grouping lychee fruits into clusters",
                                grouping_table(study), records)  # fmt: skip
    return {"table": table, "records": out / "records.json"}


def run_grouping_command(args: Any) -> int:
    """``pickpoint experiment scm-grouping --data D [--model DET.pt] [--split test]``: Table 6
    and the bandwidth sweep on the labelled fruits (``--model`` given: on its detections)."""
    data = Path(args.data)
    data = data.parent if data.suffix in (".yaml", ".yml") else data
    out = Path(args.out or "runs/experiment/scm-grouping")
    source = "model" if getattr(args, "model", None) else "truth"
    study = run_grouping_study(data, out, args.split, source, getattr(args, "model", None))
    print((out / "table.md").read_text(encoding="utf-8"))
    return 0 if study else 1
