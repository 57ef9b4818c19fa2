"""Train / val / test splits by source image.

Seed 000 §2.1.2 expands 843 image pairs x5 by augmentation and *then* splits the 4215 pairs
8:1:1; seed 001 §2.3 does the same with x7. Splitting after augmenting puts flipped / brightened
copies of a training image into the test set, which inflates test scores (near-duplicate
leakage). Here the split is drawn over *source* images, and every augmented copy inherits the
split of its source.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from pickpoint.errors import ConfigError

SPLITS = ("train", "val", "test")


def parse_ratios(text: str | Sequence[float]) -> tuple[float, float, float]:
    """``"8:1:1"`` (or a 3-sequence) -> ``(8.0, 1.0, 1.0)``; validated."""
    parts = text.split(":") if isinstance(text, str) else list(text)
    try:
        vals = tuple(float(p) for p in parts)
    except (TypeError, ValueError):
        raise ConfigError(f"split ratios {text!r}: expected three numbers like 8:1:1") from None
    if len(vals) != 3 or min(vals) < 0 or sum(vals) <= 0:
        raise ConfigError(f"split ratios {text!r}: expected three non-negative numbers like 8:1:1")
    return vals  # type: ignore[return-value]


def split_counts(n: int, ratios: Sequence[float]) -> tuple[int, int, int]:
    """Largest-remainder rounding of ``n * ratios / sum(ratios)`` (sums to ``n`` exactly)."""
    r = np.asarray(ratios, dtype=np.float64)
    exact = n * r / r.sum()
    counts = np.floor(exact).astype(int)
    rest = n - int(counts.sum())
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[:rest]] += 1
    return int(counts[0]), int(counts[1]), int(counts[2])


def split_sources(
    source_ids: Iterable[str], ratios: Sequence[float] = (8, 1, 1), seed: int = 0
) -> dict[str, str]:
    """Map each unique source id to ``train`` / ``val`` / ``test``, reproducibly from ``seed``.

    The result depends only on the *set* of ids (sorted first), the ratios and the seed.
    """
    ids = sorted(set(source_ids))
    perm = np.random.default_rng(seed).permutation(len(ids))
    n_train, n_val, _ = split_counts(len(ids), ratios)
    out: dict[str, str] = {}
    for rank, j in enumerate(perm):
        out[ids[j]] = "train" if rank < n_train else ("val" if rank < n_train + n_val else "test")
    return out


def assign_splits(
    items: Iterable[tuple[str, str]], ratios: Sequence[float] = (8, 1, 1), seed: int = 0
) -> dict[str, str]:
    """``(item_id, source_id)`` pairs -> ``{item_id: split}``; copies share their source's split."""
    items = list(items)
    by_source = split_sources((s for _, s in items), ratios, seed)
    return {i: by_source[s] for i, s in items}
