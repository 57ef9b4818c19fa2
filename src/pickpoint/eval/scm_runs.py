"""``pickpoint experiment scm-ablation | scm-seeds | scm-conditions``: seed 003 §3.1, Tables 2-5.

Every row is trained from scratch with identical settings on the same detection data (the lychee
set, or any Ultralytics detection set with a ``test`` split) and scored by the same code on the
test split: Ultralytics' validator (``model.val(split="test")``, the basis of the paper's P, R
and mAP) for P, R, F1, mAP50, mAP50-95; pickpoint's COCO box AP beside it; fused params / GFLOPs
at 640 px (§3.5: ~23 GFLOPs). :mod:`pickpoint.eval.scm_claims` then judges each paper claim.

* **scm-ablation** (Table 5): YOLO11s (Ultralytics' ``yolo11s.yaml``, 1 class, CIoU), +SimAM
  (``yolo-scm-simam``), +SimAM +CMUNeXt (``yolo-scm`` with ``box_loss=ciou``), +SimAM +CMUNeXt
  +MPDIoU = YOLO-SCM (``yolo-scm``, MPDIoU);
* **scm-seeds** (Table 4): YOLO11s and YOLO-SCM trained with seeds 0, 42, 100 (§3.1; default);
  mean ± sample standard deviation (``ddof=1``);
* **scm-conditions** (Tables 2-3): both models on test subsets by light (``low``, ``strong``,
  ``shadow``) and occlusion (``fruit``, ``leaf``) from ``<data>/raw/<image stem>.json`` ->
  ``"lychee": {"light", "occlusion"}`` (:func:`subset_indices`); P / R / F1 counted by
  :func:`pickpoint.eval.matching.detection_counts` (IoU >= 0.5) at one confidence per model:
  the F1-optimal one of Ultralytics' validator on the whole test split (:func:`f1_optimal_conf`)
  unless ``--conf`` fixes it. ``--reuse DIR`` evaluates finished runs of a scm-seeds /
  scm-ablation folder with the same settings and data instead of training them again.

Training: :data:`pickpoint.models.factory.RECIPE_DEFAULT` (SGD, lr0 0.01, from scratch; the seed
gives no detector recipe, its SGD / 0.01 in §3.3 is DeepLab's) on a CPU budget
(:data:`CPU_BUDGET`) with ``nbs = batch``. Resumable as :func:`pickpoint.eval.experiments.run_rows`:
a row with ``metrics.json`` is reused, a finished ``last.pt`` evaluated, an interrupted one
resumed; one folder holds one setting (``settings.json``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError
from pickpoint.eval.scm_scoring import (
    LIGHTS,
    OCCLUSIONS,
    PAPER_SUBSETS,
    evaluate_row,
    f1_optimal_conf,
    read_subset_tags,
    subset_indices,
)

__all__ = ["CPU_BUDGET", "LIGHTS", "OCCLUSIONS", "PAPER_SUBSETS", "STUDIES", "ScmRow",
           "ScmSettings", "Study", "add_arguments", "f1_optimal_conf", "read_subset_tags",
           "run_scm", "run_scm_command", "subset_indices"]  # fmt: skip

#: The CPU budget that replaces a GPU schedule (module docstring); ``--epochs/--imgsz/--batch``.
CPU_BUDGET: dict[str, int] = {"epochs": 20, "imgsz": 320, "batch": 8}
#: Seed 003 §3.1: "multiple independent training runs using different random seeds (0, 42, 100)".
TABLE4_SEEDS: tuple[int, ...] = (0, 42, 100)
#: Seed 003 §3.1 / §4: YOLO-SCM's headline figures (%), and §3.5's ~23 GFLOPs.
PAPER_SCM: dict[str, float] = {"p": 84.3, "r": 73.2, "map50": 81.6, "gflops": 23.0}


@dataclass(frozen=True)
class ScmRow:
    """A table row: stable ``key`` (claims refer to it), display name, model (a packaged name
    or Ultralytics' ``yolo11s.yaml``), the box loss it trains with and the paper's figures."""

    key: str
    name: str
    model: str
    box_loss: str
    paper: dict[str, float] = field(default_factory=dict)


_BASE = ScmRow("yolo11s", "YOLO11s", "yolo11s.yaml", "ciou")
_SCM = ScmRow("yolo-scm", "YOLO-SCM", "yolo-scm", "mpdiou", PAPER_SCM)
_ABLATION = (_BASE, ScmRow("simam", "+SimAM", "yolo-scm-simam", "ciou"),
             ScmRow("simam-cmunext", "+SimAM +CMUNeXt", "yolo-scm", "ciou"),
             ScmRow("yolo-scm", "+SimAM +CMUNeXt +MPDIoU (YOLO-SCM)", "yolo-scm", "mpdiou",
                    PAPER_SCM))  # fmt: skip


@dataclass(frozen=True)
class Study:
    """One experiment: title, rows, default seeds and whether it scores the subsets."""

    title: str
    rows: tuple[ScmRow, ...]
    seeds: tuple[int, ...] = (0,)
    subsets: bool = False


STUDIES: dict[str, Study] = {
    "scm-ablation": Study("YOLO-SCM ablation (seed 003 Table 5 layout)", _ABLATION),
    "scm-seeds": Study("Training seeds 0, 42, 100 (seed 003 Table 4 layout)", (_BASE, _SCM),
                       TABLE4_SEEDS),
    "scm-conditions": Study("Light and occlusion subsets (seed 003 Tables 2-3 layout)",
                            (_BASE, _SCM), subsets=True),
}  # fmt: skip


@dataclass
class ScmSettings:
    """Identical settings for every row: budget, operating confidence of the subsets (``None``
    = each model's F1-optimal one, :func:`f1_optimal_conf`) and other Ultralytics arguments."""

    epochs: int = CPU_BUDGET["epochs"]
    imgsz: int = CPU_BUDGET["imgsz"]
    batch: int = CPU_BUDGET["batch"]
    workers: int = 0
    device: str = "cpu"
    conf: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def train_args(self) -> dict[str, Any]:
        from pickpoint.models.factory import RECIPE_DEFAULT

        budget = {"epochs": self.epochs, "imgsz": self.imgsz, "batch": self.batch,
                  "nbs": self.batch, "workers": self.workers, "device": self.device}  # fmt: skip
        return {**RECIPE_DEFAULT, **budget, **self.extra}


def build_row_model(row: ScmRow, cfg_dir: Path):
    """The row's untrained network: a packaged model, or an Ultralytics YAML rebuilt for 1 class
    and RGB (written to ``cfg_dir`` under its own name, which carries the scale letter)."""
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
    cfg.update(nc=1, channels=3, input_encoding="rgb", box_loss=row.box_loss)
    cfg_dir.mkdir(parents=True, exist_ok=True)
    path = cfg_dir / Path(row.model).name
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return PickpointYOLO(str(path))


def _check_detection_data(data_yaml: Path) -> None:
    from pickpoint.eval.dataset import resolve_data_yaml

    data, _ = resolve_data_yaml(data_yaml)
    if "kpt_shape" in data:
        raise ConfigError(f"{data_yaml}: seed 003 experiments need a detection dataset (boxes "
                          "only, e.g. pickpoint synth --task lychee), this one has kpt_shape "
                          f"{data['kpt_shape']}")  # fmt: skip
    if not data.get("test"):
        raise ConfigError(f"{data_yaml}: no 'test' split; seed 003 §3.1 scores the test set")


def _stamp(out: Path, study: str, settings: ScmSettings, data_yaml: Path) -> dict[str, Any]:
    """Write or check ``settings.json``: one folder holds one training setting and dataset."""
    current = json.loads(json.dumps({"study": study, "train": settings.train_args(),
                                     "conf": settings.conf if STUDIES[study].subsets else None,
                                     "data": str(Path(data_yaml).resolve())}))  # fmt: skip
    stamp = out / "settings.json"
    if stamp.is_file():
        earlier = json.loads(stamp.read_text())
        if earlier != current:
            raise ConfigError(f"{out} holds runs made with other settings ({earlier}); use "
                              "another --out or the same settings")  # fmt: skip
    else:
        stamp.write_text(json.dumps(current, indent=2))
    return current


def _reusable(dirs: Sequence[Path], current: dict[str, Any], name: str) -> Path | None:
    """A finished ``last.pt`` for run ``name`` in one of the ``--reuse`` folders, which must
    have been trained with the same settings and data."""
    from pickpoint.eval.experiments import _finished

    for d in dirs:
        stamp = d / "settings.json"
        if not stamp.is_file():
            raise ConfigError(f"--reuse {d}: no settings.json there (not a scm-* run folder)")
        other = json.loads(stamp.read_text())
        same = {k: other.get(k) for k in ("train", "data")} == {k: current[k] for k in
                                                                 ("train", "data")}  # fmt: skip
        if not same:
            raise ConfigError(f"--reuse {d}: trained with other settings or data "
                              f"({other.get('train')}, {other.get('data')}); give the same "
                              "--epochs/--imgsz/--batch/--set and --data")  # fmt: skip
        last = d / "runs" / name / "weights" / "last.pt"
        if _finished(last):
            return last
    return None


def run_scm(
    study: str,
    rows: Sequence[ScmRow],
    data_yaml: str | Path,
    out: str | Path,
    settings: ScmSettings,
    seeds: Sequence[int] = (0,),
    reuse: Sequence[str | Path] = (),
    log: Callable[[str], None] = print,
    train: bool = True,
) -> list[dict[str, Any]]:
    """Train (or reuse) and evaluate every (row, seed); one record per finished run.

    ``train=False`` only collects runs that have ``metrics.json``.
    """
    from pickpoint.eval.dataset import absolute_data_yaml, load_split
    from pickpoint.eval.experiments import _finished, _slug
    from pickpoint.models import PickpointYOLO

    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    _check_detection_data(Path(data_yaml))
    current = _stamp(out, study, settings, Path(data_yaml))
    reuse_dirs = [Path(d).resolve() for d in reuse]
    data = absolute_data_yaml(data_yaml, out / "data.yaml")
    split = subsets = None
    records, total, k = [], len(rows) * len(seeds), 0
    for row in rows:
        for seed in seeds:
            k += 1
            name = f"{_slug(row.key)}-s{seed}"
            run_dir = out / "runs" / name
            done, last = run_dir / "metrics.json", run_dir / "weights" / "last.pt"
            head, source = f"[{k}/{total}] {row.name} seed {seed}", study
            if done.is_file():
                log(f"{head}: done earlier, reusing {done}")
                records.append(json.loads(done.read_text()))
                continue
            if not train:
                continue
            other = None if last.is_file() else _reusable(reuse_dirs, current, name)
            if other is not None:
                log(f"{head}: trained in {other.parents[3]}, evaluating {other}")
                stamp = json.loads((other.parents[3] / "settings.json").read_text())
                last, source = other, stamp.get("study", "another folder")
            elif _finished(last):
                log(f"{head}: trained earlier, evaluating {last}")
            elif last.is_file():
                log(f"{head}: resuming {last}")
                PickpointYOLO(str(last)).train(resume=True)
            else:
                log(f"{head}: training {row.model} ({row.box_loss} box loss)")
                build_row_model(row, out / "cfg").train(
                    data=str(data), seed=seed, deterministic=True, project=str(run_dir.parent),
                    name=run_dir.name, exist_ok=True, plots=False, val=False, verbose=False,
                    recipe=False, box_loss=row.box_loss, **settings.train_args(),
                )  # fmt: skip
            if split is None:
                split = load_split(data, "test")
                if not split.images:
                    raise ConfigError(f"{data_yaml}: the test split is empty")
                if STUDIES[study].subsets:
                    subsets = subset_indices(read_subset_tags(split.images, data))
            run_dir.mkdir(parents=True, exist_ok=True)
            rec = {"row": row.name, "key": row.key, "model": row.model, "box_loss": row.box_loss,
                   "seed": seed, "trained_in": source,
                   **evaluate_row(last, data, split, settings, run_dir, subsets)}  # fmt: skip
            log(f"    P {rec['p']:.3f}  R {rec['r']:.3f}  mAP50 {rec['map50']:.3f}  "
                f"mAP50-95 {rec['map50_95']:.3f}")  # fmt: skip
            done.write_text(json.dumps(rec, indent=2))
            records.append(rec)
    return records


class _DefaultSeeds(list):
    """The ``--seeds`` default ``[0]``, marked so that scm-seeds can tell it from a given list."""


def add_arguments(p) -> None:
    """The scm-* options of ``pickpoint experiment`` (argparse only: registration stays cheap).
    Marks the shared ``--seeds`` default (still ``[0]`` for every other kind)."""
    p.add_argument("--reuse", nargs="+", metavar="DIR", default=[], help="scm-*: finished runs "
                   "of these scm-* folders (same settings and data) are evaluated, not trained "
                   "again; e.g. scm-conditions --reuse runs/experiment/scm-seeds")  # fmt: skip
    p.add_argument("--branch-model", dest="branch_model", help="scm-framework: the branch "
                   "segmenter (pickpoint train-seg); without it no cut point")  # fmt: skip
    p.add_argument("--limit", type=int, help="scm-framework: score only the first N frames")
    p.set_defaults(seeds=_DefaultSeeds(p.get_default("seeds") or [0]))


def _select(study: Study, wanted: Sequence[str] | None) -> list[ScmRow]:
    if not wanted:
        return list(study.rows)
    by = {r.key: r for r in study.rows}
    unknown = [w for w in wanted if w not in by]
    if unknown:
        raise ConfigError(f"unknown rows {unknown}; rows are {[r.key for r in study.rows]}")
    return list({by[w].key: by[w] for w in wanted}.values())


def run_scm_command(args: Any) -> int:
    """The ``experiment scm-*`` commands (registered in :mod:`pickpoint.eval.commands`)."""
    import yaml

    from pickpoint.eval.scm_report import write_report

    study = STUDIES[args.kind]
    extra = {k: yaml.safe_load(v) for k, _, v in (s.partition("=") for s in args.set or [])}
    settings = ScmSettings(
        epochs=args.epochs or CPU_BUDGET["epochs"], imgsz=args.imgsz or CPU_BUDGET["imgsz"],
        batch=args.batch or CPU_BUDGET["batch"], workers=args.workers, device=args.device,
        conf=getattr(args, "conf", None), extra=extra,
    )  # fmt: skip
    seeds = list(study.seeds if isinstance(args.seeds, _DefaultSeeds) else args.seeds)
    if args.kind == "scm-seeds" and len(set(seeds)) < 2:
        raise ConfigError(f"scm-seeds needs two or more seeds for a standard deviation, got "
                          f"{seeds}; seed 003 Table 4: --seeds 0 42 100 (the default)")  # fmt: skip
    out = Path(args.out or f"runs/experiment/{args.kind}").resolve()
    todo = _select(study, args.rows)
    reuse = getattr(args, "reuse", None) or []
    if not args.report_only:
        run_scm(args.kind, todo, args.data, out, settings, seeds, reuse)
    # the report lists every finished row of the study, also those of earlier --rows calls
    records = run_scm(args.kind, study.rows, args.data, out, settings, seeds,
                      log=lambda _: None, train=False)  # fmt: skip
    if not records:
        raise ConfigError(f"{out}: no finished runs to report yet")
    path = write_report(out, args.kind, study, records, settings)
    print(path.read_text())
    print(f"report: {path}")
    return 0
