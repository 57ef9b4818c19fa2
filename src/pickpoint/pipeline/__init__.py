"""End-to-end harvest perception: RGB-D frame -> picking targets in robot coordinates."""

from pickpoint.pipeline.commands import DetectInterrupted
from pickpoint.pipeline.config import PerceptionConfig
from pickpoint.pipeline.methods import Method, MethodOutput, method_names, register_method
from pickpoint.pipeline.ordering import STRATEGIES, order_targets
from pickpoint.pipeline.overlay import draw_result
from pickpoint.pipeline.perception import (
    DepthRequiredError,
    HarvestPerception,
    NoRigWarning,
    model_channels,
)
from pickpoint.pipeline.result import ATTRIBUTE_UNITS, SCHEMA, HarvestResult, json_schema
from pickpoint.pipeline.weights import default_weights

__all__ = [
    "ATTRIBUTE_UNITS",
    "Method",
    "MethodOutput",
    "json_schema",
    "method_names",
    "register_method",
    "DepthRequiredError",
    "DetectInterrupted",
    "HarvestPerception",
    "HarvestResult",
    "NoRigWarning",
    "PerceptionConfig",
    "SCHEMA",
    "STRATEGIES",
    "default_weights",
    "draw_result",
    "model_channels",
    "order_targets",
]
