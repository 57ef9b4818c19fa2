"""pickpoint's plug-in layers for Ultralytics model YAMLs (each module cites its seed section)."""

from pickpoint.models.modules.carafe import CARAFE
from pickpoint.models.modules.cbam import CBAM
from pickpoint.models.modules.cmunext import CMUNeXt, CMUNeXtStage
from pickpoint.models.modules.coordatt import CoordAtt
from pickpoint.models.modules.dwconv import DWSConv
from pickpoint.models.modules.simam import SimAM
from pickpoint.models.modules.starblock import C2fStar, ConvBN, StarBlock

__all__ = [
    "CARAFE",
    "CBAM",
    "C2fStar",
    "CMUNeXt",
    "CMUNeXtStage",
    "ConvBN",
    "CoordAtt",
    "DWSConv",
    "SimAM",
    "StarBlock",
]
