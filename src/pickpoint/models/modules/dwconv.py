"""Depth-wise convolution blocks, seed 001 §2.5.1 (Figure 6).

YOLO-TMPPD's packaged config uses Ultralytics' built-in ``DWConv`` (a ``Conv`` with
``groups = gcd(c1, c2)``, i.e. channel-by-channel filtering) for the backbone's down-sampling convs:
that reproduces the paper's YOLO-DWConv row (Table 3: 11.42 M -> 9.87 M, 29.6 -> 25.9 GFLOPs).
``DWSConv`` here is the depth-wise *separable* variant (depth-wise k x k + BN + SiLU, then a 1x1
point-wise Conv) for configs that want cross-channel mixing in the same layer.
"""

from __future__ import annotations

import torch
from torch import nn
from ultralytics.nn.modules.conv import Conv

__all__ = ["DWSConv"]


class DWSConv(nn.Module):
    """Depth-wise separable conv: ``Conv(c1, c1, k, s, g=c1)`` then ``Conv(c1, c2, 1)``.

    Shapes: ``(B, c1, H, W) -> (B, c2, H/s, W/s)``.

    Example:
        >>> DWSConv(8, 16, 3, 2)(torch.zeros(1, 8, 8, 8)).shape
        torch.Size([1, 16, 4, 4])
    """

    def __init__(self, c1: int, c2: int, k: int = 3, s: int = 1) -> None:
        super().__init__()
        self.dw = Conv(c1, c1, k, s, g=c1)
        self.pw = Conv(c1, c2, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.pw(self.dw(x))
