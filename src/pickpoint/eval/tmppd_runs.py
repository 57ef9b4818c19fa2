"""``pickpoint experiment tmppd-ablation | tmppd-compare | tmppd-convs``: seed 001 Tables 3-5.

Every row is trained from scratch with identical settings on the same tomato data (``pickpoint
synth --task tomato``, seed 001 §2.2) and scored by the same code on the test split
(:func:`pickpoint.eval.seed001.tmppd_metrics`): params / GFLOPs at 640 px as built (seed 001's
figures are Ultralytics' unfused summary, docs/decisions.md), weight-file MB, P / R / F1,
mAP-kp@0.5 (Eq. 2) beside COCO keypoint AP50, the pedicel point p1's median error and share
within 40 px at 640 px equivalent (Fig. 12), and FPS on this machine's CPU. Then
:mod:`pickpoint.eval.tmppd_claims` states, per paper claim, whether the numbers support it.

Rows (:data:`STUDIES`): **tmppd-ablation** = Table 4 (YOLOv8s, v1 +DWConv, v2 +CBAM, v3 +CARAFE,
v4 = YOLO-TMPPD); **tmppd-convs** = Table 3's convolutions that Ultralytics ships (YOLOv8,
DWConv, GhostConv); **tmppd-compare** = Table 5: by default the pose configs Ultralytics 8.4 ships
at scale s (YOLOv8s/11s/12s/26s-pose) and YOLO-TMPPD; the paper's YOLOv3/5/6/9/10 rows (their
detection YAMLs with the Detect head swapped for Pose, which reproduces the paper's counts for
v3, v5 and v6) are available with ``--rows``.

Training: seed 001 §3.1.2's recipe (:data:`pickpoint.models.factory.RECIPE_SEED001`: SGD, lr0
0.01, weight decay 0.005, 3 warm-up epochs at momentum 0.8, then 0.937, from scratch, NMS IoU
0.3 - also at evaluation) with a CPU budget instead of 300 epochs x 16 at 640 px:
:data:`CPU_BUDGET` (20 epochs, 320 px, batch 8), and ``nbs = batch`` so that a small set gets an
optimizer step per batch (Ultralytics' nominal batch 64 would accumulate 8 batches). Runs are
resumable as :func:`pickpoint.eval.experiments.run_rows`: a row with ``metrics.json`` is reused,
a finished ``last.pt`` is evaluated, an interrupted one resumes; one folder holds one setting.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError

__all__ = ["CPU_BUDGET", "STUDIES", "Study", "TmppdRow", "TmppdSettings", "add_arguments",
           "run_tmppd", "run_tmppd_command"]  # fmt: skip

#: The CPU budget that replaces seed 001's 300 epochs x batch 16 at 640 px (module docstring).
CPU_BUDGET: dict[str, int] = {"epochs": 20, "imgsz": 320, "batch": 8}


@dataclass(frozen=True)
class TmppdRow:
    """A table row: stable ``key`` (claims refer to it), display name, model (a packaged name or
    an Ultralytics YAML such as ``yolo11s-pose.yaml``; a detection YAML gets a Pose head), and
    the paper's figures for it."""

    key: str
    name: str
    model: str
    paper: dict[str, float] = field(default_factory=dict)


def _p(params, gflops, mb, kp, p=None, r=None, f1=None, fps=None) -> dict[str, float]:
    vals = {"params_m": params, "gflops": gflops, "weights_mb": mb, "map_kp50": kp, "p": p,
            "r": r, "f1_all": f1, "fps": fps}  # fmt: skip
    return {k: v for k, v in vals.items() if v is not None}


_V8 = "yolov8s-pose-tomato"
_ABLATION = (
    TmppdRow("v8", "YOLOv8s", _V8, _p(11.42, 29.6, 22, 93.12)),
    TmppdRow("v1", "YOLO-TMPPD(v1) +DWConv", "yolo-tmppd-v1", _p(9.86, 25.9, 19, 92.57)),
    TmppdRow("v2", "YOLO-TMPPD(v2) +DWConv +CBAM", "yolo-tmppd-v2", _p(10.27, 26.3, 19.8, 95.84)),
    TmppdRow("v3", "YOLO-TMPPD(v3) +DWConv +CARAFE", "yolo-tmppd-v3", _p(10.03, 26.2, 19.3, 94.73)),
    TmppdRow("v4", "YOLO-TMPPD(v4)", "yolo-tmppd", _p(10.44, 26.6, 20.1, 97.55)),
)
_CONVS = (
    TmppdRow("v8", "YOLOv8", _V8, _p(11.42, 29.6, 22, 93.12)),
    TmppdRow("dwconv", "YOLO-DWConv", "yolo-tmppd-v1", _p(9.87, 25.9, 19, 92.57)),
    TmppdRow("ghostconv", "YOLO-GhostConv", "yolo-tmppd-ghostconv", _p(10.65, 27.8, 20.5, 92.44)),
)
_COMPARE = (
    TmppdRow("v8-pose", "YOLOv8s-pose", "yolov8s-pose.yaml",
             _p(11.42, 29.6, 22, 93.12, 88.36, 90.74, 89.54, 298.2)),
    TmppdRow("11-pose", "YOLO11s-pose", "yolo11s-pose.yaml"),
    TmppdRow("12-pose", "YOLO12s-pose", "yolo12s-pose.yaml"),
    TmppdRow("26-pose", "YOLO26s-pose", "yolo26s-pose.yaml"),
    TmppdRow("tmppd", "YOLO-TMPPD", "yolo-tmppd",
             _p(10.44, 26.6, 20.1, 97.55, 97.26, 93.89, 94.02, 336.2)),
    # the paper's other rows: Ultralytics' detection YAMLs with a Pose head (not run by default)
    TmppdRow("v3-pose", "YOLOv3-pose", "yolov3.yaml",
             _p(104.82, 286.9, 200, 92.89, 92.63, 87.11, 89.79, 129.8)),
    TmppdRow("v5-pose", "YOLOv5s-pose", "yolov5s.yaml",
             _p(9.41, 25, 18.2, 93.45, 88.93, 93.36, 91.09, 355.4)),
    TmppdRow("v6-pose", "YOLOv6s-pose", "yolov6s.yaml",
             _p(16.37, 44.5, 31.4, 93.04, 93.21, 87.48, 90.25, 229.1)),
    TmppdRow("v9-pose", "YOLOv9s-pose", "yolov9s.yaml",
             _p(18.51, 69.4, 37.6, 91.06, 88.78, 89.19, 88.98, 244.5)),
    TmppdRow("v10-pose", "YOLOv10s-pose", "yolov10s.yaml",
             _p(9.2, 26.1, 21.9, 92.47, 87.73, 89.19, 88.45, 371.1)),
)  # fmt: skip


@dataclass(frozen=True)
class Study:
    """One experiment: its title, every row it knows and the keys run by default."""

    title: str
    rows: tuple[TmppdRow, ...]
    default: tuple[str, ...]


STUDIES: dict[str, Study] = {
    "tmppd-ablation": Study("YOLO-TMPPD ablation (seed 001 Table 4 layout)", _ABLATION,
                            tuple(r.key for r in _ABLATION)),
    "tmppd-convs": Study("Backbone convolutions (seed 001 Table 3 layout)", _CONVS,
                         tuple(r.key for r in _CONVS)),
    "tmppd-compare": Study("Pose models compared (seed 001 Table 5 layout)", _COMPARE,
                           ("v8-pose", "11-pose", "12-pose", "26-pose", "tmppd")),
}  # fmt: skip


@dataclass
class TmppdSettings:
    """Identical settings for every row: budget, operating confidence (``None`` = best mean F1,
    :func:`pickpoint.eval.seed001.best_conf`), latency runs, other Ultralytics arguments."""

    epochs: int = CPU_BUDGET["epochs"]
    imgsz: int = CPU_BUDGET["imgsz"]
    batch: int = CPU_BUDGET["batch"]
    workers: int = 0
    device: str = "cpu"
    conf: float | None = None
    fps_runs: int = 20
    extra: dict[str, Any] = field(default_factory=dict)

    def train_args(self) -> dict[str, Any]:
        from pickpoint.models.factory import RECIPE_SEED001

        budget = {"epochs": self.epochs, "imgsz": self.imgsz, "batch": self.batch,
                  "nbs": self.batch, "workers": self.workers, "device": self.device}  # fmt: skip
        return {**RECIPE_SEED001, **budget, **self.extra}


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_").lower() or "row"


def build_row_model(row: TmppdRow, cfg_dir: Path):
    """The row's untrained network: a packaged model, or an Ultralytics YAML rebuilt for seed
    001's 4 classes, 4 keypoints and RGB (a Detect / v10Detect head becomes Pose)."""
    from pickpoint.models import PickpointYOLO, model_names

    if row.model in model_names():
        return PickpointYOLO(row.model)
    import yaml
    from ultralytics.nn.tasks import yaml_model_load

    try:
        cfg = yaml_model_load(row.model)
    except FileNotFoundError as exc:
        raise ConfigError(f"row {row.key}: {row.model!r} is neither a packaged model nor an "
                          "Ultralytics YAML") from exc  # fmt: skip
    cfg.pop("yaml_file", None)
    last = cfg["head"][-1]
    if last[2] in ("Detect", "v10Detect"):
        cfg["head"][-1] = [last[0], last[1], "Pose", ["nc", "kpt_shape"]]
    cfg.update(nc=4, kpt_shape=[4, 3], channels=3, input_encoding="rgb")
    cfg_dir.mkdir(parents=True, exist_ok=True)
    path = cfg_dir / f"{Path(row.model).stem}-tomato.yaml"  # keeps the scale letter in the name
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return PickpointYOLO(str(path))


def _counts(model) -> dict[str, float]:
    """Params / GFLOPs at 640 px as built (the paper's basis) and fused."""
    from ultralytics.utils.torch_utils import get_flops, get_num_params

    from pickpoint.eval.efficiency import complexity

    net = model.model
    fused = complexity(model, 640)
    return {
        "params_m": round(get_num_params(net) / 1e6, 3),
        "gflops": round(float(get_flops(net, 640)), 2),
        "fused_params_m": round(fused.params_m, 3),
        "fused_gflops": round(fused.gflops, 2),
    }


def evaluate_row(model, weights: Path, split, settings: TmppdSettings) -> dict[str, Any]:
    """Counts, weight MB, :func:`~pickpoint.eval.seed001.tmppd_metrics` on ``split`` and FPS."""
    from pickpoint.eval.efficiency import measure_latency, weight_size_mb
    from pickpoint.eval.instances import Instances
    from pickpoint.eval.seed001 import tmppd_metrics
    from pickpoint.models.factory import RECIPE_SEED001
    from pickpoint.rgbd.images import image_size

    rec: dict[str, Any] = {**_counts(model), "weights_mb": round(weight_size_mb(weights), 2)}
    iou, sz = RECIPE_SEED001["iou"], settings.imgsz
    preds = [Instances.from_ultralytics(model.predict(split.read(i, 3), imgsz=sz, conf=0.001,
                                                      iou=iou, verbose=False)[0])
             for i in range(len(split.images))]  # fmt: skip
    sides = [max(image_size(p)) for p in split.images]
    rec.update(tmppd_metrics(preds, split.ground_truth, sides, settings.conf))
    rec["px_scale"] = [round(640 / s, 4) for s in sorted(set(sides))]
    rec["n_gt_kp"] = int(sum(int((g.classes < 3).sum()) for g in split.ground_truth))
    rec["n_gt_all"] = int(sum(len(g) for g in split.ground_truth))
    img = split.read(0, 3)
    lat = measure_latency(lambda: model.predict(img, imgsz=sz, conf=0.25, iou=iou, verbose=False),
                          runs=settings.fps_runs, warmup=2)  # fmt: skip
    rec.update(fps_cpu=round(lat.fps, 1), latency_ms=round(lat.median_ms, 2))
    return rec


def _check_tomato_data(data_yaml: Path) -> None:
    from pickpoint.eval.dataset import resolve_data_yaml

    data, _ = resolve_data_yaml(data_yaml)
    names = data.get("names") or {}
    if list(data.get("kpt_shape") or []) != [4, 3] or len(names) != 4:
        raise ConfigError(f"{data_yaml}: seed 001 experiments need the tomato pose data (4 "
                          f"classes, kpt_shape [4, 3]), got {len(names)} classes, kpt_shape "
                          f"{data.get('kpt_shape')}; write it with pickpoint synth --task tomato "
                          "--encoding rgb")  # fmt: skip


def run_tmppd(
    study: str,
    rows: Sequence[TmppdRow],
    data_yaml: str | Path,
    out: str | Path,
    settings: TmppdSettings,
    seeds: Sequence[int] = (0,),
    log: Callable[[str], None] = print,
    train: bool = True,
) -> list[dict[str, Any]]:
    """Train (or reuse) and evaluate every (row, seed); one record per finished run.

    ``train=False`` only collects runs that have ``metrics.json``.
    """
    from pickpoint.eval.dataset import absolute_data_yaml, load_split
    from pickpoint.eval.experiments import _finished
    from pickpoint.models import PickpointYOLO

    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    _check_tomato_data(Path(data_yaml))
    stamp = out / "settings.json"
    current = json.loads(json.dumps({"study": study, **asdict(settings),
                                     "data": str(Path(data_yaml).resolve())}))  # fmt: skip
    if stamp.is_file():
        earlier = json.loads(stamp.read_text())
        if earlier != current:
            raise ConfigError(f"{out} holds runs made with other settings ({earlier}); use "
                              "another --out or the same settings")  # fmt: skip
    else:
        stamp.write_text(json.dumps(current, indent=2))
    data = absolute_data_yaml(data_yaml, out / "data.yaml")
    split = None
    records, total, k = [], len(rows) * len(seeds), 0
    for row in rows:
        for seed in seeds:
            k += 1
            run_dir = out / "runs" / f"{_slug(row.key)}-s{seed}"
            done, last = run_dir / "metrics.json", run_dir / "weights" / "last.pt"
            head = f"[{k}/{total}] {row.name} seed {seed}"
            if done.is_file():
                log(f"{head}: done earlier, reusing {done}")
                records.append(json.loads(done.read_text()))
                continue
            if not train:
                continue
            if _finished(last):
                log(f"{head}: trained earlier, evaluating {last}")
            elif last.is_file():
                log(f"{head}: resuming {last}")
                PickpointYOLO(str(last)).train(resume=True)
            else:
                log(f"{head}: training {row.model}")
                build_row_model(row, out / "cfg").train(
                    data=str(data), seed=seed, deterministic=True, project=str(run_dir.parent),
                    name=run_dir.name, exist_ok=True, plots=False, val=False, verbose=False,
                    recipe=False, **settings.train_args(),
                )  # fmt: skip
            if split is None:
                split = load_split(data, "test")
                if not split.images:
                    raise ConfigError(f"{data_yaml}: the test split is empty")
            rec = {"row": row.name, "key": row.key, "model": row.model, "seed": seed,
                   **evaluate_row(PickpointYOLO(str(last)), last, split, settings)}  # fmt: skip
            log(f"    mAP-kp@0.5 {rec['map_kp50']:.3f}  COCO kp AP50 {rec['coco_kp_ap50']:.3f}  "
                f"F1 {rec['f1']:.3f}  p1<40px {rec['p1_within_40']:.3f}")  # fmt: skip
            done.write_text(json.dumps(rec, indent=2))
            records.append(rec)
    return records


def add_arguments(p) -> None:
    """The tmppd-* options of ``pickpoint experiment`` (argparse only: registration stays cheap)."""
    p.add_argument(
        "--conf",
        type=float,
        default=None,
        help="tmppd-*: operating confidence of P/R/F1, Eq. 2 and Fig. 12 (default: the best "
        "mean F1 on the test split); scm-conditions: of the subsets' P/R/F1 (default: "
        "Ultralytics' F1-optimal confidence on the whole test split)",
    )
    p.add_argument("--fps-runs", type=int, default=20, help="tmppd-*: timed CPU predictions")


def _select(study: Study, wanted: Sequence[str] | None) -> list[TmppdRow]:
    if not wanted:
        return [r for r in study.rows if r.key in study.default]
    by = {**{r.model: r for r in study.rows}, **{r.name: r for r in study.rows},
          **{r.key: r for r in study.rows}}  # fmt: skip
    unknown = [w for w in wanted if w not in by]
    if unknown:
        raise ConfigError(f"unknown rows {unknown}; rows are {[r.key for r in study.rows]}")
    return list({by[w].key: by[w] for w in wanted}.values())


def run_tmppd_command(args: Any) -> int:
    """The ``experiment tmppd-*`` commands (registered in :mod:`pickpoint.eval.commands`)."""
    import yaml

    from pickpoint.eval.report import command_line, write_records_table
    from pickpoint.eval.tmppd_claims import verdicts, verdicts_markdown
    from pickpoint.eval.tmppd_report import tmppd_tables, write_histogram_plot

    study = STUDIES[args.kind]
    extra = {k: yaml.safe_load(v) for k, _, v in (s.partition("=") for s in args.set or [])}
    settings = TmppdSettings(
        epochs=args.epochs or CPU_BUDGET["epochs"], imgsz=args.imgsz or CPU_BUDGET["imgsz"],
        batch=args.batch or CPU_BUDGET["batch"], workers=args.workers, device=args.device,
        conf=args.conf, fps_runs=args.fps_runs, extra=extra,
    )  # fmt: skip
    out = Path(args.out or f"runs/experiment/{args.kind}").resolve()
    todo = _select(study, args.rows)
    if not args.report_only:
        run_tmppd(args.kind, todo, args.data, out, settings, args.seeds)
    # the report lists every finished row of the study, also those of earlier --rows calls
    records = run_tmppd(args.kind, study.rows, args.data, out, settings, args.seeds,
                        log=lambda _: None, train=False)  # fmt: skip
    if not records:
        raise ConfigError(f"{out}: no finished runs to report yet")
    found = verdicts(args.kind, records)
    table = tmppd_tables(records, study, settings) + "\n" + verdicts_markdown(found)
    path = write_records_table(out, study.title, table, records)
    (out / "verdicts.json").write_text(json.dumps([asdict(v) for v in found], indent=2))
    (out / "command.txt").write_text(command_line() + "\n")
    write_histogram_plot(records, out / "p1_histogram.png")
    print(table)
    print(f"report: {path}")
    return 0
