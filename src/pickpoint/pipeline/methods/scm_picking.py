"""The picking point of a lychee cluster on its branch, and the clusters' harvest priority.

Seed 003 §3.4, Fig. 25: the cluster's "maximum external rectangle" is moved up pixel by pixel
over the branch mask of the semantic segmentation; in each row the horizontal distance between
the *inner* intersection points of the rectangle's top edge with the branches is measured. When
it reaches 0 (the intersection points coincide: the branches have merged) that point is the
picking point (Fig. 25a); when it never does, the highest branch point is (Fig. 25b).

The details the paper leaves open, as :func:`picking_point` settles them:

* **Columns and start row.** The rectangle is clipped to the image; its columns are the pixels
  ``floor(x1) .. ceil(x2) - 1``; the scan starts at the row holding its top edge
  (``floor(y1)``), not a few pixels inside: inside the rectangle lie the fruit, not the branch.
* **Runs.** In each row the branch pixels within those columns form runs (maximal horizontal
  segments). With two or more runs the distance is ``(first pixel of the rightmost run) - (last
  pixel of the leftmost run)``, pixels; with one run the distance is 0 - but only a run that
  touches both inner points of the last two-run row (within one pixel per row climbed since) is
  a merge. A single run that touches one side only means one branch ended there: the scan goes
  on (the distance is undefined, not 0).
* **A single stalk directly above the cluster.** When the first row with branch pixels has one
  run, the cluster hangs from one stalk: that row's run centre is the picking point (rule
  ``converged``), the cut nearest the fruit.
* **Rows without branch pixels** are climbed through (segmentation gaps in thin branches are the
  failure cases of §3.4); ``max_gap_px`` stops the scan after that many empty rows once the
  branch was seen (``None``: never, the paper's description).
* **Highest point** (rule ``highest``): the topmost branch pixel within the columns, at or above
  the start row; among several in that row the one nearest the rectangle's centre column.
* **No branch pixel** in those columns at or above the start row: ``xy = None``, rule ``none``.

Points are continuous pixel coordinates with the origin at the image's top-left corner: the
centre of pixel (column c, row r) is (c + 0.5, r + 0.5), as everywhere in ``HarvestResult``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pickpoint.errors import ConfigError, ShapeError

__all__ = ["PICK_RULES", "SCANS", "PickingPoint", "cut_depth_m", "harvest_priority",
           "picking_point", "tracked_picking_point"]  # fmt: skip

#: Picking-point rules; the index is the ``x_pick_rule`` attribute of a cluster target.
#: ``no_segmentation``: the method ran without a branch model (no mask to scan).
PICK_RULES = ("none", "converged", "highest", "no_segmentation")
#: The two scans: ``paper`` (:func:`picking_point`, §3.4 as written) and ``tracked``
#: (:func:`tracked_picking_point`, pickpoint's: only the branches that reach the cluster).
SCANS = ("paper", "tracked")


@dataclass(frozen=True)
class PickingPoint:
    """The picking point of one cluster (seed 003 §3.4).

    Attributes:
        xy: (2,) float64 pixels (corner origin), or ``None`` for rule ``none``.
        rule: ``"converged"`` (Fig. 25a), ``"highest"`` (Fig. 25b) or ``"none"``.
        row: the image row of the point (-1 for none).
        rows: (K,) int64 the rows scanned, from the start row upwards.
        gaps: (K,) float64 the inner distance in each scanned row, pixels (0 at the merge, NaN
            where a row has fewer than two runs), for plots of Fig. 25's blue dotted line;
            for :func:`tracked_picking_point` the number of tracked runs in each row.
    """

    xy: np.ndarray | None
    rule: str
    row: int = -1
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), compare=False)
    gaps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float64), compare=False)


def _rect(rect: np.ndarray) -> tuple[float, float, float, float]:
    r = np.asarray(rect, dtype=np.float64).reshape(-1)
    if r.shape != (4,) or not np.isfinite(r).all():
        raise ConfigError(f"rect must be 4 finite numbers x1, y1, x2, y2 (pixels), got "
                          f"{np.asarray(rect).tolist()}")  # fmt: skip
    x1, y1, x2, y2 = (float(v) for v in r)
    if x2 <= x1 or y2 < y1:
        raise ConfigError(f"rect {r.tolist()} is degenerate: need x1 < x2 and y1 <= y2")
    return x1, y1, x2, y2


def _scan_window(branch_mask: np.ndarray, rect: np.ndarray):
    """Checked mask (bool) and rect, the rectangle's columns ``c0..c1-1`` clipped to the image
    and its top row ``r0``; mask ``None`` when no scan is possible (empty image or mask, no
    column inside)."""
    m = np.asarray(branch_mask)
    if m.ndim != 2:
        raise ShapeError(f"branch_mask must be (H, W), got {m.shape}")
    m = m.astype(bool, copy=False)
    x1, y1, x2, y2 = _rect(rect)
    h, w = m.shape
    c0, c1 = max(0, math.floor(x1)), min(w, math.ceil(x2))
    if h == 0 or c1 <= c0 or not m.any():
        return None, (x1, y1, x2, y2), c0, c1, 0
    return m, (x1, y1, x2, y2), c0, c1, min(max(math.floor(y1), 0), h - 1)


def picking_point(
    branch_mask: np.ndarray, rect: np.ndarray, max_gap_px: int | None = None
) -> PickingPoint:
    """Seed 003 §3.4's picking point of the cluster in ``rect`` on ``branch_mask``.

    Args:
        branch_mask: (H, W) bool (or 0/1 integers), True on branch pixels.
        rect: (4,) ``x1, y1, x2, y2`` the cluster rectangle, pixels (corner origin); clipped to
            the image.
        max_gap_px: stop after this many rows without branch pixels once the branch was seen
            (``None``: climb to the image top).

    Returns:
        A :class:`PickingPoint` (see the module docstring for the rules).

    Raises:
        ShapeError: a mask that is not 2D. ConfigError: a rect that is not finite or has
            ``x2 <= x1`` or ``y2 < y1``.

    Example:
        >>> m = np.zeros((20, 20), bool); m[0:10, 9] = True  # one stalk above the box
        >>> p = picking_point(m, [5.0, 10.0, 15.0, 18.0])
        >>> p.rule, p.xy.tolist()
        ('converged', [9.5, 9.5])
    """
    m, (x1, y1, x2, y2), c0, c1, r0 = _scan_window(branch_mask, rect)
    if m is None:
        return PickingPoint(None, "none")
    sub = m[: r0 + 1, c0:c1]  # rows 0..r0 of the rectangle's columns
    if not sub.any():
        return PickingPoint(None, "none")
    width = c1 - c0
    pad = np.zeros((sub.shape[0], width + 2), np.int8)
    pad[:, 1:-1] = sub
    d = np.diff(pad, axis=1)  # (R, width + 1): +1 where a run starts, -1 one past its end
    starts, ends = d == 1, d == -1
    count = starts.sum(axis=1)
    first_start = np.argmax(starts, axis=1)
    first_end = np.argmax(ends, axis=1) - 1  # last pixel of the leftmost run
    last_start = width - np.argmax(starts[:, ::-1], axis=1)  # first pixel of the rightmost run
    last_end = width - np.argmax(ends[:, ::-1], axis=1) - 1

    rows: list[int] = []
    gaps: list[float] = []
    prev: tuple[int, int, int] | None = None  # (row, inner left, inner right) of the last 2-run row
    seen, empty = False, 0

    def done(rule: str, r: int, col: float) -> PickingPoint:
        xy = np.array([c0 + col, r + 0.5], np.float64)
        return PickingPoint(xy, rule, r, np.asarray(rows, np.int64), np.asarray(gaps))

    for r in range(r0, -1, -1):
        n = int(count[r])
        if n == 0:
            rows.append(r)
            gaps.append(math.nan)
            empty += 1
            if seen and max_gap_px is not None and empty > max_gap_px:
                break
            continue
        empty = 0
        if n >= 2:
            rows.append(r)
            gaps.append(float(last_start[r] - first_end[r]))
            prev, seen = (r, int(first_end[r]), int(last_start[r])), True
            continue
        s, e = int(first_start[r]), int(last_end[r])
        centre = (s + e + 1) / 2.0
        if not seen:  # one stalk straight above the cluster
            rows.append(r)
            gaps.append(0.0)
            return done("converged", r, centre)
        if prev is not None:
            tol = prev[0] - r
            if s <= prev[1] + tol and e >= prev[2] - tol:  # the two branches meet here
                rows.append(r)
                gaps.append(0.0)
                return done("converged", r, centre)
        rows.append(r)  # one branch ended: no distance, climb on
        gaps.append(math.nan)
    # Fig. 25b: the distance never reached 0: the highest branch pixel in the columns
    top = int(np.argmax(sub.any(axis=1)))
    cols = np.flatnonzero(sub[top]) + 0.5
    mid = (min(max(x1, c0), c1) + min(max(x2, c0), c1)) / 2.0 - c0
    col = float(cols[np.argmin(np.abs(cols - mid))])
    return done("highest", top, col)


def _row_runs(row: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) pixel of each run of True in a 1D bool row."""
    d = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist()
    return list(zip(starts, ends, strict=True))


def tracked_picking_point(
    branch_mask: np.ndarray, rect: np.ndarray, max_width_px: float = 12.0,
    max_gap_px: int = 4, seed_rows: int = 4, width_tol_px: float = 1.5,
) -> PickingPoint:  # fmt: skip
    """Seed 003 §3.4's scan restricted to the branches that reach the cluster (pickpoint's).

    :func:`picking_point` takes every branch pixel in the rectangle's columns, so a main branch,
    a neighbour's stalk or a twig crossing those columns keeps the inner distance from ever
    reaching 0 (on our scenes with true boxes and true masks 64 % of the cuts land within 10 px,
    docs/seed003.md). This scan climbs the same rows but follows only the runs connected, row to
    row, to those met at the rectangle's top (the union of its top ``seed_rows`` rows, so that a
    thin sub-branch with a one-pixel gap there is not lost); it stops at a run wider than
    ``max_width_px`` (the carrier branch), after ``max_gap_px`` rows without a connected run, or
    where a single run splits again upwards (the stalk met another branch). The cut is the foot
    of the last single-run stretch: the row where the tracked sub-branches have merged for good,
    moved up while the run is wider than the stretch's stalk (median width of its upper half)
    by more than ``width_tol_px`` (sub-branches that leave the fork at a narrow angle touch for a
    few rows). No single-run stretch: the top of the tracked branches (rule ``highest``, Fig.
    25b). Same arguments, result and pixel convention as :func:`picking_point`.

    Example:
        >>> m = np.zeros((30, 30), bool)
        >>> for r in range(12, 20): m[r, 15 - (r - 11)] = m[r, 15 + (r - 11)] = True  # a V
        >>> m[:12, 15] = True  # the stalk
        >>> m[5, :] = True  # a main branch crossing the columns: ignored
        >>> p = tracked_picking_point(m, [2.0, 19.0, 28.0, 28.0])
        >>> p.rule, p.xy.tolist()
        ('converged', [15.5, 11.5])
    """
    m, (x1, y1, x2, y2), c0, c1, r0 = _scan_window(branch_mask, rect)
    if m is None:
        return PickingPoint(None, "none")
    scan: list[tuple[int, list[tuple[int, int]]]] = []
    tracked: list[tuple[int, int]] | None = None
    last = r0
    for r in range(r0, -1, -1):
        if tracked is None:
            lo = max(0, r - seed_rows + 1)
            window = m[lo : r + 1, c0:c1]
            runs = [(s, e) for s, e in _row_runs(window.any(axis=0)) if e - s + 1 <= max_width_px]
            if runs:  # the lowest window row that shows them is where the branches are
                r_low = lo + int(np.flatnonzero(window.any(axis=1)).max())
                tracked, last = runs, r_low
                scan.append((r_low, runs))
            continue
        if r >= last:  # rows the seed window already covered
            continue
        tol = last - r  # one pixel of sideways drift per row climbed
        cont = [(s, e) for s, e in _row_runs(m[r, c0:c1])
                if any(s <= te + tol and e >= ts - tol for ts, te in tracked)]  # fmt: skip
        if not cont:
            if last - r > max_gap_px:
                break
            continue
        if any(e - s + 1 > max_width_px for s, e in cont):
            break  # the carrier branch
        if len(tracked) == 1 and len(cont) >= 2 and len(scan) > 1:
            break  # a single stalk splitting upwards: it met another branch
        tracked, last = cont, r
        scan.append((r, cont))
    rows = np.asarray([r for r, _ in scan], np.int64)
    counts = np.asarray([len(runs) for _, runs in scan], np.float64)

    def done(rule: str, r: int, run: tuple[int, int]) -> PickingPoint:
        xy = np.array([c0 + (run[0] + run[1] + 1) / 2.0, r + 0.5], np.float64)
        return PickingPoint(xy, rule, r, rows, counts)

    if not scan:
        return PickingPoint(None, "none")
    i = len(scan)
    while i > 0 and len(scan[i - 1][1]) == 1:
        i -= 1
    stretch = scan[i:]
    if not stretch:  # the tracked branches never merged: their top (Fig. 25b)
        r, runs = scan[-1]
        return done("highest", r, runs[len(runs) // 2])
    widths = np.array([runs[0][1] - runs[0][0] + 1 for _, runs in stretch], np.float64)
    stalk = float(np.median(widths[len(widths) // 2 :]))
    j = 0
    while j < len(stretch) - 1 and widths[j] > stalk + width_tol_px:
        j += 1
    return done("converged", stretch[j][0], stretch[j][1][0])


def cut_depth_m(
    depth_mm: np.ndarray, branch_mask: np.ndarray, xy: np.ndarray, radius_px: int = 4,
    percentile: float = 10.0,
) -> float:  # fmt: skip
    """Depth of a picking point on a thin branch: the ``percentile`` (default the 10th) of the
    depths (metres) of the *branch* pixels with a reading in the (2 r + 1)^2 window around the
    point; NaN without any.

    A branch is a few pixels wide, so most of a window around the cut lies on what is behind
    it; restricting the depths to the branch mask keeps the branch's own. A low percentile
    rather than the median: a segmented branch is a pixel or two wider than the branch, and a
    depth sensor's flying pixels at its edges lie between the branch and the background, so the
    nearest readings are the branch's (on our held-out frames the median put cuts beyond the
    working distance, docs/seed003.md).

    Example:
        >>> d = np.full((9, 9), 900, np.uint16); d[:, 4] = 500
        >>> m = np.zeros((9, 9), bool); m[:, 4] = True
        >>> cut_depth_m(d, m, np.array([4.5, 4.5]), radius_px=2)
        0.5
    """
    dep = np.asarray(depth_mm)
    msk = np.asarray(branch_mask, bool)
    if dep.shape != msk.shape:
        raise ShapeError(f"depth {dep.shape} and branch mask {msk.shape} differ in size")
    p = np.asarray(xy, np.float64).reshape(-1)
    if p.shape != (2,) or not np.isfinite(p).all():
        return math.nan
    c, r = math.floor(p[0]), math.floor(p[1])
    h, w = dep.shape
    ys, ye = max(r - radius_px, 0), min(r + radius_px + 1, h)
    xs, xe = max(c - radius_px, 0), min(c + radius_px + 1, w)
    if ys >= ye or xs >= xe:
        return math.nan
    win, on = dep[ys:ye, xs:xe], msk[ys:ye, xs:xe]
    vals = win[on & (win > 0)]
    return float(np.percentile(vals, percentile)) / 1000.0 if vals.size else math.nan


def harvest_priority(
    fruit_counts: np.ndarray, depth_m: np.ndarray, cut_y: np.ndarray, candidates: np.ndarray
) -> np.ndarray:
    """Harvest order of C clusters: (C,) int64 rank 0, 1, ... on ``candidates``, -1 elsewhere.

    Seed 003 §1 derives "an adaptive harvesting sequence" from the clustering and §4 calls the
    clusters "priority harvesting regions", without the rule (our copy lacks §2). Ours: more
    fruits first (one cut harvests the most), then the nearer cut point (``depth_m``, NaN last),
    then the higher one in the image (smaller ``cut_y``: what falls from a cut does not hit
    clusters still to pick).

    Example:
        >>> harvest_priority(np.array([2, 5, 5]), np.array([0.4, 0.6, 0.5]),
        ...                  np.array([10.0, 10, 10]), np.array([True, True, True])).tolist()
        [2, 1, 0]
    """
    cnt = np.asarray(fruit_counts, np.int64).reshape(-1)
    n = cnt.shape[0]
    z = np.asarray(depth_m, np.float64).reshape(n)
    y = np.asarray(cut_y, np.float64).reshape(n)
    cand = np.asarray(candidates, bool).reshape(n)
    order = np.full(n, -1, np.int64)
    idx = np.flatnonzero(cand)
    if idx.size:
        zk = np.where(np.isfinite(z[idx]), z[idx], np.inf)
        yk = np.where(np.isfinite(y[idx]), y[idx], np.inf)
        ranked = np.lexsort((yk, zk, -cnt[idx]))  # the last key sorts first
        order[idx[ranked]] = np.arange(idx.size)
    return order
