"""Per-seed post-processing plug-ins of :class:`pickpoint.pipeline.HarvestPerception`.

One module per seed; each registers itself. Today: ``starbl`` (seed 000), ``tmppd`` (seed 001)
and ``ctd`` (seed 002). See
:mod:`pickpoint.pipeline.methods.base` for the interface and for methods defined outside
pickpoint.
"""

from pickpoint.pipeline.methods import ctd, scm, starbl, tmppd  # noqa: F401  (register themselves)
from pickpoint.pipeline.methods.base import (
    METHODS,
    FrameInputs,
    Method,
    MethodOutput,
    get_method,
    method_for_model,
    method_names,
    options_from_mapping,
    register_method,
)

__all__ = [
    "FrameInputs",
    "METHODS",
    "Method",
    "MethodOutput",
    "get_method",
    "method_for_model",
    "method_names",
    "options_from_mapping",
    "register_method",
]
