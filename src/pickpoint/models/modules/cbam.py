"""CBAM, convolutional block attention (Woo et al., ECCV 2018), seed 001 §2.5.3 (Figure 8).

Channel attention first: a shared two-layer MLP (1x1 convs, reduction ``r``) on the average- and
max-pooled descriptors, summed, sigmoid. Spatial attention second: a 7x7 conv + BN on the
channel-wise mean and max maps, sigmoid. YOLO-TMPPD puts CBAM after the three neck outputs
(seed 001 §2.5: "the CBAM attention mechanism is added after layers 16, 20, and 24").

This follows Woo et al. (avg + max pooling, reduction MLP). Ultralytics ships a different
``CBAM`` (average pooling only, a full-width 1x1 conv) that is not usable from YAML rows because
it does not receive its input channels; pickpoint's registry version is.
"""

from __future__ import annotations

import torch
from torch import nn

from pickpoint.errors import ConfigError

__all__ = ["CBAM"]


class CBAM(nn.Module):
    """Channel then spatial attention; channel-preserving.

    Args:
        c1: channels. reduction: MLP reduction (Woo et al. use 16). kernel_size: spatial conv (7).

    Shapes: ``(B, C, H, W) -> (B, C, H, W)``.

    Example:
        >>> CBAM(32)(torch.zeros(1, 32, 8, 8)).shape
        torch.Size([1, 32, 8, 8])
    """

    def __init__(self, c1: int, reduction: int = 16, kernel_size: int = 7) -> None:
        super().__init__()
        if kernel_size % 2 != 1:
            raise ConfigError(f"CBAM kernel_size must be odd, got {kernel_size}")
        if reduction < 1:
            raise ConfigError(f"CBAM reduction must be >= 1, got {reduction}")
        hidden = max(c1 // reduction, 1)
        self.mlp = nn.Sequential(
            nn.Conv2d(c1, hidden, 1, bias=True), nn.ReLU(), nn.Conv2d(hidden, c1, 1, bias=True)
        )
        self.spatial = nn.Sequential(
            nn.Conv2d(2, 1, kernel_size, padding=kernel_size // 2, bias=False), nn.BatchNorm2d(1)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        avg = x.mean(dim=(2, 3), keepdim=True)
        mx = x.amax(dim=(2, 3), keepdim=True)
        x = x * (self.mlp(avg) + self.mlp(mx)).sigmoid()
        s = torch.cat((x.mean(dim=1, keepdim=True), x.amax(dim=1, keepdim=True)), dim=1)
        return x * self.spatial(s).sigmoid()
