"""Shared by the room-import tests (DESIGN.md, "Rooms"): which pickpoint modules a file imports."""

from __future__ import annotations

import ast
from pathlib import Path


def pickpoint_imports(path: Path) -> set[str]:
    """Every ``pickpoint...`` module named by an ``import`` or ``from ... import`` in ``path``."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return {n for n in names if n.split(".")[0] == "pickpoint"}
