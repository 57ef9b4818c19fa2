"""End-to-end harvest perception: RGB-D frame -> picking targets in robot coordinates."""

from pickpoint.pipeline.commands import DetectInterrupted
from pickpoint.pipeline.config import PerceptionConfig
from pickpoint.pipeline.ordering import STRATEGIES, order_targets
from pickpoint.pipeline.overlay import draw_result
from pickpoint.pipeline.perception import (
    DepthRequiredError,
    HarvestPerception,
    NoRigWarning,
    model_channels,
)
from pickpoint.pipeline.result import SCHEMA, HarvestResult
from pickpoint.pipeline.weights import default_weights

__all__ = [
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
