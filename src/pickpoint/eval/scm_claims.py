"""Seed 003's detection claims (§3.1, Tables 2-5, §4) checked against our measured records.

Verdicts: ``supported`` (the difference has the claimed sign and exceeds the margin), ``not
supported`` (the other sign, beyond the margin), ``not distinguishable at this budget`` (within
the margin) and ``not measured`` (a row, seed or subset is missing).

Margin of a difference of means (P, R, F1, mAP, in points):

* with two or more seeds per row: the **seed spread**, the larger of the two rows' sample
  standard deviations over seeds (``ddof=1``) - a difference smaller than what changing the
  seed alone does is not distinguishable;
* never less than the **noise floor**, two binomial standard errors of the difference of two
  shares measured on ``n`` fruits each (``sqrt(p~ (1 - p~) / n)`` with ``p~ = (p n + 1) / (n +
  2)``, ``n`` the ground-truth fruits of the test split or subset); with one seed the floor is
  the whole margin and the seed-to-seed variation is not measured (the text says so).

"YOLO-SCM's standard deviation over seeds is lower" (§3.1, Table 4) is a claim about variances:
one-sided F-test at 5 %, ``supported`` when ``var(YOLO11s) / var(YOLO-SCM)`` exceeds
``F(0.95; n_b - 1, n_a - 1)`` (for 3 seeds each: a standard-deviation ratio above 4.36), ``not
supported`` when the ratio the other way exceeds its critical value, otherwise not
distinguishable. "Beats YOLO11s in every subset" (§3.1, Tables 2-3) is ``supported`` only when
every subset claim is, ``not supported`` when any is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pickpoint.eval.scm_scoring import LIGHTS, OCCLUSIONS

__all__ = ["CLAIMS", "Claim", "NOT_DISTINGUISHABLE", "Verdict", "judge", "verdicts",
           "verdicts_markdown"]  # fmt: skip

Z = 2.0
SUPPORTED, NOT_SUPPORTED, NOT_MEASURED = "supported", "not supported", "not measured"
NOT_DISTINGUISHABLE = "not distinguishable at this budget"
_LABEL = {"p": "P", "r": "R", "f1": "F1", "map50": "mAP50", "map50_95": "mAP50-95"}
_SUBSET = {"low": "low light", "strong": "strong light", "shadow": "shadow",
           "fruit": "fruit occlusion", "leaf": "branch-and-leaf occlusion"}  # fmt: skip


@dataclass(frozen=True)
class Claim:
    """Row ``a``'s ``metric`` is higher than row ``b``'s (``kind="mean"``), or its standard
    deviation over seeds is lower (``kind="std"``); on the test-split ``subset`` when given."""

    text: str
    metric: str
    a: str
    b: str
    kind: str = "mean"
    subset: str | None = None


def _beats(metric: str, subset: str | None = None) -> Claim:
    where = f" under {_SUBSET[subset]}" if subset else ""
    return Claim(f"YOLO-SCM beats YOLO11s{where} ({_LABEL[metric]})", metric, "yolo-scm",
                 "yolo11s", subset=subset)  # fmt: skip


_SUBSET_CLAIMS = tuple(_beats(m, s) for s in (*LIGHTS, *OCCLUSIONS) for m in ("p", "r", "f1"))
#: The claim of §3.1 / §4 that stands for all the subset claims above.
EVERY_SUBSET = "YOLO-SCM beats YOLO11s in every light and occlusion subset (P, R and F1)"

CLAIMS: dict[str, tuple[Claim, ...]] = {
    "scm-ablation": (
        Claim("SimAM helps: +SimAM beats YOLO11s (mAP50)", "map50", "simam", "yolo11s"),
        Claim("CMUNeXt helps: +SimAM +CMUNeXt beats +SimAM (mAP50)", "map50", "simam-cmunext",
              "simam"),
        Claim("MPDIoU helps: YOLO-SCM beats +SimAM +CMUNeXt (mAP50)", "map50", "yolo-scm",
              "simam-cmunext"),
        Claim("MPDIoU sharpens boxes: YOLO-SCM beats +SimAM +CMUNeXt (mAP50-95)", "map50_95",
              "yolo-scm", "simam-cmunext"),
        _beats("map50"),
    ),
    "scm-seeds": (
        _beats("p"), _beats("r"), _beats("map50"),
        *(Claim(f"YOLO-SCM's std over seeds is lower than YOLO11s' ({_LABEL[m]})", m,
                "yolo-scm", "yolo11s", "std") for m in ("p", "r", "map50", "map50_95")),
    ),
    "scm-conditions": _SUBSET_CLAIMS,
}  # fmt: skip


@dataclass(frozen=True)
class Verdict:
    """The outcome of one claim: ``delta`` and ``margin`` in points (``std`` claims: ``delta``
    is the difference of the standard deviations, ``margin`` the ratio the F-test needs)."""

    claim: str
    metric: str
    subset: str | None
    a: str
    b: str
    verdict: str
    delta: float
    margin: float
    rule: str
    text: str


def _values(recs: Sequence[dict[str, Any]], metric: str, subset: str | None) -> np.ndarray:
    vals = []
    for r in recs:
        src = (r.get("subsets") or {}).get(subset) if subset else r
        v = src.get(metric) if isinstance(src, dict) else None
        vals.append(np.nan if v is None else float(v))
    v = np.array(vals, np.float64)
    return v[np.isfinite(v)]


def _fruits(recs: Sequence[dict[str, Any]], subset: str | None) -> float:
    if subset:
        n = [((r.get("subsets") or {}).get(subset) or {}).get("fruits", 0) for r in recs]
    else:
        n = [r.get("n_test_fruits", 0) for r in recs]
    return float(np.mean(n)) if n else 0.0


def _floor(ma: float, na: float, mb: float, nb: float) -> float:
    if min(na, nb) <= 0:
        return float("inf")
    var = 0.0
    for m, n in ((ma, na), (mb, nb)):
        pt = (m * n + 1) / (n + 2)
        var += pt * (1 - pt) / n
    return Z * float(np.sqrt(var))


def _unmeasured(claim: Claim, why: str) -> Verdict:
    nan = float("nan")
    return Verdict(claim.text, claim.metric, claim.subset, claim.a, claim.b, NOT_MEASURED, nan,
                   nan, "", f"{claim.text}: not measured ({why})")  # fmt: skip


def _judge_std(claim: Claim, va: np.ndarray, vb: np.ndarray, na: str, nb: str) -> Verdict:
    from scipy.stats import f

    if va.size < 2 or vb.size < 2:
        return _unmeasured(claim, "a standard deviation needs two or more seeds per row")
    sa, sb = float(va.std(ddof=1)), float(vb.std(ddof=1))
    crit = float(f.ppf(0.95, vb.size - 1, va.size - 1))  # var_b / var_a under H0
    crit_other = float(f.ppf(0.95, va.size - 1, vb.size - 1))
    if sa == sb:
        verdict = NOT_DISTINGUISHABLE
    elif sa == 0 or (sb / sa) ** 2 > crit:
        verdict = SUPPORTED
    elif sb == 0 or (sa / sb) ** 2 > crit_other:
        verdict = NOT_SUPPORTED
    else:
        verdict = NOT_DISTINGUISHABLE
    need = float(np.sqrt(crit))
    rule = f"F-test 5 % one-sided: std ratio > {need:.2f} needed"
    text = (f"{claim.text}: **{verdict}** - std {na} {sa * 100:.2f} vs {nb} {sb * 100:.2f} "
            f"points over {va.size} / {vb.size} seeds ({rule})")  # fmt: skip
    return Verdict(claim.text, claim.metric, claim.subset, claim.a, claim.b, verdict,
                   round((sa - sb) * 100, 4), round(need, 4), rule, text)  # fmt: skip


def judge(claim: Claim, groups: dict[str, list[dict[str, Any]]]) -> Verdict:
    """One claim against records grouped by row key (module docstring for the rule)."""
    missing = [k for k in (claim.a, claim.b) if k not in groups]
    if missing:
        return _unmeasured(claim, f"no finished row {', '.join(missing)}")
    va, vb = (_values(groups[k], claim.metric, claim.subset) for k in (claim.a, claim.b))
    name_a, name_b = groups[claim.a][0]["row"], groups[claim.b][0]["row"]
    if va.size == 0 or vb.size == 0:
        where = f" on subset {claim.subset!r}" if claim.subset else ""
        return _unmeasured(claim, f"no {claim.metric} value{where}")
    na, nb = (_fruits(groups[k], claim.subset) for k in (claim.a, claim.b))
    if claim.subset and min(na, nb) == 0:
        return _unmeasured(claim, f"subset {claim.subset!r} holds no fruit")
    if claim.kind == "std":
        return _judge_std(claim, va, vb, name_a, name_b)
    ma, mb = float(va.mean()), float(vb.mean())
    floor = _floor(ma, na, mb, nb)
    if va.size >= 2 and vb.size >= 2:
        spread = max(float(va.std(ddof=1)), float(vb.std(ddof=1)))
        margin = max(spread, floor)
        rule = (f"seed spread {spread * 100:.2f} (max sample std over {va.size} / {vb.size} "
                f"seeds), floor {floor * 100:.2f}")  # fmt: skip
    else:
        margin = floor
        rule = f"one seed: noise floor {floor * 100:.2f} (2 binomial SE), seed spread unmeasured"
    delta = ma - mb
    if abs(delta) <= margin:
        verdict = NOT_DISTINGUISHABLE
    else:
        verdict = SUPPORTED if delta > 0 else NOT_SUPPORTED
    text = (f"{claim.text}: **{verdict}** - {name_a} {ma * 100:.2f} vs {name_b} {mb * 100:.2f}: "
            f"{delta * 100:+.2f} points, margin ±{margin * 100:.2f} ({rule})")  # fmt: skip
    return Verdict(claim.text, claim.metric, claim.subset, claim.a, claim.b, verdict,
                   round(delta * 100, 4), round(margin * 100, 4), rule, text)  # fmt: skip


def _every_subset(found: Sequence[Verdict]) -> Verdict:
    kinds = [v.verdict for v in found]
    if NOT_SUPPORTED in kinds:
        verdict = NOT_SUPPORTED
    elif all(k == SUPPORTED for k in kinds):
        verdict = SUPPORTED
    elif NOT_MEASURED in kinds:
        verdict = NOT_MEASURED
    else:
        verdict = NOT_DISTINGUISHABLE
    counts = ", ".join(f"{kinds.count(k)} {k}" for k in (SUPPORTED, NOT_SUPPORTED,
                       NOT_DISTINGUISHABLE, NOT_MEASURED) if kinds.count(k))  # fmt: skip
    nan = float("nan")
    rule = "supported only if every subset claim is; not supported if any is"
    text = f"{EVERY_SUBSET}: **{verdict}** - {counts} of {len(kinds)}"
    return Verdict(EVERY_SUBSET, "p,r,f1", "all subsets", "yolo-scm", "yolo11s", verdict, nan,
                   nan, rule, text)  # fmt: skip


def verdicts(study: str, records: Sequence[dict[str, Any]]) -> list[Verdict]:
    """Every claim of ``study`` (a key of :data:`CLAIMS`) judged on ``records``; scm-conditions
    ends with the every-subset claim."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault(r["key"], []).append(r)
    found = [judge(c, groups) for c in CLAIMS[study]]
    if study == "scm-conditions":
        found.append(_every_subset(found))
    return found


def verdicts_markdown(found: Sequence[Verdict]) -> str:
    """A Markdown list of the verdicts, under a heading, with the rule."""
    lines = ["### The paper's claims on our numbers", ""]
    lines += [f"- {v.text}" for v in found]
    lines += [
        "",
        "Margin (docs/seed003-experiments.md): a difference smaller than the seed spread (the "
        "larger sample std over seeds) is not distinguishable; never less than the noise floor "
        "of two binomial standard errors on the fruits scored, which is the whole margin with "
        "one seed. Standard deviations: one-sided F-test at 5 %. The paper's Tables 2-5 are not "
        "in our copy of seed 003, so no paper difference is quoted beside ours.",
        "",
    ]
    return "\n".join(lines)
