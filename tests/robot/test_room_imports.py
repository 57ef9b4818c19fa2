"""The robot room's calibration, obstacles and harvest planner/log import only rgbd, errors and
files (DESIGN.md, Rooms: "calibration and obstacles know no models"; the simulation's closed
loop is the one part allowed to import the scene generator and, for perception in the loop, the
pipeline)."""

from __future__ import annotations

from pathlib import Path

import pickpoint.robot
from tests._imports import pickpoint_imports

#: rgbd and the package-root helpers (DESIGN.md: shared helpers live at the package root)
ALLOWED = {
    "pickpoint.rgbd",
    "pickpoint.errors",
    "pickpoint.files",
    "pickpoint.config_files",
    "pickpoint.progress",
    "pickpoint.robot",
}
#: The closed loop in simulation: the scene generator (the world and the frame of an
#: acquisition) and, in perceive.py only, the pipeline (perception in the loop).
CLOSED_LOOP = {
    "harvest_sim.py": {"pickpoint.data"},
    "acquisition.py": {"pickpoint.data"},
    "scene_world.py": {"pickpoint.data"},
    "perceive.py": {"pickpoint.pipeline"},
    "strip.py": {"pickpoint.data"},
}


def test_calibration_obstacles_and_harvest_import_no_models_pipeline_or_data():
    root = Path(pickpoint.robot.__file__).parent
    files = [p for room in ("calibration", "obstacles", "harvest", "sim")
             for p in sorted((root / room).glob("*.py"))]  # fmt: skip
    assert len(files) > 25
    for path in files:
        for name in pickpoint_imports(path):
            room = ".".join(name.split(".")[:2])
            allowed = ALLOWED | CLOSED_LOOP.get(path.name, set())
            assert room in allowed, f"{path.name} imports {name}"
