"""pickpoint's model zoo on stock Ultralytics.

Importing this package is cheap (no torch) and activates pickpoint's one hook into Ultralytics
(:mod:`pickpoint.models.registry`): at once if Ultralytics is already loaded, otherwise the moment
it is. From then on the plug-in layers of :mod:`pickpoint.models.modules` (``C2fStar``,
``CoordAtt``, ``CBAM``, ``CARAFE``, ``SimAM``, ``CMUNeXt``, ...) can be named in ordinary
Ultralytics model YAMLs, and checkpoints that contain them load under Ultralytics' restricted
(``weights_only``) loading. The factory and trainer load on first use of :func:`create` /
:class:`PickpointYOLO`.

Example:
    >>> import pickpoint.models
    >>> model = pickpoint.models.create("starbl-yolo")  # doctest: +SKIP
    >>> model.train(data="data.yaml", epochs=1)  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import Any

from pickpoint.models import registry as _registry

_registry.activate()

__all__ = ["MODELS", "PickpointYOLO", "cfg_path", "create", "ensure_registered", "model_names"]

#: Public name -> defining submodule (imported on first access, PEP 562).
_LAZY = {
    "MODELS": "pickpoint.models.factory",
    "create": "pickpoint.models.factory",
    "cfg_path": "pickpoint.models.factory",
    "model_names": "pickpoint.models.factory",
    "PickpointYOLO": "pickpoint.models.trainer",
}


def ensure_registered() -> None:
    """Install the hook and safe globals now (imports Ultralytics); idempotent."""
    _registry.install()


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        ensure_registered()
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pickpoint.models' has no attribute {name!r}")
