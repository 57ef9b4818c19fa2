"""Tables and the Fig. 12 plot of the seed 001 experiments (:mod:`pickpoint.eval.tmppd_runs`).

Per row the mean over seeds; percentages as the paper prints them (P, R, F1, mAP-kp in %), the
paper's own figure beside ours where it gives one.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pickpoint.eval.seed001 import HIST_LABELS

if TYPE_CHECKING:
    from pickpoint.eval.tmppd_runs import Study, TmppdSettings

__all__ = ["by_row", "tmppd_tables", "write_histogram_plot"]

#: (header, record key, scale, decimals, paper key)
COLUMNS = (
    ("params (M)", "params_m", 1, 2, "params_m"),
    ("GFLOPs", "gflops", 1, 1, "gflops"),
    ("weights (MB)", "weights_mb", 1, 1, "weights_mb"),
    ("P tomato (%)", "p", 100, 1, "p"),
    ("R tomato (%)", "r", 100, 1, "r"),
    ("F1 tomato (%)", "f1", 100, 1, None),
    ("F1 all (%)", "f1_all", 100, 1, "f1_all"),
    ("mAP-kp@0.5 Eq. 2 (%)", "map_kp50", 100, 1, "map_kp50"),
    ("COCO kp AP50 (%)", "coco_kp_ap50", 100, 1, None),
    ("p1 median (px @640)", "p1_median_px", 1, 1, None),
    ("p1 < 40 px (%)", "p1_within_40", 100, 1, None),
    ("p1 median, any conf (px @640)", "p1_median_px_any", 1, 1, None),
    ("p1 < 40 px, any conf (%)", "p1_within_40_any", 100, 1, None),
    ("FPS (CPU)", "fps_cpu", 1, 1, "fps"),
)


def by_row(records: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Records grouped by row key, in first-seen order."""
    out: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        out.setdefault(r["key"], []).append(r)
    return out


def _mean(recs: Sequence[dict[str, Any]], key: str) -> float:
    vals = np.array([r.get(key, np.nan) for r in recs], dtype=np.float64)
    return float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")


def _cell(v: float, scale: float, nd: int, paper: float | None) -> str:
    text = "n/a" if not np.isfinite(v) else f"{v * scale:.{nd}f}"
    return text if paper is None else f"{text} ({paper:g})"


def tmppd_tables(records: Sequence[dict[str, Any]], study: Study, settings: TmppdSettings) -> str:
    """Main table (paper figures in brackets), the Fig. 12 histogram and the notes."""
    rows = {r.key: r for r in study.rows}
    groups = by_row(records)
    head = ["model", *[c[0] for c in COLUMNS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    hist = ["| model | " + " | ".join(HIST_LABELS) + " | labelled |",
            "|" + "---|" * (len(HIST_LABELS) + 2)]  # fmt: skip
    for key, recs in groups.items():
        paper = rows[key].paper if key in rows else {}
        cells = [recs[0]["row"]] + [_cell(_mean(recs, k), s, nd, paper.get(pk) if pk else None)
                                    for _, k, s, nd, pk in COLUMNS]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
        counts = np.sum([r["p1_histogram"] for r in recs], axis=0)
        hist.append(f"| {recs[0]['row']} | " + " | ".join(str(int(c)) for c in counts)
                    + f" | {int(sum(r['p1_labelled'] for r in recs))} |")  # fmt: skip
    seeds = sorted({r["seed"] for r in records})
    confs = sorted({r["conf"] for r in records})
    scales = sorted({s for r in records for s in r.get("px_scale", [])})
    notes = [
        "",
        "Trained from scratch, seed 001 §3.1.2 recipe with a CPU budget: epochs "
        f"{settings.epochs}, {settings.imgsz} px, batch {settings.batch}; seeds {seeds} (mean). "
        "In brackets: the paper's figure (RTX 4090, 300 epochs, 640 px, its own data).",
        "Params and GFLOPs at 640 px as built (Ultralytics' unfused summary, the basis of seed "
        "001's figures); weights = the file size of last.pt (fp16). FPS: median of "
        f"{settings.fps_runs} single-image predictions at {settings.imgsz} px on this CPU.",
        f"P / R / F1 at IoU 0.5 and confidence {', '.join(f'{c:g}' for c in confs)} "
        f"({'best mean F1' if settings.conf is None else 'fixed'}); tomato = the pickable "
        "class (2), 'all' = mean over classes. mAP-kp@0.5 is Eq. 2 (share of predictions with "
        "OKS > 0.5, no ranking), COCO kp AP50 the ranked AP on the same OKS (Eq. 1, sigma "
        f"{records[0]['sigmas'][0]:g} per keypoint).",
        "p1 errors at 640 px equivalent: pixel errors x 640 / long image side (factor "
        f"{', '.join(f'{s:g}' for s in scales)}), i.e. x 640 / imgsz for images written at the "
        "training size.",
        "",
        "### Pedicel point p1 error histogram (seed 001 Fig. 12 bins, px at 640; '-' = undetected)",
        "",
    ]
    return "\n".join(lines + notes + hist) + "\n"


def write_histogram_plot(records: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Grouped bars of the p1 histogram per row (share of labelled points per bin)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = by_row(records)
    fig, ax = plt.subplots(figsize=(9, 4.2))
    x = np.arange(len(HIST_LABELS))
    w = 0.8 / max(len(groups), 1)
    for i, recs in enumerate(groups.values()):
        counts = np.sum([r["p1_histogram"] for r in recs], axis=0).astype(float)
        ax.bar(x + i * w, counts / max(counts.sum(), 1), w, label=recs[0]["row"])
    ax.set_xticks(x + 0.4 - w / 2, HIST_LABELS, rotation=45, fontsize=8)
    ax.set(xlabel="p1 error (px at 640; '-' undetected)", ylabel="share of labelled p1",
           title="Pedicel point error (seed 001 Fig. 12 bins)")  # fmt: skip
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
