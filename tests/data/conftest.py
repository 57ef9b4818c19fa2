"""Shared fixtures of the data tests: small frames keep the suite fast."""

from __future__ import annotations

import numpy as np
import pytest

from pickpoint.data.synth import SceneGenerator, SynthParams


@pytest.fixture(scope="session")
def small_params() -> SynthParams:
    return SynthParams(width=320, height=240)


@pytest.fixture(scope="session")
def small_frames(small_params: SynthParams) -> list:
    gen = SceneGenerator(small_params, seed=3)
    return [gen.frame(i) for i in range(6)]


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)
