"""Experiment runners: the seed 000 ablation (Table 1) and model comparison (Table 2).

Every row is trained with identical settings on the same data, then scored by pickpoint's
COCO-protocol metrics on the test split (:mod:`pickpoint.eval.coco`). Runs are resumable: a
row whose ``metrics.json`` exists is not trained again.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.eval.coco import STRICT_SIGMA, average_precision
from pickpoint.eval.dataset import SplitData, absolute_data_yaml, load_split
from pickpoint.eval.instances import Instances
from pickpoint.eval.points import point_errors

__all__ = [
    "Row",
    "ABLATION_GRID",
    "COMPARE_DEFAULT",
    "evaluate_model",
    "run_rows",
    "METRIC_COLUMNS",
]


@dataclass(frozen=True)
class Row:
    """One experiment row: a display name, a model, its input channels and keypoint loss."""

    name: str
    model: str
    channels: int
    kpt_loss: str = "oks"


#: Seed 000 Table 1: D = RGB-D input, S = C2f-Star, C = coordinate attention, L = L1 loss.
ABLATION_GRID: tuple[Row, ...] = (
    Row("Baseline", "yolov8n-pose-rgb", 3),
    Row("+D", "yolov8n-pose-rgbd", 4),
    Row("+S", "yolov8n-pose-s-rgb", 3),
    Row("+C", "yolov8n-pose-c-rgb", 3),
    Row("+L", "yolov8n-pose-rgb", 3, "l1"),
    Row("+D+S", "yolov8n-pose-s-rgbd", 4),
    Row("+S+C", "yolov8n-pose-sc-rgb", 3),
    Row("+D+C", "yolov8n-pose-c-rgbd", 4),
    Row("+D+S+C", "yolov8n-pose-sc-rgbd", 4),
    Row("Full (StarBL-YOLO)", "starbl-yolo", 4, "l1"),
)

#: Seed 000 Table 2 (the RGB-D-capable subset we can build without pretrained weights).
COMPARE_DEFAULT = ("yolov8n-pose-rgbd", "yolo11n-pose", "yolo12n-pose", "starbl-yolo")

METRIC_COLUMNS = (
    ("P-mAP50", "p_map50"),
    ("P-mAP50-95", "p_map50_95"),
    ("NP-mAP50", "np_map50"),
    ("NP-mAP50-95", "np_map50_95"),
    ("PP-mAP50", "pp_map50"),
    ("PP-mAP50-95", "pp_map50_95"),
    (f"PP-AP50 σ={STRICT_SIGMA:g}", "pp_strict_map50"),
    (f"PP-AP50-95 σ={STRICT_SIGMA:g}", "pp_strict_map50_95"),
    ("PCK@5", "pck5"),
    ("PCK@10", "pck10"),
    ("PCK@20", "pck20"),
    ("RMSE", "rmse_px"),
    ("R²", "r2"),
    ("Params (M)", "params_m"),
    ("GFLOPs", "gflops"),
)


def build_model(name: str, channels: int, cfg_dir: Path):
    """A pickpoint model by packaged name, or a stock Ultralytics pose YAML (``yolo11n-pose``)
    rebuilt for ``channels`` inputs, 2 classes and 1 keypoint."""
    from pickpoint.models import PickpointYOLO, model_names

    if name in model_names():
        return PickpointYOLO(name, channels=channels)
    import yaml
    from ultralytics.nn.tasks import yaml_model_load

    try:
        cfg = yaml_model_load(name if name.endswith(".yaml") else f"{name}.yaml")
    except FileNotFoundError as exc:
        raise ConfigError(
            f"unknown model {name!r} (neither packaged nor an Ultralytics YAML)"
        ) from exc
    cfg.update(channels=channels, nc=2, kpt_shape=[1, 3])
    cfg.pop("yaml_file", None)
    cfg_dir.mkdir(parents=True, exist_ok=True)
    path = cfg_dir / f"{Path(name).stem}-{channels}ch.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return PickpointYOLO(str(path))


def predict_split(model, split: SplitData, imgsz: int, channels: int, conf: float = 0.001):
    """Predictions for every image of the split as :class:`Instances` (corner-origin px)."""
    preds = []
    for i in range(len(split.images)):
        res = model.predict(split.read(i, channels), imgsz=imgsz, conf=conf, verbose=False)[0]
        preds.append(Instances.from_ultralytics(res))
    return preds


def table_metrics(
    preds: Sequence[Instances],
    ground_truth: Sequence[Instances],
    model=None,
    conf_points: float = 0.25,
    sigma: float = STRICT_SIGMA,
) -> tuple[dict[str, float], dict[str, Any]]:
    """Seed 000 Table 1 metrics of predictions (scored at conf >= 0.001) against ground truth.

    Box AP per class (0 = pickable, 1 = non-pickable), keypoint AP of the pickable class
    (PP, Ultralytics' sigma 1 for comparability with the paper) and beside it the strict
    measures (docs/decisions.md, "Picking-point metrics"): OKS-AP with keypoint ``sigma`` and
    PCK at 5/10/20 px over the labelled points; pixel RMSE / R² / share within 40 px of the
    picking points of predictions with confidence >= ``conf_points`` (PCK uses the same), and
    the model's fused complexity at 640 px when given. Returns (metrics, raw curves and errors).
    """
    from pickpoint.eval.efficiency import complexity

    box = average_precision(preds, ground_truth, "bbox", class_ids=[0, 1])
    kpt = average_precision(preds, ground_truth, "keypoints", class_ids=[0])
    strict = average_precision(preds, ground_truth, "keypoints", class_ids=[0], sigmas=[sigma])
    confident = [p.select(p.scores >= conf_points) for p in preds]
    pts = point_errors(confident, ground_truth)
    metrics = {
        "p_map50": box.map50(0),
        "p_map50_95": box.map50_95(0),
        "np_map50": box.map50(1),
        "np_map50_95": box.map50_95(1),
        "pp_map50": kpt.map50(0),
        "pp_map50_95": kpt.map50_95(0),
        "pp_strict_map50": strict.map50(0),
        "pp_strict_map50_95": strict.map50_95(0),
        "strict_sigma": float(sigma),
        "pck5": pts.pck(5),
        "pck10": pts.pck(10),
        "pck20": pts.pck(20),
        "rmse_px": pts.rmse_px,
        "r2": pts.r2,
        "within_40px": pts.within(40),
        "matched_points": int(pts.error_px.size),
    }
    if model is not None:
        cx = complexity(model, 640)
        metrics.update(params_m=cx.params_m, gflops=cx.gflops)
    raw = {"box_precision": box.precision, "errors_px": pts.error_px, "predictions": preds}
    return metrics, raw


def evaluate_model(
    model, split: SplitData, imgsz: int, channels: int, conf_points: float = 0.25
) -> tuple[dict[str, float], dict[str, Any]]:
    """:func:`table_metrics` of ``model`` on the images of ``split``."""
    preds = predict_split(model, split, imgsz, channels)
    return table_metrics(preds, split.ground_truth, model, conf_points)


@dataclass
class RunSettings:
    """Identical training settings for every row."""

    epochs: int = 100
    imgsz: int = 640
    batch: int = 16
    workers: int = 0
    device: str = "cpu"
    extra: dict[str, Any] = field(default_factory=dict)
    #: Form of seed 000's L1 loss in the rows marked L (``l1`` | ``l1-px``); the rows carry it,
    #: it is recorded here so that one folder never mixes the two forms.
    l1_form: str = "l1"


def _finished(last_pt: Path) -> bool:
    """True when ``last.pt`` is a completed run (Ultralytics strips it and sets epoch -1)."""
    from pickpoint.models.checkpoints import load_checkpoint_dict

    if not last_pt.is_file():
        return False
    return load_checkpoint_dict(last_pt).get("epoch", 0) == -1  # restricted loading


def run_rows(
    rows: Sequence[Row],
    data_yaml: str | Path,
    out: str | Path,
    settings: RunSettings,
    seeds: Sequence[int] = (0,),
    log: Callable[[str], None] = print,
    train: bool = True,
) -> list[dict[str, Any]]:
    """Train and evaluate every (row, seed); returns one record per finished run.

    Resumable at three levels: a run with ``metrics.json`` is reused as is; a finished
    ``last.pt`` is evaluated without training; an interrupted one resumes training.
    ``train=False`` only collects what is finished (for a report while runs go on).
    """
    from pickpoint.models import PickpointYOLO

    out = Path(out).resolve()  # Ultralytics puts a relative project under runs/<task>/
    out.mkdir(parents=True, exist_ok=True)
    # Finished rows are only reused under identical settings: mixing schedules in one table
    # would compare unlike with unlike.
    stamp = out / "settings.json"
    current = {**asdict(settings), "data": str(Path(data_yaml).resolve())}
    if stamp.is_file():
        earlier = {"l1_form": "l1", **json.loads(stamp.read_text())}  # older stamps: l1
        if earlier != json.loads(json.dumps(current)):
            raise ConfigError(
                f"{out} holds runs made with other settings ({earlier}); use another --out "
                "or the same settings"
            )
    else:
        stamp.write_text(json.dumps(current, indent=2))
    yamls = {
        ch: absolute_data_yaml(data_yaml, out / f"data_{ch}ch.yaml", channels=ch) for ch in (3, 4)
    }
    split: SplitData | None = None  # read on first evaluation, not for a report-only pass
    records = []
    total = len(rows) * len(seeds)
    k = 0
    for row in rows:
        for seed in seeds:
            k += 1
            run_dir = out / "runs" / f"{_slug(row.name)}-s{seed}"
            done = run_dir / "metrics.json"
            last = run_dir / "weights" / "last.pt"
            if done.is_file():
                log(f"[{k}/{total}] {row.name} seed {seed}: done earlier, reusing {done}")
                records.append(json.loads(done.read_text()))
                continue
            if not train:
                continue
            if _finished(last):
                log(f"[{k}/{total}] {row.name} seed {seed}: trained earlier, evaluating {last}")
            elif last.is_file():
                log(f"[{k}/{total}] {row.name} seed {seed}: resuming {last}")
                PickpointYOLO(str(last)).train(resume=True)
            else:
                log(f"[{k}/{total}] {row.name} seed {seed}: training {row.model} "
                    f"({row.channels} ch, {row.kpt_loss} keypoint loss)")  # fmt: skip
                model = build_model(row.model, row.channels, out / "cfg")
                model.train(
                    data=str(yamls[row.channels]), epochs=settings.epochs, imgsz=settings.imgsz,
                    batch=settings.batch, workers=settings.workers, device=settings.device,
                    seed=seed, deterministic=True, project=str(run_dir.parent),
                    name=run_dir.name, exist_ok=True, plots=False, val=False, verbose=False,
                    kpt_loss=row.kpt_loss, **settings.extra,
                )  # fmt: skip
            if split is None:
                split = load_split(yamls[4], "test")
                if not split.images:
                    raise ConfigError(f"{data_yaml}: the test split is empty")
            trained = PickpointYOLO(str(last))
            metrics, raw = evaluate_model(trained, split, settings.imgsz, row.channels)
            rec = {"row": row.name, "seed": seed, **asdict(row), **metrics}
            np.save(run_dir / "box_precision.npy", raw["box_precision"])
            np.save(run_dir / "errors_px.npy", raw["errors_px"])
            done.write_text(json.dumps(rec, indent=2))
            records.append(rec)
    return records


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name).strip("_").lower() or "row"
