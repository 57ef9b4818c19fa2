"""Splits by source image."""

from __future__ import annotations

import pytest

from pickpoint.data.split import assign_splits, parse_ratios, split_counts, split_sources
from pickpoint.errors import ConfigError


def test_counts_and_determinism() -> None:
    ids = [f"f{i:03d}" for i in range(100)]
    s = split_sources(ids, (8, 1, 1), seed=0)
    assert [list(s.values()).count(k) for k in ("train", "val", "test")] == [80, 10, 10]
    assert s == split_sources(reversed(ids), (8, 1, 1), seed=0)  # order-independent
    assert s != split_sources(ids, (8, 1, 1), seed=1)
    assert split_counts(843, (8, 1, 1)) == (675, 84, 84)
    assert sum(split_counts(7, (8, 1, 1))) == 7


def test_augmented_copies_stay_with_their_source() -> None:
    items = [(f"f{i}_{a}", f"f{i}") for i in range(50) for a in ("orig", "flip", "bright")]
    out = assign_splits(items, (8, 1, 1), seed=3)
    for i in range(50):
        assert len({out[f"f{i}_{a}"] for a in ("orig", "flip", "bright")}) == 1


def test_parse_ratios() -> None:
    assert parse_ratios("8:1:1") == (8.0, 1.0, 1.0)
    for bad in ("8:1", "a:b:c", "-1:1:1", "0:0:0"):
        with pytest.raises(ConfigError, match="split ratios"):
            parse_ratios(bad)
