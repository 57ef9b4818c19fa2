"""Seed 003 lychee scenes: geometry of clusters, forks and fruits; light draws; determinism."""

from __future__ import annotations

import numpy as np
import pytest

from pickpoint.data.synth import SynthParams
from pickpoint.data.synth.lychee_scene import (
    _LIGHT_RANGES,
    FORK_CLEARANCE_M,
    FORK_CLEARANCE_PX,
    LIGHT_SHARES,
    LYCHEE_PARAMS,
    WOODY_KINDS,
    LycheeScene,
    _draw_light,
    generate_lychee_scene,
)
from pickpoint.data.synth.scene import FRUIT, PEDICEL, PEDUNCLE, RACHIS, STEM


def _params(w: int = 640, h: int = 480) -> SynthParams:
    return SynthParams(width=w, height=h).replace(**LYCHEE_PARAMS)


@pytest.fixture(scope="module")
def scenes() -> list[LycheeScene]:
    p = _params()
    return [generate_lychee_scene(p, np.random.default_rng([5, i])) for i in range(40)]


def test_lychee_params_are_valid_synth_params() -> None:
    p = _params()
    assert p.fruits_per_truss == (3, 15) and p.fruit_radius_m == (0.014, 0.020)
    assert p.trusses_per_stem == (2, 5) and p.peduncle_length_m == (0.05, 0.15)


def test_same_rng_same_scene() -> None:
    p = _params()
    a = generate_lychee_scene(p, np.random.default_rng([0, 3]))
    b = generate_lychee_scene(p, np.random.default_rng([0, 3]))
    c = generate_lychee_scene(p, np.random.default_rng([0, 4]))
    ca = np.array([s.center for s in a.spheres])
    assert np.array_equal(ca, np.array([s.center for s in b.spheres]))
    assert a.light == b.light and a.look_seed == b.look_seed
    assert len(c.spheres) != len(a.spheres) or not np.array_equal(
        ca, np.array([s.center for s in c.spheres])
    )


def test_cluster_counts_and_fruit_records(scenes: list[LycheeScene]) -> None:
    for s in scenes:
        near = [c for c in s.clusters if not c.background]
        assert 2 <= len(near) <= 5
        assert [f.index for f in s.fruits] == list(range(len(s.fruits)))
        kinds = s.lookup_tables()["kind"]
        assert sorted(f.inst for f in s.fruits) == np.flatnonzero(kinds == FRUIT).tolist()
        for c in s.clusters:
            assert 3 <= len(c.fruits) <= 15
            assert all(f.cluster == c.index for f in c.fruits)
            assert [kinds[i] for i in c.woody_ids] == [PEDUNCLE, RACHIS, PEDICEL]
            assert 2 <= len(c.sub_branches) <= 4
            # the sub-branches start at the fork; the bearing branch ends there
            assert np.allclose(c.bearing[-1], c.fork)
            assert all(np.allclose(b[0], c.fork) for b in c.sub_branches)
            assert all(0.014 <= f.radius <= 0.020 for f in c.fruits)
        # the bunch records mirror the clusters (picking point = fork)
        assert [b.index for b in s.bunches] == [c.index for c in s.clusters]
        for b, c in zip(s.bunches, s.clusters, strict=True):
            assert np.array_equal(b.pick_point, c.fork)
            assert [f.inst for f in b.fruits] == [f.inst for f in c.fruits]
    assert set(WOODY_KINDS) == {STEM, PEDUNCLE, RACHIS, PEDICEL}


def test_fork_above_every_fruit_and_below_main_branch(scenes: list[LycheeScene]) -> None:
    gaps = []
    for s in scenes:
        for c in s.clusters:
            # fruit-bearing branch: 5-15 cm drop from the main branch down to the fork
            drop = c.fork[1] - c.bearing[0, 1]
            assert 0.05 - 1e-9 <= drop <= 0.15 + 1e-9
            v_fork = s.project(c.fork[None])[0, 1]
            for f in c.fruits:
                top = f.center[1] - f.radius
                assert top - c.fork[1] >= FORK_CLEARANCE_M - 1e-9
                gaps.append(top - c.fork[1])
                # image: the top of the fruit's silhouette below the fork's pixel
                d = np.hypot(f.center[1], f.center[2])
                ang = np.arctan2(f.center[1], f.center[2]) - np.arcsin(f.radius / d)
                v_top = s.fy * np.tan(ang) + s.cy
                assert v_top - v_fork >= FORK_CLEARANCE_PX - 0.5
    # typically 1-6 cm between the fork and the cluster's top fruit
    assert 0.01 <= np.median(gaps) <= 0.08


def test_fruit_size_fits_the_detector(scenes: list[LycheeScene]) -> None:
    """At 640x480 a near fruit is roughly 18-50 px across (>= 9 px at a 320 px input)."""
    px = [2 * f.radius * s.fx / f.center[2] for s in scenes for c in s.clusters
          if not c.background for f in c.fruits]  # fmt: skip
    assert 15 <= min(px) and max(px) <= 60
    assert 20 <= np.median(px) <= 45


def test_near_clusters_are_spread_across_the_view(scenes: list[LycheeScene]) -> None:
    spacing = []
    for s in scenes:
        xs = sorted(c.fork[0] for c in s.clusters if not c.background)
        spacing += np.diff(xs).tolist()
        half_w = s.row_depths_m[0] * s.width / 2 / s.fx
        assert all(abs(x) < 1.05 * half_w for x in xs)
    spacing = np.array(spacing)
    assert np.mean((spacing > 0.1) & (spacing < 0.4)) > 0.6  # mostly separable
    assert (spacing < 0.12).any()  # and sometimes close


def test_light_shares_and_ranges() -> None:
    p = _params(160, 120)
    rng = np.random.default_rng(7)
    counts = dict.fromkeys(LIGHT_SHARES, 0)
    for _ in range(600):
        s = LycheeScene.empty(p)
        _draw_light(s, p, rng)
        counts[s.light] += 1
        if s.light in _LIGHT_RANGES:
            (a0, a1), (s0, s1), (e0, e1), _ = _LIGHT_RANGES[s.light]
            assert a0 <= s.lighting.ambient <= a1 and s0 <= s.lighting.sun <= s1
            assert e0 <= s.lighting.exposure <= e1
        assert (s.shadow_strength > 0) == (s.light == "shadow")
    for name, share in LIGHT_SHARES.items():
        assert abs(counts[name] / 600 - share) < 0.06, (name, counts)
