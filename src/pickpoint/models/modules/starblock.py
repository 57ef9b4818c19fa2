"""StarBlock (StarNet) and C2f-Star, seed 000 §2.2.2 (Figure 6a).

StarNet's block (Ma et al., "Rewrite the Stars", CVPR 2024) is a 7x7 depth-wise conv + BN, two 1x1
expansions by ``mlp_ratio`` (3), a ReLU6 gate multiplied element-wise with the other expansion
("star" operation), a 1x1 projection + BN, a second 7x7 depth-wise conv and a residual connection.
Seed 000 §2.2.2 replaces the Bottleneck of YOLOv8's C2f by this block to form C2f-Star.

Parameter-count note (seed 000 Table 1): the paper's 2.715 M for ``+S`` and 2.721 M for the full
model match *n stacked C2f-Star modules of one StarBlock each* (how Ultralytics builds a non-repeat
module with n > 1), not n StarBlocks inside one C2f (which gives about 2.68 M). The YAML name
``C2fStar`` therefore stacks (paper-faithful); ``C2fStarInner`` puts the n blocks inside one C2f.
See ``pickpoint.models.registry`` for how the repeats are resolved.
"""

from __future__ import annotations

import torch
from torch import nn
from ultralytics.nn.modules.conv import Conv

from pickpoint.errors import ConfigError
from pickpoint.models.modules.depthwise import depthwise_conv2d

__all__ = ["C2fStar", "ConvBN", "StarBlock"]


class ConvBN(nn.Sequential):
    """Conv2d (with bias, as in StarNet) optionally followed by BatchNorm2d.

    A depth-wise conv (StarBlock's 7x7) runs through
    :func:`pickpoint.models.modules.depthwise.depthwise_conv2d`: the same convolution forward, a
    faster but identical backward when training on the CPU. The layers (``0``: conv, ``1``: BN)
    and the state dict are those of the plain ``nn.Sequential``, so every checkpoint loads as is.
    """

    def __init__(self, c1: int, c2: int, k: int = 1, g: int = 1, with_bn: bool = True) -> None:
        layers: list[nn.Module] = [nn.Conv2d(c1, c2, k, 1, k // 2, groups=g)]
        if with_bn:
            layers.append(nn.BatchNorm2d(c2))
        super().__init__(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        conv, *rest = self
        x = depthwise_conv2d(conv, x) if conv.groups > 1 else conv(x)
        for layer in rest:
            x = layer(x)
        return x


class StarBlock(nn.Module):
    """StarNet block, seed 000 §2.2.2: ``x + dw2(g(relu6(f1(dw(x))) * f2(dw(x))))``.

    Args:
        dim: input and output channels.
        mlp_ratio: channel expansion of the two 1x1 "FC" branches (StarNet uses 3).
        residual: add the input to the output (StarNet always does; kept switchable for C2f rows).

    Shapes: ``(B, dim, H, W) -> (B, dim, H, W)``.

    Example:
        >>> StarBlock(16)(torch.zeros(1, 16, 8, 8)).shape
        torch.Size([1, 16, 8, 8])
    """

    def __init__(self, dim: int, mlp_ratio: int = 3, residual: bool = True) -> None:
        super().__init__()
        if dim < 1 or mlp_ratio < 1:
            raise ConfigError(
                f"StarBlock needs dim >= 1 and mlp_ratio >= 1, got {dim=}, {mlp_ratio=}"
            )
        hidden = mlp_ratio * dim
        self.dwconv = ConvBN(dim, dim, 7, g=dim, with_bn=True)
        self.f1 = ConvBN(dim, hidden, 1, with_bn=False)
        self.f2 = ConvBN(dim, hidden, 1, with_bn=False)
        self.g = ConvBN(hidden, dim, 1, with_bn=True)
        self.dwconv2 = ConvBN(dim, dim, 7, g=dim, with_bn=False)
        self.act = nn.ReLU6()
        self.residual = residual

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.dwconv(x)
        y = self.act(self.f1(y)) * self.f2(y)  # the "star" (element-wise product) operation
        y = self.dwconv2(self.g(y))
        return x + y if self.residual else y


class C2fStar(nn.Module):
    """C2f with StarBlocks in place of Bottlenecks, seed 000 §2.2.2 (Figure 6a).

    Same split/concat layout as Ultralytics' C2f: ``cv1`` (1x1, c1 -> 2c), ``n`` StarBlocks on the
    second half, concat of all intermediate maps, ``cv2`` (1x1, (2+n)c -> c2) with ``c = c2 * e``.

    Args:
        c1: input channels. c2: output channels. n: StarBlocks inside this C2f.
        shortcut: residual inside each StarBlock. e: hidden-channel ratio.

    Shapes: ``(B, c1, H, W) -> (B, c2, H, W)``.
    """

    def __init__(
        self,
        c1: int,
        c2: int,
        n: int = 1,
        shortcut: bool = True,
        e: float = 0.5,
        mlp_ratio: int = 3,
    ) -> None:
        super().__init__()
        if n < 1:
            raise ConfigError(f"C2fStar needs n >= 1 StarBlocks, got {n}")
        self.c = int(c2 * e)
        self.cv1 = Conv(c1, 2 * self.c, 1, 1)
        self.cv2 = Conv((2 + n) * self.c, c2, 1)
        self.m = nn.ModuleList(StarBlock(self.c, mlp_ratio, shortcut) for _ in range(n))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = list(self.cv1(x).chunk(2, 1))
        y.extend(m(y[-1]) for m in self.m)
        return self.cv2(torch.cat(y, 1))
