"""pickpoint's model zoo on stock Ultralytics (issue 4).

Importing this package is cheap. The plug-in layers (:mod:`pickpoint.models.modules`) become
usable by name in ordinary Ultralytics model YAMLs as soon as Ultralytics' ``ultralytics.nn.tasks``
is loaded: immediately if it already is, otherwise the moment it is imported (a one-shot import
hook; see :mod:`pickpoint.models.registry` for the one hook into Ultralytics itself).

Example:
    >>> import pickpoint.models
    >>> from ultralytics import YOLO
    >>> model = pickpoint.models.create("starbl-yolo")  # doctest: +SKIP
    >>> model.train(data="data.yaml", epochs=1)  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from typing import Any

__all__ = [
    "MODELS",
    "PickpointYOLO",
    "cfg_path",
    "create",
    "ensure_registered",
    "model_names",
]

_TASKS = "ultralytics.nn.tasks"

#: Public name -> defining submodule (imported on first access, PEP 562).
_LAZY = {
    "MODELS": "pickpoint.models.factory",
    "create": "pickpoint.models.factory",
    "cfg_path": "pickpoint.models.factory",
    "model_names": "pickpoint.models.factory",
    "PickpointYOLO": "pickpoint.models.trainer",
}


def ensure_registered() -> None:
    """Install the Ultralytics parse hook and safe-load globals now (imports Ultralytics)."""
    name = "pickpoint.models.registry"
    module = sys.modules.get(name)
    if module is not None and not hasattr(module, "install"):
        return  # registry is being imported right now; it installs itself when its import ends
    importlib.import_module(name).install()


class _RegisterWhenUltralyticsLoads(importlib.abc.MetaPathFinder):
    """Runs :func:`ensure_registered` right after ``ultralytics.nn.tasks`` has executed."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None):
        if fullname != _TASKS:
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)  # one-shot; also keeps find_spec below from recursing
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_register(module: Any) -> None:
            exec_module(module)
            sys.modules[fullname] = module
            ensure_registered()

        spec.loader.exec_module = exec_and_register  # type: ignore[method-assign]
        return spec


if _TASKS in sys.modules:
    ensure_registered()
elif not any(isinstance(f, _RegisterWhenUltralyticsLoads) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenUltralyticsLoads())


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        ensure_registered()
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pickpoint.models' has no attribute {name!r}")
