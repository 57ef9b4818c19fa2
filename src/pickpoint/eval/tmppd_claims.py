"""Seed 001's claims (§3.2-3.5, Tables 3-5, Fig. 12) checked against our measured records.

Each :class:`Claim` compares one metric of row ``a`` with row ``b`` (``"*"``: the best other row
present). The verdict is ``supported`` when the difference has the claimed sign and exceeds the
noise margin, ``contradicted`` when it has the other sign beyond the margin, and ``not
distinguishable`` within the margin (for an "as good as" claim that is what the claim says, and
the text says so). Noise margin, two standard errors of the difference (about 95 %):

* shares (P, R, F1, mAP-kp, COCO AP, share within 40 px): binomial, ``sqrt(p~ (1 - p~) / n)``
  with ``p~ = (p n + 1) / (n + 2)`` so that 0 % or 100 % on a few cases is not "certain", ``n``
  the counted cases (predictions for Eq. 2, labelled points, ground-truth objects) pooled over
  seeds; with two or more seeds per row the seed-to-seed standard error is used where larger;
* params, GFLOPs, weight MB: deterministic, margin 0.5 % (rounding only);
* FPS: 10 % of the faster row - timing on a shared CPU varies by that much between runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["CLAIMS", "Claim", "Verdict", "verdicts", "verdicts_markdown"]

Z = 2.0
#: metric -> record key counting its cases (binomial noise); metrics absent here are not shares.
COUNT_KEYS = {"map_kp50": "n_kp_predictions", "coco_kp_ap50": "n_gt_kp", "p": "n_gt_pickable",
              "r": "n_gt_pickable", "f1": "n_gt_pickable", "f1_all": "n_gt_all",
              "p1_within_40": "p1_labelled", "p1_within_40_any": "p1_labelled"}  # fmt: skip
DETERMINISTIC = {"params_m": "M", "gflops": "GFLOPs", "weights_mb": "MB"}


@dataclass(frozen=True)
class Claim:
    """``sense`` +1: a's metric is higher than b's; -1: lower; 0: at least as high (no worse).
    ``paper`` is the paper's a - b in the unit the verdict prints (points for shares, % for
    FPS, the metric's own unit otherwise)."""

    text: str
    metric: str
    a: str
    b: str
    sense: int
    paper: float


CLAIMS: dict[str, tuple[Claim, ...]] = {
    "tmppd-ablation": (
        Claim("+DWConv makes YOLOv8s lighter (Table 4, §3.2)", "params_m", "v1", "v8", -1, -1.56),
        Claim("+DWConv alone costs some mAP-kp (§3.2)", "map_kp50", "v1", "v8", -1, -0.55),
        Claim("+CBAM improves mAP-kp over v1", "map_kp50", "v2", "v1", 1, 3.27),
        Claim("+CARAFE improves mAP-kp over v1", "map_kp50", "v3", "v1", 1, 2.16),
        Claim("CBAM + CARAFE beat CBAM alone", "map_kp50", "v4", "v2", 1, 1.71),
        Claim("CBAM + CARAFE beat CARAFE alone", "map_kp50", "v4", "v3", 1, 2.82),
        Claim("YOLO-TMPPD beats YOLOv8s by 4.43 points mAP-kp", "map_kp50", "v4", "v8", 1, 4.43),
        Claim("YOLO-TMPPD has smaller weights than YOLOv8s", "weights_mb", "v4", "v8", -1, -1.9),
    ),
    "tmppd-convs": (
        Claim("DWConv is lighter than GhostConv (params)", "params_m", "dwconv", "ghostconv", -1,
              -0.78),
        Claim("DWConv is lighter than GhostConv (GFLOPs)", "gflops", "dwconv", "ghostconv", -1,
              -1.9),
        Claim("DWConv is as accurate as GhostConv (mAP-kp)", "map_kp50", "dwconv", "ghostconv", 0,
              0.13),
        Claim("DWConv shrinks YOLOv8's weights by 3 MB", "weights_mb", "dwconv", "v8", -1, -3.0),
        Claim("DWConv is slightly less accurate than YOLOv8", "map_kp50", "dwconv", "v8", -1,
              -0.55),
    ),
    "tmppd-compare": (
        Claim("TMPPD beats YOLOv8s-pose by 4.43 points mAP-kp", "map_kp50", "tmppd", "v8-pose", 1,
              4.43),
        Claim("TMPPD's F1 is 4.48 points above YOLOv8s-pose", "f1_all", "tmppd", "v8-pose", 1,
              4.48),
        Claim("TMPPD has the best mAP-kp of all rows", "map_kp50", "tmppd", "*", 1, 4.10),
        Claim("TMPPD's weights are 1.9 MB smaller than YOLOv8s-pose", "weights_mb", "tmppd",
              "v8-pose", -1, -1.9),
        Claim("TMPPD is 12.7 % faster than YOLOv8s-pose", "fps_cpu", "tmppd", "v8-pose", 1, 12.7),
        Claim("More p1 within 40 px than YOLOv8 (Fig. 12: > 80 % vs 64 %)", "p1_within_40",
              "tmppd", "v8-pose", 1, 16.0),
        Claim("More p1 within 40 px than YOLOv8, any keypoint confidence", "p1_within_40_any",
              "tmppd", "v8-pose", 1, 16.0),
    ),
}  # fmt: skip


@dataclass(frozen=True)
class Verdict:
    """The outcome of one claim; ``delta`` and ``margin`` in the printed unit."""

    claim: str
    metric: str
    a: str
    b: str
    verdict: str
    delta: float
    margin: float
    paper: float
    unit: str
    text: str


def _stats(recs: Sequence[dict[str, Any]], metric: str) -> tuple[float, float]:
    """(mean, standard error) of ``metric`` over one row's seeds (module docstring)."""
    vals = np.array([r.get(metric, np.nan) for r in recs], dtype=np.float64)
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return float("nan"), float("nan")
    mean = float(vals.mean())
    se = float(vals.std(ddof=1) / np.sqrt(vals.size)) if vals.size > 1 else 0.0
    if metric in COUNT_KEYS:
        n = sum(int(r.get(COUNT_KEYS[metric], 0)) for r in recs)
        if n == 0:
            return mean, float("inf")
        pt = (mean * n + 1) / (n + 2)
        se = max(se, float(np.sqrt(pt * (1 - pt) / n)))
    return mean, se


def _unit(metric: str) -> tuple[str, float]:
    if metric in COUNT_KEYS:
        return "points", 100.0
    if metric == "fps_cpu":
        return "%", 1.0
    return DETERMINISTIC.get(metric, ""), 1.0


def judge(claim: Claim, groups: dict[str, list[dict[str, Any]]]) -> Verdict:
    """One claim against records grouped by row key."""
    unit, scale = _unit(claim.metric)
    b = claim.b
    if b == "*":
        others = {k: _stats(v, claim.metric)[0] for k, v in groups.items() if k != claim.a}
        others = {k: v for k, v in others.items() if np.isfinite(v)}
        b = max(others, key=others.get) if others else "*"
    missing = [k for k in (claim.a, b) if k not in groups]
    why = f"no finished row {', '.join(missing)}".replace("row *", "other row")
    empty: list[str] = []
    if not missing:
        (ma, sa), (mb, sb) = _stats(groups[claim.a], claim.metric), _stats(groups[b], claim.metric)
        empty = [k for k, m in ((claim.a, ma), (b, mb)) if not np.isfinite(m)]
        why = f"no {claim.metric} value for row {', '.join(empty)}, e.g. no predictions"
    if missing or empty:
        nan = float("nan")
        text = f"{claim.text}: not measured ({why})"
        return Verdict(claim.text, claim.metric, claim.a, b, "not measured", nan, nan, claim.paper,
                       unit, text)  # fmt: skip
    if claim.metric == "fps_cpu":
        delta, margin = (ma - mb) / mb * 100, 10.0 * max(ma, mb) / mb
    elif claim.metric in DETERMINISTIC:
        delta, margin = ma - mb, 0.005 * max(abs(ma), abs(mb))
    else:
        delta, margin = (ma - mb) * scale, Z * float(np.hypot(sa, sb)) * scale
    if abs(delta) <= margin:
        verdict = "not distinguishable"
    elif np.sign(delta) == (claim.sense or 1):
        verdict = "supported"
    else:
        verdict = "contradicted"
    name_a, name_b = groups[claim.a][0]["row"], groups[b][0]["row"]
    says = (
        " (as claimed: no worse)" if claim.sense == 0 and verdict == "not distinguishable" else ""
    )
    text = (f"{claim.text}: **{verdict}**{says} - {name_a} {_fmt(ma, scale)} vs {name_b} "
            f"{_fmt(mb, scale)}: {delta:+.2f} {unit} (paper {claim.paper:+.2f}), noise "
            f"±{margin:.2f} {unit}")  # fmt: skip
    return Verdict(claim.text, claim.metric, claim.a, b, verdict, round(delta, 4),
                   round(margin, 4), claim.paper, unit, text)  # fmt: skip


def _fmt(v: float, scale: float) -> str:
    return f"{v * scale:.2f}" if np.isfinite(v) else "n/a"


def verdicts(study: str, records: Sequence[dict[str, Any]]) -> list[Verdict]:
    """Every claim of ``study`` (a key of :data:`CLAIMS`) judged on ``records``."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault(r["key"], []).append(r)
    return [judge(c, groups) for c in CLAIMS[study]]


def verdicts_markdown(found: Sequence[Verdict]) -> str:
    """A Markdown list of the verdicts, under a heading."""
    lines = ["### The paper's claims on our numbers", ""]
    lines += [f"- {v.text}" for v in found]
    lines += [
        "",
        "Noise margin: two standard errors of the difference (binomial on the counted cases, or "
        "seed-to-seed where larger); 0.5 % for counts; 10 % for FPS.",
        "",
    ]
    return "\n".join(lines)
