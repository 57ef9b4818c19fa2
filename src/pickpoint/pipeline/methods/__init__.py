"""Per-seed post-processing plug-ins of :class:`pickpoint.pipeline.HarvestPerception`.

One module per seed; each registers itself. Today: ``starbl`` (seed 000). See
:mod:`pickpoint.pipeline.methods.base` for the interface and for methods defined outside
pickpoint.
"""

from pickpoint.pipeline.methods import starbl  # noqa: F401  (registers "starbl")
from pickpoint.pipeline.methods.base import (
    METHODS,
    Method,
    MethodOutput,
    get_method,
    method_for_model,
    method_names,
    register_method,
)

__all__ = [
    "METHODS",
    "Method",
    "MethodOutput",
    "get_method",
    "method_for_model",
    "method_names",
    "register_method",
]
