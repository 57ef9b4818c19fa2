"""An image strip of one picking cycle: what the camera saw, then the gripper at each step.

``pickpoint harvest-sim --strip`` writes ``strip.png`` (docs/robot.md, "The closed loop
(harvest-sim)"): the first panel is the frame the camera saw (pickpoint's renderer) with the
chosen target ringed; then one MuJoCo picture (``mujoco.Renderer``, offscreen: OSMesa on a
headless machine, ``MUJOCO_GL=osmesa``, installed by ``make test``) after every planner step -
pre-grasp, open, approach, grip, twist and pull, check, retreat - labelled with the step, the
attempt and the simulated time. The MuJoCo camera looks at the target from above and to the side
of the approach line, so the twist and the pull are visible.

The pictures are made in a child process (:func:`render_strip`) that replays the
acquisition: MuJoCo picks its OpenGL backend when it is first imported, and OSMesa's LLVM must
not share a process with a Triton (Torch's compiler) loaded after it - that combination
segfaults (mujoco 4.0.1, Mesa 22.3, torch 2.14.1). The child sets ``MUJOCO_GL=osmesa`` unless
the caller chose another backend (``egl`` on a GPU machine) and loads Torch and Triton first.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

__all__ = ["StripRecorder", "render_strip"]

#: Panel size (width, height) in pixels.
PANEL = (320, 240)


def _label(img: np.ndarray, lines: list[str]) -> np.ndarray:
    out = img.copy()
    for k, text in enumerate(lines):
        y = 22 + 22 * k
        cv2.putText(out, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(out, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1,
                    cv2.LINE_AA)  # fmt: skip
    return out


def _load_llvm_users_first() -> None:
    """Import Torch and Triton before OSMesa renders: Mesa's software rasteriser and Triton each
    bring an LLVM, and Triton loaded *after* an OSMesa context segfaults the process (seen with
    mujoco 4.0.1, Mesa 22.3, torch 2.14.1); loaded before, both work."""
    try:
        import torch  # noqa: F401
        import triton  # noqa: F401
    except ImportError:  # no Torch or no Triton: nothing can clash
        pass


class StripRecorder:
    """Collects the panels of one cycle; :meth:`write` lays them out (RGB uint8 panels).

    Args:
        camera_rgb: (H, W, 3) uint8 RGB frame the camera saw, or None.
        target_uv: (u, v) pixel of the chosen target in that frame, or None.
        distance_m, azimuth_deg, elevation_deg: the MuJoCo view about the target.
    """

    def __init__(self, camera_rgb=None, target_uv=None, distance_m: float = 0.32,
                 azimuth_deg: float = 135.0, elevation_deg: float = -30.0) -> None:  # fmt: skip
        self.panels: list[np.ndarray] = []
        self.view = (distance_m, azimuth_deg, elevation_deg)
        self._renderer = None
        if camera_rgb is not None:
            img = np.ascontiguousarray(camera_rgb)
            scale = PANEL[0] / img.shape[1]
            img = cv2.resize(img, PANEL, interpolation=cv2.INTER_AREA)
            if target_uv is not None:
                u, v = (int(round(c * scale)) for c in target_uv)
                cv2.circle(img, (u, v), 12, (255, 255, 0), 2, cv2.LINE_AA)
            self.panels.append(_label(img, ["camera view", "target ringed"]))

    def attach(self, world, planner, target) -> None:
        """Render after every planner step of ``planner`` on ``world`` (a HarvestWorld)."""
        _load_llvm_users_first()
        import mujoco

        self.world, self.target = world, target
        self._renderer = mujoco.Renderer(world.model, PANEL[1], PANEL[0])
        self._camera = mujoco.MjvCamera()
        self._camera.lookat[:] = target.point_base_m
        self._camera.distance, self._camera.azimuth, self._camera.elevation = self.view
        self._snap(["start (viewing pose)"])
        planner.on_transition = self._on_transition

    def _snap(self, lines: list[str]) -> None:
        self._renderer.update_scene(self.world.data, self._camera)
        img = self._renderer.render().copy()
        self.panels.append(_label(img, [*lines, f"t = {self.world.time_s:.2f} s (sim)"]))

    def _on_transition(self, target_id: int, attempt: int, frm, to) -> None:
        self._snap([f"after {frm.value} (attempt {attempt})"])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def write(self, path: str | Path, columns: int = 4) -> Path:
        """Lay the panels out in rows of ``columns`` and write an RGB PNG; returns the path."""
        self.close()
        if not self.panels:
            raise ValueError("no panels recorded")
        rows = math.ceil(len(self.panels) / columns)
        blank = np.full((PANEL[1], PANEL[0], 3), 255, np.uint8)
        cells = self.panels + [blank] * (rows * columns - len(self.panels))
        grid = np.vstack([np.hstack(cells[r * columns : (r + 1) * columns]) for r in range(rows)])
        path = Path(path)
        if not cv2.imwrite(str(path), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR)):
            raise OSError(f"{path}: could not write the strip")
        return path


#: The child's program: Torch and Triton load before anything imports MuJoCo (module docstring).
_CHILD = """import json, sys
try:
    import torch, triton
except ImportError:
    pass
from pickpoint.robot.sim.strip import _replay
_replay(json.loads(sys.argv[1]))
"""


def render_strip(path: str | Path, spec: dict) -> Path:
    """Write the strip of one acquisition to ``path`` from a child process (module docstring).

    ``spec``: ``seed, frame_index, world_seed, method, approach, weights`` (str or None) and
    ``causes`` (the attempts' causes in the run: the replay must repeat them). Raises
    RuntimeError with the child's last lines when it fails.
    """
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "osmesa")
    job = json.dumps({**spec, "path": str(path)})
    proc = subprocess.run([sys.executable, "-c", _CHILD, job], env=env, capture_output=True,
                          text=True, timeout=600)  # fmt: skip
    if proc.returncode != 0:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-5:])
        raise RuntimeError(f"harvest-sim: the strip of {path} failed:\n{tail}")
    return Path(path)


def _replay(spec: dict) -> None:
    """The child's work: rebuild the acquisition, check it repeats, write the strip."""
    _load_llvm_users_first()
    from pickpoint.data.synth import SceneGenerator, SynthParams
    from pickpoint.rgbd.geometry import project
    from pickpoint.robot.harvest.picking import PickConfig
    from pickpoint.robot.sim.acquisition import T_BASE_CAMERA, run_acquisition

    params = SynthParams()
    frame = SceneGenerator(params, spec["seed"]).frame(spec["frame_index"])
    perceive = None
    if spec["method"] != "oracle":
        from pickpoint.robot.sim.perceive import LoopPerception

        perceive = LoopPerception(spec["method"], T_BASE_CAMERA, spec.get("weights"))
    rec = StripRecorder(frame.color)
    res = run_acquisition(frame, params, spec["world_seed"], PickConfig(), spec["method"],
                          spec["approach"], perceive, recorder=rec)  # fmt: skip
    rec.close()
    causes = [x.cause for x in res["records"]]
    if causes != spec["causes"]:
        raise SystemExit(f"replay differs from the run: {causes} != {spec['causes']}")
    chosen = res["candidates"][res["chosen"]]
    p_cam = np.linalg.inv(T_BASE_CAMERA) @ np.r_[chosen.point_base_m, 1.0]
    u, v = project(p_cam[None, :3], frame.intrinsics)[0]
    scale = PANEL[0] / frame.color.shape[1]
    cv2.circle(rec.panels[0], (int(round(u * scale)), int(round(v * scale))), 12, (255, 255, 0),
               2, cv2.LINE_AA)  # fmt: skip
    rec.write(spec["path"])
