"""Coordinate attention (Hou et al., CVPR 2021), seed 000 §2.2.3 (Figure 6b).

Average pooling along W (giving an H x 1 map) and along H (1 x W), concatenation, a shared 1x1 conv
+ BN + h-swish with ``mip = max(8, c // reduction)`` channels (reduction 32), then two 1x1 convs and
sigmoid gates for the H and W directions that re-weight the input. Placed before SPPF in StarBL-YOLO
("we add coordinate attention to the last convolution layer of the YOLOv8-Pose backbone before the
SPPF module", seed 000 §2.2.3). Pooling is a ``mean`` so that it exports to ONNX at any size.
"""

from __future__ import annotations

import torch
from torch import nn

from pickpoint.errors import ConfigError

__all__ = ["CoordAtt"]


class CoordAtt(nn.Module):
    """Coordinate attention; channel-preserving.

    Args:
        c1: input channels. c2: output channels (must equal c1; ``None`` means c1).
        reduction: channel reduction of the shared 1x1 conv; ``mip = max(8, c1 // reduction)``.

    Shapes: ``(B, C, H, W) -> (B, C, H, W)``.

    Example:
        >>> CoordAtt(64)(torch.zeros(2, 64, 8, 6)).shape
        torch.Size([2, 64, 8, 6])
    """

    def __init__(self, c1: int, c2: int | None = None, reduction: int = 32) -> None:
        super().__init__()
        c2 = c1 if c2 is None else c2
        if c2 != c1:
            raise ConfigError(f"CoordAtt preserves channels: got c1={c1}, c2={c2}")
        if reduction < 1:
            raise ConfigError(f"CoordAtt reduction must be >= 1, got {reduction}")
        mip = max(8, c1 // reduction)
        self.conv1 = nn.Conv2d(c1, mip, 1)
        self.bn1 = nn.BatchNorm2d(mip)
        self.act = nn.Hardswish()
        self.conv_h = nn.Conv2d(mip, c1, 1)
        self.conv_w = nn.Conv2d(mip, c1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        x_h = x.mean(dim=3, keepdim=True)  # (B, C, H, 1): pooled along W
        x_w = x.mean(dim=2, keepdim=True).transpose(2, 3)  # (B, C, W, 1): pooled along H
        y = self.act(self.bn1(self.conv1(torch.cat((x_h, x_w), dim=2))))
        y_h, y_w = torch.split(y, [h, w], dim=2)
        a_h = self.conv_h(y_h).sigmoid()  # (B, C, H, 1)
        a_w = self.conv_w(y_w.transpose(2, 3)).sigmoid()  # (B, C, 1, W)
        return x * a_h * a_w
