"""``pickpoint experiment``: seed 000 Tables 1 and 2 (``ablation``, ``compare``), seed 001
Tables 3-5 (``tmppd-convs``, ``tmppd-ablation``, ``tmppd-compare``), seed 002 Tables 1 and 3
(``nms``, ``ctd-compare``) and seed 003 Tables 2-5 (``scm-conditions``, ``scm-seeds``,
``scm-ablation``; ``scm-grouping`` and ``scm-framework`` for §3.2-3.5) on the user's data."""

from __future__ import annotations

import argparse
from pathlib import Path

from pickpoint.eval.scm_runs import add_arguments as add_scm_arguments
from pickpoint.eval.tmppd_runs import add_arguments as add_tmppd_arguments
from pickpoint.models.checkpoints import add_trust_argument, with_trust

__all__ = ["register"]


def _cmd_nms(args: argparse.Namespace) -> int:
    """Seed 002 Table 1 measured: every NMS variant on the same candidates of one model."""
    from pickpoint.errors import ConfigError
    from pickpoint.eval.dataset import load_split
    from pickpoint.eval.report import write_records_table
    from pickpoint.eval.seed002 import nms_experiment, nms_table, split_depths
    from pickpoint.models import PickpointYOLO
    from pickpoint.pipeline.config import PerceptionConfig
    from pickpoint.pipeline.methods.ctd import CTD

    if not args.model:
        raise ConfigError("experiment nms: give the trained model with --model PATH.pt")
    out = Path(args.out or "runs/experiment/nms").resolve()
    out.mkdir(parents=True, exist_ok=True)
    split = load_split(args.data, args.split)
    if not split.images:
        raise ConfigError(f"{args.data}: the {args.split} split is empty")
    model = PickpointYOLO(args.model, trust_checkpoint=args.trust_checkpoint)
    # the gate of the gated rows: the candidate_conf the method would run this model with
    method = CTD(PerceptionConfig(method="ctd"), {0: "ripe"})
    method.check_model(model, args.model)  # takes the operating point the model carries
    records = nms_experiment(model, split, split_depths(split, args.data), args.imgsz,
                             iou=args.iou, gate=method.options.candidate_conf)  # fmt: skip
    table = nms_table(records)
    path = write_records_table(out, "NMS variants (seed 002 Table 1, measured)", table, records)
    print(table)
    print(f"report: {path}")
    return 0


def _cmd(args: argparse.Namespace) -> int:
    from pickpoint.errors import ConfigError

    if args.kind.startswith("tmppd-"):
        from pickpoint.eval.tmppd_runs import run_tmppd_command

        return run_tmppd_command(args)  # its own defaults: seed 001 recipe, CPU budget
    if args.kind == "scm-grouping":
        from pickpoint.eval.seed003_grouping import run_grouping_command

        return run_grouping_command(args)
    if args.kind == "scm-segmentation":
        from pickpoint.eval.seed003_segmentation import run_segmentation_command

        return run_segmentation_command(args)
    if args.kind == "scm-framework":
        from pickpoint.eval.seed003_framework import run_framework_command

        return run_framework_command(args)
    if args.kind.startswith("scm-"):
        from pickpoint.eval.scm_runs import run_scm_command

        return run_scm_command(args)  # its own defaults: SGD lr0 0.01, CPU budget
    for key, default in (("epochs", 100), ("imgsz", 640), ("batch", 16)):
        if getattr(args, key) is None:
            setattr(args, key, default)
    if args.kind == "nms":
        return _cmd_nms(args)
    if args.kind == "ctd-compare":
        from pickpoint.eval.ctd_compare import run_ctd_compare

        return run_ctd_compare(args)
    from pickpoint.eval.dataset import absolute_data_yaml, load_split
    from pickpoint.eval.efficiency import machine_description
    from pickpoint.eval.experiments import (
        ABLATION_GRID,
        COMPARE_DEFAULT,
        Row,
        RunSettings,
        _slug,
        build_model,
        run_rows,
    )
    from pickpoint.eval.report import (
        command_line,
        write_overlays,
        write_plots,
        write_report,
        write_tables,
    )
    from pickpoint.models import PickpointYOLO

    out = Path(args.out or f"runs/experiment/{args.kind}")
    if args.kind == "ablation":
        rows = ABLATION_GRID
        title = "Ablation (seed 000 Table 1 layout)"
    else:
        args.models = args.models or list(COMPARE_DEFAULT)
        rows = tuple(Row(m, m, 4, "l1" if m == "starbl-yolo" else "oks") for m in args.models)
        for r in rows:  # fail before hours of training, not after
            build_model(r.model, r.channels, out / "cfg")
        title = "Model comparison (seed 000 Table 2 layout)"
    import yaml

    extra = {}
    for item in args.set or []:
        k, _, v = item.partition("=")
        extra[k] = yaml.safe_load(v)  # "0.5" -> 0.5, "True" -> True, as on Ultralytics' CLI
    if args.l1 != "l1":  # rows marked L (seed 000's L1 loss) in the chosen form
        rows = tuple(Row(r.name, r.model, r.channels, args.l1 if r.kpt_loss == "l1" else
                         r.kpt_loss) for r in rows)  # fmt: skip
    settings = RunSettings(args.epochs, args.imgsz, args.batch, args.workers, args.device, extra,
                           l1_form=args.l1)  # fmt: skip
    if args.rows:
        unknown = set(args.rows) - {r.name for r in rows}
        if unknown:
            raise ConfigError(f"unknown rows {sorted(unknown)}; rows are {[r.name for r in rows]}")
        todo = [r for r in rows if r.name in args.rows]
        run_rows(todo, args.data, out, settings, args.seeds)
    records = run_rows(rows, args.data, out, settings, args.seeds, train=not args.report_only
                       and not args.rows)  # fmt: skip
    if not records:
        raise ConfigError(f"{out}: no finished runs to report yet")
    out = out.resolve()
    write_tables(records, out, title)
    write_plots(records, out)
    finished = {r["row"] for r in records}
    last = [r for r in rows if r.name in finished][-1]
    run = out / "runs" / f"{_slug(last.name)}-s{args.seeds[0]}"
    split = load_split(absolute_data_yaml(args.data, out / "data_4ch.yaml", 4), "test")
    write_overlays(PickpointYOLO(str(run / "weights" / "last.pt")), split, last.channels,
                   args.imgsz, out)  # fmt: skip
    command = command_line()
    notes = f"Finished rows: {len(finished)} of {len(rows)}."
    if len(finished) < len(rows):
        notes += (" The others had not finished training when this report was written; run the "
                  "same command again to resume (finished rows are reused).")  # fmt: skip
    report = write_report(out, title, command, machine_description(), notes)
    print((out / "table.md").read_text())
    print(f"report: {report}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("experiment", help="train + evaluate the papers' tables")
    p.add_argument("kind", choices=["ablation", "compare", "nms", "ctd-compare", "tmppd-ablation",
                                    "tmppd-compare", "tmppd-convs", "scm-ablation", "scm-seeds",
                                    "scm-conditions", "scm-grouping", "scm-framework",
                                    "scm-segmentation"],
                   help="ablation / compare: seed 000 Tables 1-2; nms: seed 002 Table 1 on one "
                   "trained model; ctd-compare: seed 002 Table 3; tmppd-convs / -ablation / "
                   "-compare: seed 001 Tables 3-5 on tomato data; scm-conditions / -seeds / "
                   "-ablation: seed 003 Tables 2-3 / 4 / 5 on lychee detection data; "
                   "scm-grouping / -segmentation / -framework: seed 003 §3.2 / §3.3 (Table 7) / "
                   "§3.5 (Table 10)")  # fmt: skip
    p.add_argument("--data", required=True, help="Ultralytics data.yaml (ablation/compare: pose, "
                   "4-channel; nms: the seed 002 detection set with raw/ depth; ctd-compare: the "
                   "ctd-encoded set, with --data-rgb and --data-rgbd beside it; tmppd-*: the "
                   "tomato set of pickpoint synth --task tomato; scm-*: a detection set with a "
                   "test split, for scm-conditions with raw/<stem>.json lychee tags)")  # fmt: skip
    p.add_argument("--data-rgb", help="ctd-compare: the same frames in the rgb encoding")
    p.add_argument("--data-rgbd", help="ctd-compare: the same frames in the bgrd encoding")
    p.add_argument("--model", help="nms: the trained detector (.pt)")
    p.add_argument("--split", default="test", help="nms: split to score (default test)")
    p.add_argument("--iou", type=float, default=0.5, help="nms / ctd-compare: the NMS "
                   "threshold T (default 0.5)")  # fmt: skip
    p.add_argument("--models", nargs="+", default=None, help="compare: model names")
    p.add_argument("--epochs", type=int, help="default 100; tmppd-*, scm-*: 20 (CPU budget)")
    p.add_argument("--imgsz", type=int, help="default 640; tmppd-*, scm-*: 320")
    p.add_argument("--batch", type=int, help="default 16; tmppd-*, scm-*: 8")
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds (default 0; "
                   "scm-seeds: 0 42 100)")  # fmt: skip
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="other training args")
    p.add_argument("--l1", choices=("l1", "l1-px"), default="l1", help="form of seed 000's L1 "
                   "keypoint loss in the L rows: l1 = scale-normalised (default), l1-px = Eq. 3 "
                   "literally, pixels (docs/decisions.md)")  # fmt: skip
    p.add_argument("--out", help="run folder (default runs/experiment/KIND)")
    p.add_argument("--rows", nargs="+", help="train only these rows (e.g. to split the grid "
                   "over processes); the report then lists every finished row. tmppd-*: row "
                   "keys, e.g. v8 v1 v2 v3 v4 / v8 dwconv ghostconv / v8-pose 11-pose 26-pose "
                   "tmppd v5-pose; scm-*: yolo11s simam simam-cmunext yolo-scm")  # fmt: skip
    p.add_argument("--report-only", action="store_true", help="write tables and report from the "
                   "finished runs without training")  # fmt: skip
    add_tmppd_arguments(p)
    add_scm_arguments(p)
    add_trust_argument(p)
    p.set_defaults(func=with_trust(_cmd))
