"""Procedural RGB-D greenhouse scenes with exact labels (seed 000 §2.1).

>>> from pickpoint.data.synth import SynthParams, SceneGenerator
>>> gen = SceneGenerator(SynthParams(width=160, height=120), seed=0)
>>> frame = gen.frame(0)
>>> frame.color.shape, frame.depth_mm.dtype.name
((120, 160, 3), 'uint16')
"""

from __future__ import annotations

from pickpoint.data.synth.generator import SceneGenerator, SynthFrame
from pickpoint.data.synth.labels import (
    CLASS_NAMES,
    NON_PICKABLE,
    PICKABLE,
    BunchLabel,
    FrameLabels,
    FruitLabel,
    make_labels,
    rle_decode,
    rle_encode,
)
from pickpoint.data.synth.render import RenderOutput, render
from pickpoint.data.synth.scene import Scene, SynthParams, generate_scene

__all__ = [
    "CLASS_NAMES",
    "NON_PICKABLE",
    "PICKABLE",
    "BunchLabel",
    "FrameLabels",
    "FruitLabel",
    "RenderOutput",
    "Scene",
    "SceneGenerator",
    "SynthFrame",
    "SynthParams",
    "generate_scene",
    "make_labels",
    "render",
    "rle_decode",
    "rle_encode",
]
