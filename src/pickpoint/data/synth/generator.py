"""One call from ``(params, seed, index)`` to a rendered, labelled frame."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pickpoint.data.synth.labels import FrameLabels, make_labels
from pickpoint.data.synth.render import RenderOutput, render
from pickpoint.data.synth.scene import Scene, SynthParams, generate_scene
from pickpoint.errors import ConfigError


@dataclass
class SynthFrame:
    """A rendered frame with its scene and exact labels.

    ``color`` (H, W, 3) uint8 RGB, ``depth_mm`` (H, W) uint16 (0 = no reading), ``instances``
    (H, W) int32 index into ``scene.instances``.
    """

    frame_id: str
    scene: Scene
    render: RenderOutput
    labels: FrameLabels
    intrinsics: Any

    @property
    def color(self) -> np.ndarray:
        return self.render.color

    @property
    def depth_mm(self) -> np.ndarray:
        return self.render.depth_mm

    @property
    def instances(self) -> np.ndarray:
        return self.render.instances

    def rgbd_frame(self) -> Any:
        """The frame as a :class:`pickpoint.rgbd.RGBDFrame` with an identity rig."""
        from pickpoint.rgbd import CameraRig, RGBDFrame

        rig = CameraRig.from_intrinsics(self.intrinsics)
        return RGBDFrame(self.color, self.depth_mm, rig=rig, frame_id=self.frame_id)


class SceneGenerator:
    """Deterministic frame source: frame ``i`` depends only on ``(params, seed, i)``.

    Each frame draws from ``numpy.random.default_rng([seed, i])``, so frames can be produced in
    any order or in parallel and the files are byte-identical for the same seed and parameters.
    """

    def __init__(
        self,
        params: SynthParams | None = None,
        seed: int = 0,
        scene_builder: Callable[[SynthParams, np.random.Generator], Scene] | None = None,
    ) -> None:
        self.params = params or SynthParams()
        #: draws a scene from (params, rng): the cherry-tomato greenhouse by default,
        #: :func:`~pickpoint.data.synth.tomato_scene.generate_tomato_scene` for seed 001
        self.scene_builder = scene_builder or generate_scene
        if not isinstance(seed, int | np.integer) or seed < 0:
            raise ConfigError(f"SceneGenerator: seed must be an int >= 0, got {seed!r}")
        self.seed = int(seed)
        self.intrinsics = self.params.intrinsics()

    def frame_id(self, index: int) -> str:
        return f"synth_s{self.seed}_{index:06d}"

    def frame(self, index: int) -> SynthFrame:
        if index < 0:
            raise ConfigError(f"SceneGenerator.frame: index must be >= 0, got {index}")
        rng = np.random.default_rng([self.seed, int(index)])
        scene = self.scene_builder(self.params, rng)
        return self.render_scene(scene, rng, self.frame_id(index))

    def render_scene(
        self, scene: Scene, rng: np.random.Generator, frame_id: str = ""
    ) -> SynthFrame:
        """Render and label a (possibly hand-built) scene."""
        out = render(scene, self.params, rng)
        labels = make_labels(scene, out, self.params)
        return SynthFrame(frame_id, scene, out, labels, self.intrinsics)
