"""Tables (Markdown, CSV), plots and ``report.md`` of an experiment run."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.eval.experiments import METRIC_COLUMNS, _slug
from pickpoint.eval.points import HIST_EDGES_PX

__all__ = [
    "aggregate",
    "command_line",
    "write_plots",
    "write_records_table",
    "write_report",
    "write_tables",
]


def command_line() -> str:
    """The ``pickpoint ...`` command this process runs, quoted for a shell (for reports)."""
    import shlex
    import sys

    return "pickpoint " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def write_records_table(out: str | Path, title: str, table: str, records: Sequence[Any]) -> Path:
    """``records.json`` and ``table.md`` (title, command, machine, then ``table``) in ``out``;
    returns the path of ``table.md``."""
    import json

    from pickpoint.eval.efficiency import machine_description

    out = Path(out)
    (out / "records.json").write_text(json.dumps(list(records), indent=2))
    path = out / "table.md"
    path.write_text(
        f"# {title}\n\nCommand: `{command_line()}`\n\nMachine: {machine_description()}\n\n{table}"
    )
    return path


def aggregate(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per row (in first-seen order) with mean and std over seeds of every metric."""
    rows: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        rows.setdefault(r["row"], []).append(r)
    out = []
    for name, recs in rows.items():
        entry: dict[str, Any] = {"row": name, "seeds": [r["seed"] for r in recs]}
        for _, key in METRIC_COLUMNS:
            # records written before a column existed read as n/a, not as an error
            vals = np.array([r.get(key, np.nan) for r in recs], dtype=np.float64)
            entry[key] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
            entry[key + "_std"] = float(np.nanstd(vals)) if len(vals) > 1 else 0.0
        out.append(entry)
    return out


def _fmt(key: str, v: float, s: float, with_std: bool) -> str:
    if not np.isfinite(v):
        return "n/a"
    nd = {"rmse_px": 2, "r2": 4, "params_m": 3, "gflops": 1}.get(key, 3)
    text = f"{v:.{nd}f}"
    if with_std and key not in ("params_m", "gflops"):
        text += f" ± {s:.{nd}f}"
    return text


def write_tables(records: Sequence[dict[str, Any]], out: str | Path, title: str) -> Path:
    """``table.md`` (the paper's column layout) and ``table.csv`` (every run) in ``out``."""
    out = Path(out)
    agg = aggregate(records)
    multi = any(len(a["seeds"]) > 1 for a in agg)
    head = ["Model", *[c for c, _ in METRIC_COLUMNS]]
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for a in agg:
        cells = [a["row"]] + [_fmt(k, a[k], a[k + "_std"], multi) for _, k in METRIC_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    if multi:
        lines += ["", f"Mean ± std over seeds {sorted(set(s for a in agg for s in a['seeds']))}."]
    (out / "table.md").write_text("\n".join(lines) + "\n")
    keys = ["row", "seed", "model", "channels", "kpt_loss", *[k for _, k in METRIC_COLUMNS],
            "within_40px", "matched_points"]  # fmt: skip
    with open(out / "table.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in records:
            w.writerow(r)
    return out / "table.md"


def write_plots(records: Sequence[dict[str, Any]], out: str | Path) -> dict[str, Path]:
    """PR curves (pickable, IoU 0.5), picking-point error histograms; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    recall = np.linspace(0, 1, 101)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    fig2, ax2 = plt.subplots(figsize=(7, 4.2))
    centres = np.arange(len(HIST_EDGES_PX) - 1)
    seen = set()
    for r in records:
        if r["row"] in seen:
            continue
        seen.add(r["row"])
        run = out / "runs" / f"{_slug(r['row'])}-s{r['seed']}"
        if (run / "box_precision.npy").is_file():
            prec = np.load(run / "box_precision.npy")  # (T, 101, C)
            for c, a in enumerate(ax):
                q = prec[0, :, c]
                if (q > -1).any():
                    a.plot(recall, np.where(q > -1, q, np.nan), label=r["row"])
        if (run / "errors_px.npy").is_file():
            err = np.load(run / "errors_px.npy")
            counts, _ = np.histogram(err, bins=HIST_EDGES_PX)
            ax2.plot(centres, counts / max(counts.sum(), 1), marker="o", label=r["row"])
    for a, t in zip(ax, ("pickable", "non-pickable"), strict=True):
        a.set(xlabel="recall", ylabel="precision", title=f"{t} bunches, IoU 0.5", xlim=(0, 1),
              ylim=(0, 1.02))  # fmt: skip
        a.grid(alpha=0.3)
    ax[1].legend(fontsize=7, loc="lower left")
    labels = [f"{int(a)}-{int(b)}" if np.isfinite(b) else f">{int(a)}"
              for a, b in zip(HIST_EDGES_PX[:-1], HIST_EDGES_PX[1:], strict=True)]  # fmt: skip
    ax2.set_xticks(centres, labels, rotation=45, fontsize=8)
    ax2.set(xlabel="picking-point error (px)", ylabel="share of matched points",
            title="Picking-point error (seed 001 Fig. 12 bins)")  # fmt: skip
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7)
    paths = {"pr": out / "pr_curves.png", "errors": out / "error_histogram.png"}
    fig.tight_layout()
    fig.savefig(paths["pr"], dpi=110)
    fig2.tight_layout()
    fig2.savefig(paths["errors"], dpi=110)
    plt.close(fig)
    plt.close(fig2)
    return paths


def write_overlays(
    model, split, channels: int, imgsz: int, out: str | Path, n: int = 3
) -> list[Path]:
    """A few test images with predictions (blue pickable, aqua non-pickable, red points)."""
    import cv2

    out = Path(out)
    paths = []
    for i in range(min(n, len(split.images))):
        img = split.read(i, channels)
        res = model.predict(img, imgsz=imgsz, conf=0.25, verbose=False)[0]
        vis = np.ascontiguousarray(img[..., :3].copy())  # BGR for cv2 drawing
        for b, c in zip(res.boxes.xyxy.cpu().numpy(), res.boxes.cls.cpu().numpy(), strict=True):
            colour = (255, 90, 30) if int(c) == 0 else (220, 220, 0)
            cv2.rectangle(
                vis, tuple(int(v) for v in b[:2]), tuple(int(v) for v in b[2:]), colour, 2
            )
        if res.keypoints is not None and len(res.boxes):
            for (x, y), c in zip(res.keypoints.xy[:, 0].cpu().numpy(), res.boxes.cls.cpu().numpy(),
                                 strict=True):  # fmt: skip
                if int(c) == 0:
                    cv2.drawMarker(vis, (int(x), int(y)), (40, 40, 255), cv2.MARKER_CROSS, 12, 2)
        p = out / f"overlay_{i}.png"
        cv2.imwrite(str(p), vis)
        paths.append(p)
    return paths


def write_report(out: str | Path, title: str, command: str, machine: str, notes: str = "") -> Path:
    """``report.md`` embedding the table and every PNG in ``out``."""
    out = Path(out)
    parts = [f"# {title}", "", f"Command: `{command}`", "", f"Machine: {machine}", ""]
    if notes:
        parts += [notes, ""]
    parts += [(out / "table.md").read_text(), ""]
    for png in sorted(out.glob("*.png")):
        parts += [f"![{png.stem}]({png.name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(parts))
    return path
