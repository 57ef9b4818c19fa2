"""CMUNeXt block (Tang et al., ISBI 2024), seed 003 §1 and §4 (YOLO-SCM).

Per stage: a residual large-kernel depth-wise conv (k x k, GELU, BN), then an inverted point-wise
bottleneck (1x1 c -> 4c, GELU, BN, 1x1 4c -> c, GELU, BN); repeated ``n`` times. CMUNeXt follows
the block with a 3x3 conv + BN + ReLU that maps to the output width; here that conv is the
Ultralytics ``Conv`` (3x3, BN, SiLU) and only exists when ``c2 != c1``.

Deviation from the CMUNeXt paper (docs/decisions.md, "CMUNeXt residual around the bottleneck"):
the point-wise bottleneck also gets a residual connection here; in the paper only the depth-wise
conv has one. It adds no parameters.
"""

from __future__ import annotations

import torch
from torch import nn
from ultralytics.nn.modules.conv import Conv

from pickpoint.errors import ConfigError

__all__ = ["CMUNeXt", "CMUNeXtStage"]


class CMUNeXtStage(nn.Module):
    """One CMUNeXt stage: residual depth-wise k x k + residual inverted 1x1 bottleneck."""

    def __init__(self, c: int, k: int = 7, expansion: int = 4) -> None:
        super().__init__()
        self.dw = nn.Sequential(
            nn.Conv2d(c, c, k, padding=k // 2, groups=c), nn.GELU(), nn.BatchNorm2d(c)
        )
        self.pw = nn.Sequential(
            nn.Conv2d(c, c * expansion, 1),
            nn.GELU(),
            nn.BatchNorm2d(c * expansion),
            nn.Conv2d(c * expansion, c, 1),
            nn.GELU(),
            nn.BatchNorm2d(c),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.dw(x)
        return x + self.pw(x)


class CMUNeXt(nn.Module):
    """CMUNeXt block with ``n`` stages and an optional 3x3 output conv.

    Args:
        c1: input channels. c2: output channels. n: stages. k: depth-wise kernel (large; 7).

    Shapes: ``(B, c1, H, W) -> (B, c2, H, W)``.

    Example:
        >>> CMUNeXt(16, 32, 1)(torch.zeros(1, 16, 8, 8)).shape
        torch.Size([1, 32, 8, 8])
    """

    def __init__(self, c1: int, c2: int, n: int = 1, k: int = 7, expansion: int = 4) -> None:
        super().__init__()
        if n < 1 or k % 2 != 1:
            raise ConfigError(f"CMUNeXt needs n >= 1 and an odd kernel, got {n=}, {k=}")
        self.m = nn.Sequential(*(CMUNeXtStage(c1, k, expansion) for _ in range(n)))
        self.up = Conv(c1, c2, 3) if c2 != c1 else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.up(self.m(x))
