"""``pickpoint experiment scm-segmentation``: seed 003 Table 7, the five DeepLab v3+ networks.

Every variant of :data:`pickpoint.models.segmentation.deeplab.SEG_VARIANTS` (Xception,
ResNet-CE, DenseNet121, ResNet-Focal, ResDense-Focal; seed 003 §3.3) is trained from scratch
with the same settings on the same branch masks (``pickpoint synth --task lychee``:
``seg.yaml``) by :func:`pickpoint.models.segmentation.train_segmentation` (SGD, base lr 0.01,
the poly schedule of Formula 16) and scored on the test split by
:func:`pickpoint.models.segmentation.validate_segmentation` (mIoU, fwIoU, per-class IoU, as
Table 7). The seed trains at 512 x 512 on a V100; the CPU budget here is :data:`CPU_BUDGET`
(training crops at full resolution, inference on whole frames). Runs are resumable: a variant
whose ``metrics.json`` exists is reused, a finished training is scored, an interrupted one
continues from its ``last.pt``.

Verdicts: the paper's claim is that ResDense-Focal is best (mIoU 0.797, fwIoU 0.982); at one
seed a difference below :data:`NOISE_FLOOR` mIoU is "not distinguishable at this budget".
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError

__all__ = ["CPU_BUDGET", "NOISE_FLOOR", "run_segmentation_command",
           "run_segmentation_study", "segmentation_table"]  # fmt: skip

#: The CPU budget replacing seed 003's 512 px V100 training: epochs, letterbox size, crop, batch.
CPU_BUDGET: dict[str, int] = {"epochs": 4, "imgsz": 640, "crop": 256, "batch": 8}
#: Smallest mIoU difference read as a difference with one training seed (stated, not measured).
NOISE_FLOOR = 0.02


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.3f}"


def segmentation_table(records: list[dict[str, Any]]) -> str:
    """Markdown in seed 003 Table 7's layout: our mIoU / fwIoU / branch IoU beside the paper's."""
    lines = ["| Network | params (M) | mIoU | fwIoU | branch IoU | paper mIoU | paper fwIoU |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    from pickpoint.models.segmentation.deeplab import SEG_VARIANTS

    for r in records:  # the paper's figures: only its best row is in our copy (seed 003 §4)
        p = SEG_VARIANTS[r["variant"]]
        lines.append(f"| {r['row']} | {r['params_m']:.2f} | {_fmt(r['miou'])} | "
                     f"{_fmt(r['fwiou'])} | {_fmt(r['iou_branch'])} | {_fmt(p.paper_miou)} | "
                     f"{_fmt(p.paper_fwiou)} |")  # fmt: skip
    return "\n".join(lines)


def verdict(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Is ResDense-Focal the best network (seed 003 §3.3, §4)? Compared with the best other row."""
    by = {r["variant"]: r for r in records}
    if "resdense-focal" not in by or len(by) < 2:
        return {"claim": "ResDense-Focal has the best mIoU", "verdict": "not measured"}
    ours = by["resdense-focal"]["miou"]
    other = max((r for r in records if r["variant"] != "resdense-focal"), key=lambda r: r["miou"])
    diff = ours - other["miou"]
    if abs(diff) < NOISE_FLOOR:
        v = "not distinguishable at this budget"
    else:
        v = "supported" if diff > 0 else "not supported"
    return {"claim": "ResDense-Focal has the best mIoU", "verdict": v, "difference": diff,
            "best_other": other["variant"], "noise_floor": NOISE_FLOOR}  # fmt: skip


def run_segmentation_study(data: str | Path, out: str | Path, variants: list[str] | None = None,
                           split: str = "test", seed: int = 0, device: str = "cpu",
                           **budget: int) -> list[dict[str, Any]]:  # fmt: skip
    """Train and score each variant (module docstring); returns the records, writes
    ``table.md``, ``records.json`` and ``verdicts.json`` into ``out``."""
    from pickpoint.eval.report import write_records_table
    from pickpoint.models.segmentation import (
        build_segmentation_model,
        train_segmentation,
        validate_segmentation,
    )
    from pickpoint.models.segmentation.deeplab import SEG_VARIANTS

    names = list(variants or SEG_VARIANTS)
    unknown = [v for v in names if v not in SEG_VARIANTS]
    if unknown:
        raise ConfigError(f"unknown variants {unknown}; variants are {list(SEG_VARIANTS)}")
    settings = {**CPU_BUDGET, **{k: v for k, v in budget.items() if v is not None}}
    out = Path(out)
    records = []
    for name in names:
        run = out / "runs" / name
        done = run / "metrics.json"
        if done.is_file():
            records.append(json.loads(done.read_text(encoding="utf-8")))
            continue
        last = run / "weights" / "last.pt"
        kw = dict(epochs=settings["epochs"], imgsz=settings["imgsz"], crop=settings["crop"],
                  batch=settings["batch"], seed=seed, device=device, scale_min=0.75,
                  scale_max=1.25, project=str(out / "runs"), name=name, exist_ok=True)  # fmt: skip
        result = (train_segmentation(resume=last, device=device) if last.is_file()
                  else train_segmentation(data, name, **kw))  # fmt: skip
        m = validate_segmentation(result.best, data, split, device=device)
        net = build_segmentation_model(name, len(m["names"]))
        rec = {"row": SEG_VARIANTS[name].table7_row, "variant": name, "split": split,
               "images": m["images"], "miou": m["miou"], "fwiou": m["fwiou"],
               "iou_branch": m["iou"][1] if len(m["iou"]) > 1 else None,
               "params_m": sum(p.numel() for p in net.parameters()) / 1e6,
               "epochs": result.epochs, "budget": settings, "seed": seed}  # fmt: skip
        done.write_text(json.dumps(rec, indent=1), encoding="utf-8")
        records.append(rec)
    out.mkdir(parents=True, exist_ok=True)
    v = verdict(records)
    (out / "verdicts.json").write_text(json.dumps([v], indent=1), encoding="utf-8")
    table = segmentation_table(records) + (
        f"\n\nBudget: {settings['epochs']} epochs of {settings['crop']} px crops (batch "
        f"{settings['batch']}) at the {settings['imgsz']} px letterbox scale, seed {seed}; "
        f"scored on split `{split}` at full resolution.\n\nVerdict — {v['claim']}: "
        f"**{v['verdict']}**" + (f" (ResDense-Focal minus the best other row, {v['best_other']}: "
                                 f"{v['difference']:+.3f} mIoU; noise floor {NOISE_FLOOR})"
                                 if "difference" in v else "") + ".")  # fmt: skip
    write_records_table(out, "Seed 003 Table 7: five DeepLab v3+ networks for branches", table,
                        records)  # fmt: skip
    return records


def run_segmentation_command(args: Any) -> int:
    """``pickpoint experiment scm-segmentation --data seg.yaml [--rows VARIANT ...]``."""
    out = Path(args.out or "runs/experiment/scm-segmentation")
    data = Path(args.data)
    if data.is_dir():
        data = data / "seg.yaml"
    run_segmentation_study(data, out, args.rows, args.split, args.seeds[0], args.device,
                           epochs=args.epochs, imgsz=args.imgsz, batch=args.batch)  # fmt: skip
    print((out / "table.md").read_text(encoding="utf-8"))
    return 0
