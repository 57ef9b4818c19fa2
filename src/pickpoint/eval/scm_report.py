"""Tables, plot and report files of the seed 003 experiments (:mod:`pickpoint.eval.scm_runs`).

Per row the mean over seeds (``± sample std``, ``ddof=1``, with two or more seeds); shares in
% as the paper prints them, the paper's figure in brackets where our copy of seed 003 gives one
(YOLO-SCM's P 84.3, R 73.2, mAP 81.6 in §3.1 and ~23 GFLOPs in §3.5; the numbers of its Tables
2-5 are not in the text). The files meant to be committed - ``table.md``, ``records.json``,
``verdicts.json``, ``command.txt`` - hold no absolute path (:func:`portable_command`).
"""

from __future__ import annotations

import json
import os
import shlex
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pickpoint.eval.scm_scoring import LIGHTS, OCCLUSIONS, PAPER_SUBSETS

if TYPE_CHECKING:
    from pickpoint.eval.scm_runs import ScmSettings, Study

__all__ = ["by_row", "portable_command", "scm_tables", "write_plot", "write_report"]

#: (header, record key, scale, decimals, paper key)
COLUMNS = (
    ("params (M)", "params_m", 1, 2, None),
    ("GFLOPs", "gflops", 1, 1, "gflops"),
    ("P (%)", "p", 100, 1, "p"),
    ("R (%)", "r", 100, 1, "r"),
    ("F1 (%)", "f1", 100, 1, None),
    ("mAP50 (%)", "map50", 100, 1, "map50"),
    ("mAP50-95 (%)", "map50_95", 100, 1, None),
    ("COCO AP50 (%)", "coco_ap50", 100, 1, None),
)
_SUBSET_NAMES = {"all": "all test images", "low": "low light", "strong": "strong light",
                 "shadow": "shadow", "fruit": "fruit occlusion",
                 "leaf": "branch-and-leaf occlusion"}  # fmt: skip


def portable_command(argv: Sequence[str] | None = None, cwd: Path | None = None) -> str:
    """The ``pickpoint ...`` command line with absolute paths made relative to ``cwd`` (or,
    outside it, shortened to ``.../<folder>/<name>``), so that it can be committed."""
    cwd = (cwd or Path.cwd()).resolve()

    def fix(a: str) -> str:
        if a.startswith("--") and "=" in a:
            k, _, v = a.partition("=")
            return f"{k}={fix(v)}"
        if not os.path.isabs(a):
            return a
        p = Path(a).resolve()
        try:
            return str(p.relative_to(cwd)) or "."
        except ValueError:
            return "/".join(["...", *p.parts[-2:]])

    args = list(sys.argv[1:] if argv is None else argv)
    return "pickpoint " + " ".join(shlex.quote(fix(a)) for a in args)


def by_row(records: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Records grouped by row key, in first-seen order."""
    out: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        out.setdefault(r["key"], []).append(r)
    return out


def _stat(vals: Sequence[float]) -> tuple[float, float]:
    """(mean, sample std with ``ddof=1``; NaN for one value) of the finite values."""
    v = np.array([np.nan if x is None else x for x in vals], np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    return float(v.mean()), (float(v.std(ddof=1)) if v.size > 1 else float("nan"))


def _cell(vals: Sequence[float], scale: float, nd: int, paper: float | None = None) -> str:
    m, s = _stat(vals)
    text = "n/a" if not np.isfinite(m) else f"{m * scale:.{nd}f}"
    if np.isfinite(s) and np.isfinite(m):
        text += f" ± {s * scale:.{nd}f}"
    return text if paper is None else f"{text} ({paper:g})"


def _main_table(records: Sequence[dict[str, Any]], study: Study) -> list[str]:
    rows = {r.key: r for r in study.rows}
    head = ["model", "box loss", "seeds", *[c[0] for c in COLUMNS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, recs in by_row(records).items():
        paper = rows[key].paper if key in rows else {}
        cells = [recs[0]["row"], recs[0]["box_loss"], " ".join(str(r["seed"]) for r in recs)]
        cells += [_cell([r.get(k) for r in recs], s, nd, paper.get(pk) if pk else None)
                  for _, k, s, nd, pk in COLUMNS]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _per_seed_table(records: Sequence[dict[str, Any]]) -> list[str]:
    lines = ["", "### Per seed", "", "| model | seed | P (%) | R (%) | mAP50 (%) | mAP50-95 (%) |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for r in records:
        lines.append(f"| {r['row']} | {r['seed']} | {r['p'] * 100:.1f} | {r['r'] * 100:.1f} | "
                     f"{r['map50'] * 100:.1f} | {r['map50_95'] * 100:.1f} |")  # fmt: skip
    return lines


def _subset_table(records: Sequence[dict[str, Any]], names: Sequence[str], title: str) -> list[str]:
    groups = by_row(records)
    head = ["condition", "images", "fruits", "paper images / fruits"]
    for recs in groups.values():
        head += [f"{recs[0]['row']} {m}" for m in ("P (%)", "R (%)", "F1 (%)")]
    lines = ["", f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in names:
        first = next((r["subsets"][name] for r in records if name in (r.get("subsets") or {})),
                     None)  # fmt: skip
        if first is None:
            continue
        paper = PAPER_SUBSETS.get(name)
        cells = [_SUBSET_NAMES[name], str(first["images"]), str(first["fruits"]),
                 f"{paper[0]} / {paper[1]}" if paper else "-"]  # fmt: skip
        for recs in groups.values():
            subs = [(r.get("subsets") or {}).get(name) or {} for r in recs]
            cells += [_cell([s.get(m) for s in subs], 100, 1) for m in ("p", "r", "f1")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def scm_tables(kind: str, records: Sequence[dict[str, Any]], study: Study,
               settings: ScmSettings) -> str:  # fmt: skip
    """The study's tables (paper figures in brackets) and the notes."""
    lines = _main_table(records, study)
    if kind == "scm-seeds":
        lines += _per_seed_table(records)
    if kind == "scm-conditions":
        lines += _subset_table(records, ("all", *LIGHTS), "Light (seed 003 Table 2 layout)")
        lines += _subset_table(records, ("all", *OCCLUSIONS),
                               "Occlusion (seed 003 Table 3 layout)")  # fmt: skip
    seeds = sorted({r["seed"] for r in records})
    train = settings.train_args()
    notes = [
        "",
        f"Trained from scratch, identical settings for every row: {train['optimizer']}, lr0 "
        f"{train['lr0']}, epochs {settings.epochs}, {settings.imgsz} px, batch {settings.batch} "
        f"(nbs = batch), device {settings.device}; seeds {seeds}"
        + (" (mean ± sample std, ddof = 1)." if len(seeds) > 1 else "."),
        "In brackets: the paper's figure where the text of seed 003 gives one (YOLO-SCM: P "
        "84.3, R 73.2, mAP 81.6, §3.1; ~23 GFLOPs, §3.5), on its own lychee photos, at a GPU "
        "schedule. The numbers of its Tables 2-5 are not in our copy of the paper.",
        "P, R, F1 (at the validator's F1-optimal confidence), mAP50 and mAP50-95: Ultralytics' "
        "validator on the test split. COCO AP50: pickpoint's COCO-protocol box AP on the same "
        "predictions. Params / GFLOPs: fused, at 640 px (seed 003 §3.5's basis).",
    ]
    if kind == "scm-conditions":
        confs = ", ".join(f"{r['row']} seed {r['seed']}: {r['conf']:g}" for r in records)
        how = (
            "fixed by --conf"
            if settings.conf is not None
            else ("each model's F1-optimal confidence on the whole test split")
        )
        notes += [
            f"Subsets: P / R / F1 counted one-to-one at IoU 0.5 at one operating confidence per "
            f"model ({how}; {confs}). Light subsets take the image's one light tag ('normal' "
            "images are in none); 'both' occlusion counts in the fruit and the leaf subset.",
            "Trained in: " + ", ".join(sorted({f"{r['row']} seed {r['seed']} "
                                               f"({r.get('trained_in', '?')})" for r in records})),
        ]  # fmt: skip
    return "\n".join(lines + notes) + "\n"


def write_plot(kind: str, records: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Bars per row (mean over seeds, sample-std error bars): P, R, mAP50, mAP50-95; for
    scm-conditions F1 per subset."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = by_row(records)
    if kind == "scm-conditions":
        cats = [c for c in ("all", *LIGHTS, *OCCLUSIONS) if any(c in (r.get("subsets") or {})
                                                                for r in records)]  # fmt: skip
        get = [lambda r, c=c: ((r.get("subsets") or {}).get(c) or {}).get("f1") for c in cats]
        labels, ylabel = [_SUBSET_NAMES[c] for c in cats], "F1"
    else:
        keys = ("p", "r", "map50", "map50_95")
        get = [lambda r, k=k: r.get(k) for k in keys]
        labels, ylabel = ["P", "R", "mAP50", "mAP50-95"], "share"
    fig, ax = plt.subplots(figsize=(9, 4.2))
    x = np.arange(len(labels))
    w = 0.8 / max(len(groups), 1)
    for i, recs in enumerate(groups.values()):
        stats = [_stat([g(r) for r in recs]) for g in get]
        m = np.array([s[0] for s in stats])
        e = np.array([s[1] if np.isfinite(s[1]) else 0.0 for s in stats])
        ax.bar(x + i * w, m, w, yerr=e, capsize=3, label=recs[0]["row"])
    ax.set_xticks(x + 0.4 - w / 2, labels, fontsize=8)
    ax.set(ylabel=ylabel, ylim=(0, 1), title=f"seed 003 {kind} (mean over seeds, ± sample std)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(out: Path, kind: str, study: Study, records: Sequence[dict[str, Any]],
                 settings: ScmSettings) -> Path:  # fmt: skip
    """``table.md``, ``records.json``, ``verdicts.json``, ``command.txt`` and the plot in
    ``out``; returns the path of ``table.md``."""
    from pickpoint.eval.efficiency import machine_description
    from pickpoint.eval.scm_claims import verdicts, verdicts_markdown

    out.mkdir(parents=True, exist_ok=True)
    found = verdicts(kind, records)
    command = portable_command()
    table = scm_tables(kind, records, study, settings) + "\n" + verdicts_markdown(found)
    (out / "records.json").write_text(json.dumps(list(records), indent=2))
    (out / "verdicts.json").write_text(json.dumps([asdict(v) for v in found], indent=2))
    (out / "command.txt").write_text(command + "\n")
    write_plot(kind, records, out / f"{kind}.png")
    path = out / "table.md"
    path.write_text(f"# {study.title}\n\nCommand: `{command}`\n\nMachine: "
                    f"{machine_description()}\n\n{table}")  # fmt: skip
    return path
