"""Perception in the simulated loop: the shipped detector on the frame the camera sees.

The frame of an acquisition is rendered by pickpoint's own scene renderer
(:mod:`pickpoint.data.synth`) from the scene that :mod:`~pickpoint.robot.sim.scene_world` turns
into physics, seen from :data:`~pickpoint.robot.sim.acquisition.T_BASE_CAMERA`. We render with
pickpoint's renderer rather than MuJoCo's because the shipped models were trained on exactly
that domain (docs/robot.md, "Perception in the loop"): the loop then measures the detector the
user ships, not a domain gap.

:class:`LoopPerception` runs :class:`~pickpoint.pipeline.HarvestPerception` with the method's
shipped weights (or given ones) on the frame and turns its result into planner targets
(:class:`~pickpoint.robot.harvest.interfaces.PickTarget`), following the mapping documented on
``PickTarget``: ``ctd`` (seed 002) gives single fruits - the 3D centre, ``diameter_m`` and the
method's ``x_fully_exposed`` flag (§2.4: "the closest and fully exposed one").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pickpoint.errors import ConfigError

__all__ = ["LOOP_METHODS", "LoopPerception"]

#: Detector methods that run in the loop (single fruits, seed 002).
LOOP_METHODS = ("ctd",)


class LoopPerception:
    """Targets from a detector on a :class:`~pickpoint.data.synth.SynthFrame`.

    Args:
        method: one of :data:`LOOP_METHODS`.
        T_base_camera: (4, 4) base <- camera of the viewing pose.
        weights: checkpoint path; None: the method's shipped model.

    Attributes:
        last_result: the :class:`~pickpoint.pipeline.HarvestResult` of the last call.
        seconds: summed wall time of the detector calls, seconds.
    """

    def __init__(self, method: str, T_base_camera: np.ndarray, weights: str | Path | None = None):
        if method not in LOOP_METHODS:
            raise ConfigError(
                f"harvest-sim: method {method!r} has no perception in the loop; available: "
                f"oracle, {', '.join(LOOP_METHODS)}"
            )
        from pickpoint.pipeline import HarvestPerception, default_weights

        self.method = method
        self.T_base_camera = np.asarray(T_base_camera, dtype=np.float64)
        self.weights = Path(weights) if weights is not None else default_weights(method)
        self.perception = HarvestPerception(self.weights)
        self.last_result = None
        self.seconds = 0.0

    def __call__(self, frame) -> list:
        """The frame's targets as PickTargets (``target_id`` = index in the result); targets
        without a finite 3D centre (no depth there) are left out."""
        import time

        from pickpoint.robot.harvest.interfaces import PickTarget

        t0 = time.perf_counter()
        r = self.perception(frame.rgbd_frame(), frame_id=frame.frame_id)
        self.seconds += time.perf_counter() - t0
        self.last_result = r
        T = self.T_base_camera
        xyz = np.asarray(r.xyz_camera, dtype=np.float64)
        diam = np.asarray(r.attributes.get("diameter_m", np.full(len(r), np.nan)), dtype=float)
        exposed = np.asarray(r.attributes.get("x_fully_exposed", r.pickable), dtype=float)
        out = []
        for i in range(len(r)):
            if not np.all(np.isfinite(xyz[i])):
                continue
            d = float(diam[i])
            out.append(PickTarget.from_camera(
                i, "fruit", T[:3, :3] @ xyz[i] + T[:3, 3], T,
                diameter_m=d if np.isfinite(d) and 0.0 < d < 1.0 else float("nan"),
                exposed=bool(exposed[i] > 0.5) and bool(r.pickable[i]),
                score=float(np.clip(r.confidence[i], 0.0, 1.0)),
            ))  # fmt: skip
        return out
