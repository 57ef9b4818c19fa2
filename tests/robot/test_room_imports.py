"""The robot room's calibration and obstacles import only rgbd, errors and files
(DESIGN.md, Rooms: "calibration and obstacles know no models")."""

from __future__ import annotations

import ast
from pathlib import Path

import pickpoint.robot

ALLOWED = {"pickpoint.rgbd", "pickpoint.errors", "pickpoint.files", "pickpoint.robot"}


def _pickpoint_imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return {n for n in names if n.split(".")[0] == "pickpoint"}


def test_calibration_and_obstacles_import_no_models_pipeline_or_data():
    root = Path(pickpoint.robot.__file__).parent
    files = sorted((root / "calibration").glob("*.py")) + sorted((root / "obstacles").glob("*.py"))
    assert len(files) > 15
    for path in files:
        for name in _pickpoint_imports(path):
            room = ".".join(name.split(".")[:2])
            assert room in ALLOWED, f"{path.name} imports {name}"
