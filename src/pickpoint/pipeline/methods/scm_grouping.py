"""Grouping detected lychee fruits into clusters (seed 003 §3.2, §1 "density-based clustering").

Seed 003 groups the detected fruit centres of an image with k-means (Table 6: k = 4, 8, 16 and
different "centroid selections") and with MeanShift, which gives the best average ARI (0.768,
§4) and is insensitive to its bandwidth within 30-50 px (§3.2). The paper clusters in the image
plane: it has no depth (§3.6). pickpoint adds clustering of 3D fruit centres in metres.

Pure functions on points; scikit-learn's ``KMeans`` / ``MeanShift`` through their public API:

* :func:`kmeans_groups`: k-means; the paper's "centroid selection" is the ``init`` argument
  (``"k-means++"`` or ``"random"``) with ``n_init`` initialisations (default 1, so that the
  choice of the initial centroids matters, as Table 6 studies it). A ``k`` larger than the number
  of distinct points is lowered to that number (:func:`effective_k`): every distinct point then
  is its own group.
* :func:`meanshift_groups`: MeanShift with a flat kernel of radius ``bandwidth`` (the points'
  unit); ``None`` estimates it (:func:`estimated_bandwidth`).
* :func:`group_fruits`: the method's entry point, in 2D (pixels) or 3D (metres), with the
  fallback for fruits without depth.
* :func:`cluster_rects`: a cluster's rectangle, the union of its fruits' boxes (§3.4).

Labels are renumbered 0, 1, ... in the order of each group's first member, so that the same
input always gives the same labels whatever order scikit-learn returns its centres in.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from pickpoint.errors import ConfigError, ShapeError

__all__ = [
    "GROUPING_METHODS",
    "INITS",
    "Grouping",
    "cluster_rects",
    "effective_k",
    "estimated_bandwidth",
    "group_fruits",
    "kmeans_groups",
    "meanshift_groups",
    "relabel",
]

#: Grouping algorithms of seed 003 §3.2.
GROUPING_METHODS = ("meanshift", "kmeans")
#: k-means centroid selections (our reading of Table 6's "centroid selections").
INITS = ("k-means++", "random")
#: scikit-learn's default quantile of :func:`sklearn.cluster.estimate_bandwidth`.
BANDWIDTH_QUANTILE = 0.3


def _points(points: np.ndarray, name: str = "points") -> np.ndarray:
    """(N, 2|3) float64 finite points, or a named error."""
    p = np.asarray(points, dtype=np.float64)
    if p.size == 0:
        return p.reshape(0, p.shape[-1] if p.ndim == 2 else 2)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ShapeError(f"{name} must be (N, 2) pixels or (N, 3) metres, got {p.shape}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ConfigError(f"{name}[{i}] = {p[i].tolist()} is not finite: cannot group NaN centres")
    return p


@functools.cache
def _threadpools():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _one_thread():
    """OpenMP limited to one thread: scikit-learn's k-means and neighbour searches start a
    thread team per call, which on a dozen points costs ten times the work on a busy machine
    (measured: MeanShift 89 ms -> 9 ms per frame of 10 fruits on 2 shared cores)."""
    return _threadpools().limit(limits=1, user_api="openmp")


def relabel(labels: np.ndarray) -> np.ndarray:
    """(N,) int64 labels renumbered 0, 1, ... by first appearance (-1 stays -1).

    Example:
        >>> relabel(np.array([5, 5, 2, -1, 5, 7])).tolist()
        [0, 0, 1, -1, 0, 2]
    """
    labels = np.asarray(labels).reshape(-1)
    out = np.full(labels.shape, -1, np.int64)
    seen: dict[int, int] = {}
    for i, lab in enumerate(labels.tolist()):
        if lab < 0:
            continue
        out[i] = seen.setdefault(int(lab), len(seen))
    return out


def effective_k(points: np.ndarray, k: int) -> int:
    """The k that k-means is run with: ``min(k, number of distinct points)``.

    scikit-learn refuses ``k > N`` and warns when fewer distinct points than ``k`` exist; seed 003
    Table 6 runs k = 16 on images with about 10 fruits (§3.1: 5463 fruits in 521 images), where
    the only sensible reading is "every fruit its own group". Raises on ``k < 1``.
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ConfigError(f"k-means k must be an integer >= 1, got {k!r}")
    p = _points(points)
    distinct = len(np.unique(p, axis=0)) if len(p) else 0
    return int(min(int(k), distinct))


def kmeans_groups(
    points: np.ndarray, k: int, init: str = "k-means++", seed: int = 0, n_init: int = 1
) -> np.ndarray:
    """k-means labels of N points (seed 003 §3.2, Table 6).

    Args:
        points: (N, 2) pixels or (N, 3) metres, finite.
        k: number of groups; lowered to the number of distinct points (:func:`effective_k`).
        init: the centroid selection, ``"k-means++"`` or ``"random"`` (``KMeans(init=...)``).
        seed: ``random_state`` of the initialisation.
        n_init: initialisations run (the best inertia is kept); 1 keeps the chosen centroids'
            effect visible.

    Returns:
        (N,) int64 labels 0..k'-1 (first-appearance order); (0,) for no point.

    Example:
        >>> kmeans_groups(np.array([[0, 0], [1, 0], [50, 0], [51, 0]]), k=2).tolist()
        [0, 0, 1, 1]
    """
    from sklearn.cluster import KMeans

    if init not in INITS:
        raise ConfigError(f"k-means init must be one of {', '.join(INITS)}, got {init!r}")
    if isinstance(n_init, bool) or not isinstance(n_init, int) or n_init < 1:
        raise ConfigError(f"k-means n_init must be an integer >= 1, got {n_init!r}")
    p = _points(points)
    k_eff = effective_k(p, k)
    if len(p) == 0:
        return np.zeros(0, np.int64)
    if k_eff == 1:
        return np.zeros(len(p), np.int64)
    km = KMeans(n_clusters=k_eff, init=init, n_init=n_init, random_state=seed)
    with _one_thread():
        return relabel(km.fit_predict(p))


def estimated_bandwidth(points: np.ndarray, quantile: float = BANDWIDTH_QUANTILE) -> float:
    """MeanShift bandwidth estimated from the points (their unit), 0.0 for coincident points.

    :func:`sklearn.cluster.estimate_bandwidth` averages each point's distance to its
    ``int(N * quantile)``-th nearest neighbour, counting the point itself; with sklearn's 0.3 and
    fewer than 7 points that neighbour *is* the point and the estimate is 0 whatever the data.
    Our rule: the quantile is raised to ``2.5 / N`` (capped at 1) so that at least the nearest
    other point counts. It is 0 only when those neighbours coincide with the points.

    Example:
        >>> estimated_bandwidth(np.array([[0.0, 0.0], [3.0, 4.0]]))
        5.0
    """
    from sklearn.cluster import estimate_bandwidth

    p = _points(points)
    if len(p) < 2:
        return 0.0
    q = min(1.0, max(float(quantile), 2.5 / len(p)))
    with _one_thread():
        return float(estimate_bandwidth(p, quantile=q))


def meanshift_groups(
    points: np.ndarray, bandwidth: float | None = None, bin_seeding: bool = False
) -> np.ndarray:
    """MeanShift labels of N points (seed 003 §3.2, flat kernel).

    Args:
        points: (N, 2) pixels or (N, 3) metres, finite.
        bandwidth: kernel radius in the points' unit (pixels for 2D centres, metres for 3D);
            ``None`` = :func:`estimated_bandwidth`. When that estimate is 0 (all points
            coincide with their neighbours) the points form one group.
        bin_seeding: ``MeanShift(bin_seeding=...)``: seeds on a grid of the bandwidth instead of
            at every point (faster on many points, same groups on well separated ones).

    Returns:
        (N,) int64 labels (first-appearance order); (0,) for no point; [0] for one.

    Raises:
        ConfigError: a bandwidth that is not a finite number > 0, naming it.

    Example:
        >>> meanshift_groups(np.array([[0, 0], [10, 0], [200, 0]]), bandwidth=40).tolist()
        [0, 0, 1]
    """
    from sklearn.cluster import MeanShift

    if bandwidth is not None and (
        isinstance(bandwidth, bool)
        or not isinstance(bandwidth, int | float | np.number)
        or not math.isfinite(bandwidth)
        or bandwidth <= 0
    ):
        raise ConfigError(f"MeanShift bandwidth must be a finite number > 0 or None, got "
                          f"{bandwidth!r}")  # fmt: skip
    p = _points(points)
    if len(p) < 2:
        return np.zeros(len(p), np.int64)
    bw = estimated_bandwidth(p) if bandwidth is None else float(bandwidth)
    if bw <= 0:
        return np.zeros(len(p), np.int64)
    with warnings.catch_warnings(), _one_thread():
        # bin seeding on few points can leave no bin with min_bin_freq points; sklearn then
        # warns and seeds at every point, which is what we want
        warnings.simplefilter("ignore", UserWarning)
        ms = MeanShift(bandwidth=bw, bin_seeding=bin_seeding)
        return relabel(ms.fit_predict(p))


@dataclass(frozen=True)
class Grouping:
    """Result of :func:`group_fruits` for N fruits.

    Attributes:
        labels: (N,) int64 group of each fruit, 0..C-1 in first-appearance order.
        space: ``"2d"`` or ``"3d"``: the space the groups were formed in (``"3d"`` asked for,
            but no fruit with depth, gives ``"2d"``).
        bandwidth: the MeanShift bandwidth used (px for 2D, m for 3D; NaN for k-means).
        k: the k used by k-means (after :func:`effective_k`; 0 for MeanShift).
        fallback: (N,) bool, fruits grouped without depth in a 3D grouping (their nearest
            grouped neighbour in the image lent them its group, see :func:`group_fruits`).
    """

    labels: np.ndarray
    space: str
    bandwidth: float
    k: int
    fallback: np.ndarray

    @property
    def num_groups(self) -> int:
        return int(self.labels.max() + 1) if self.labels.size else 0


def group_fruits(
    centres_px: np.ndarray,
    xyz_m: np.ndarray | None = None,
    method: str = "meanshift",
    bandwidth_px: float | None = 40.0,
    bandwidth_m: float | None = 0.08,
    k: int = 8,
    init: str = "k-means++",
    seed: int = 0,
    n_init: int = 1,
) -> Grouping:
    """Group N fruits by their centres, in the image (seed 003 §3.2) or in 3D (pickpoint).

    Args:
        centres_px: (N, 2) fruit centres, pixels (the box centres the paper clusters).
        xyz_m: (N, 3) camera-frame fruit centres, metres, NaN rows for fruits without depth;
            ``None`` groups in 2D. With it, the fruits with a 3D centre are grouped in 3D
            (bandwidth in metres); each fruit without one takes the group of its nearest
            grouped fruit in the image when that lies within ``bandwidth_px`` (MeanShift; any
            distance for k-means), else it starts a group of its own. Without any 3D centre the
            grouping falls back to 2D.
        method: ``"meanshift"`` or ``"kmeans"``.
        bandwidth_px, bandwidth_m: MeanShift bandwidth in pixels (2D) / metres (3D); ``None``
            estimates it from the points (:func:`estimated_bandwidth`).
        k, init, seed, n_init: k-means settings (:func:`kmeans_groups`).

    Returns:
        A :class:`Grouping`; no fruit gives empty labels, one fruit the group [0].

    Example:
        >>> g = group_fruits(np.array([[10.0, 10], [20, 10], [300, 10]]))
        >>> g.labels.tolist(), g.space
        ([0, 0, 1], '2d')
    """
    if method not in GROUPING_METHODS:
        raise ConfigError(f"grouping method must be one of {', '.join(GROUPING_METHODS)}, got "
                          f"{method!r}")  # fmt: skip
    c = _points(centres_px, "centres_px")
    if c.shape[1] != 2:
        raise ShapeError(f"centres_px must be (N, 2) pixels, got {c.shape}")
    n = len(c)

    def run(points: np.ndarray, bw: float | None) -> tuple[np.ndarray, float, int]:
        if method == "kmeans":
            return kmeans_groups(points, k, init, seed, n_init), math.nan, effective_k(points, k)
        used = estimated_bandwidth(points) if bw is None else float(bw)
        if used <= 0:  # coincident points (or one): one group
            return np.zeros(len(points), np.int64), used, 0
        return meanshift_groups(points, used), used, 0

    none = np.zeros(n, bool)
    if xyz_m is None:
        labels, bw, k_used = run(c, bandwidth_px)
        return Grouping(labels, "2d", bw, k_used, none)
    xyz = np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3) if n else np.zeros((0, 3))
    if xyz.shape != (n, 3):
        raise ShapeError(f"xyz_m must be (N, 3) = ({n}, 3) metres, got {np.shape(xyz_m)}")
    has = np.isfinite(xyz).all(axis=1)
    if not has.any():
        labels, bw, k_used = run(c, bandwidth_px)
        return Grouping(labels, "2d", bw, k_used, none)
    sub, bw, k_used = run(xyz[has], bandwidth_m)
    labels = np.full(n, -1, np.int64)
    labels[has] = sub
    grouped = np.flatnonzero(has)
    reach = math.inf if method == "kmeans" or bandwidth_px is None else float(bandwidth_px)
    nxt = int(sub.max()) + 1
    for i in np.flatnonzero(~has):  # a handful of fruits without depth
        d = np.linalg.norm(c[grouped] - c[i], axis=1)
        j = int(np.argmin(d))
        if d[j] <= reach:
            labels[i] = labels[grouped[j]]
        else:
            labels[i], nxt = nxt, nxt + 1
    return Grouping(relabel(labels), "3d", bw, k_used, ~has)


def cluster_rects(boxes: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(C, 4) float64 rectangle of each group 0..C-1: the union of its members' boxes.

    Seed 003 §3.4 starts the picking-point search from the cluster's "maximum external
    rectangle"; for a cluster of fruit boxes that is their union box. Labels -1 are ignored.

    Example:
        >>> cluster_rects(np.array([[0, 0, 10, 10], [5, 2, 20, 30]]), np.array([0, 0])).tolist()
        [[0.0, 0.0, 20.0, 30.0]]
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    lab = np.asarray(labels).reshape(-1)
    if lab.shape[0] != b.shape[0]:
        raise ShapeError(f"labels has {lab.shape[0]} entries for {b.shape[0]} boxes")
    c = int(lab.max()) + 1 if lab.size and lab.max() >= 0 else 0
    out = np.zeros((c, 4), np.float64)
    for g in range(c):
        m = b[lab == g]
        if not len(m):
            out[g] = np.nan
            continue
        out[g] = [m[:, 0].min(), m[:, 1].min(), m[:, 2].max(), m[:, 3].max()]
    return out
