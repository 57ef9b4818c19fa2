"""The generator's outputs are pinned byte for byte: optimisations must not change a single value.

The reference digests were computed with the generator as it was before the renderer was
optimised (docs/benchmarks.md, "Synthetic scenes"), then hard-coded here: colour, sensor depth,
instance buffer, exact depth and the labels (as sorted JSON) of a few frames of three
generators (cherry tomato at 640x480 and 320x240, large tomato at 320x240).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest

from pickpoint.data.synth import SceneGenerator, SynthParams
from pickpoint.data.synth.tomato_scene import TOMATO_PARAMS, generate_tomato_scene


def _digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    return hashlib.sha256(str((a.dtype.str, a.shape)).encode() + a.tobytes()).hexdigest()[:16]


def _labels_digest(labels) -> str:  # noqa: ANN001
    text = json.dumps(dataclasses.asdict(labels), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# (color, depth_mm, instances, depth_true_m, labels) per "<case>/<index>"
REFERENCE = {
    "bunch640/0": ("1e0fbfbe397555e9", "eac8732900fd46cc", "9d3aea0f6db0b6bb",
                   "2bec70e6e30efd7e", "01ab9b551dc29f13"),
    "bunch640/1": ("9af113894987af8b", "6b70956b5f76c5dc", "d3abf3bfbdb6e75e",
                   "f9a64181bf3e9228", "c1ea6e7727bbfd72"),
    "bunch640/2": ("4aec2e073a66285e", "adc1b8cc5ad96a2f", "0b0f830b27bf9c91",
                   "6a1b69748adf5cc2", "25d337bc90bdd305"),
    "bunch320/0": ("9af20ad2fac1ee65", "bc7c0ebb567076b8", "e65e9f1e73ef09c5",
                   "8cfc6b67b85a6477", "da2900c2d95a0244"),
    "bunch320/5": ("ab1ea2456ecd7eef", "2777d94f387837bd", "e1913f1dbd1b1ee4",
                   "358ecfe7be655f32", "53e78d0d0a13feae"),
    "tomato320/0": ("e0ee08cd0c36b0c8", "e96aec93eddc5f93", "c9135faa893b2eb3",
                    "e130509fcafb4be8", "f5cf106d1c2e1567"),
    "tomato320/2": ("82c643923582442d", "905f0dd7b9e0ba1d", "91f1d35e89222a4a",
                    "6b6cf1285477d1bb", "c83139c707615375"),
}  # fmt: skip

CASES = {
    "bunch640": (SynthParams(), 0, None),
    "bunch320": (SynthParams(width=320, height=240), 3, None),
    "tomato320": (SynthParams(width=320, height=240).replace(**TOMATO_PARAMS), 1,
                  generate_tomato_scene),
}  # fmt: skip


@pytest.mark.parametrize("key", sorted(REFERENCE))
def test_frame_outputs_are_byte_identical_to_the_reference(key: str) -> None:
    case, index = key.split("/")
    params, seed, builder = CASES[case]
    f = SceneGenerator(params, seed, builder).frame(int(index))
    got = (
        _digest(f.color),
        _digest(f.depth_mm),
        _digest(f.instances),
        _digest(f.render.depth_true_m),
        _labels_digest(f.labels),
    )
    names = ("color", "depth_mm", "instances", "depth_true_m", "labels")
    diff = [n for n, g, r in zip(names, got, REFERENCE[key], strict=True) if g != r]
    assert not diff, f"{key}: {diff} differ from the reference"
