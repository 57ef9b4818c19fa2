"""SimAM, simple parameter-free attention (Yang et al., ICML 2021), seed 003 §1 (YOLO-SCM).

Each neuron's inverse minimal energy ``e* = (x - mu)^2 / (4 (var + lambda)) + 0.5`` (over the
spatial positions of its channel) is passed through a sigmoid and multiplies the input. No
parameters; ``lambda = 1e-4`` as in the SimAM paper.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["SimAM"]


class SimAM(nn.Module):
    """Parameter-free energy attention; channel-preserving.

    Shapes: ``(B, C, H, W) -> (B, C, H, W)``.

    Example:
        >>> SimAM()(torch.ones(1, 4, 3, 3)).shape
        torch.Size([1, 4, 3, 3])
    """

    def __init__(self, c1: int | None = None, e_lambda: float = 1e-4) -> None:
        super().__init__()
        self.e_lambda = float(e_lambda)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # n = H * W - 1 as a tensor, so traced / dynamic ONNX graphs keep it shape-dependent
        n = (torch.ones_like(x[:1, :1]).sum() - 1).clamp_min(1)
        d = (x - x.mean(dim=(2, 3), keepdim=True)).pow(2)
        v = d.sum(dim=(2, 3), keepdim=True) / n
        e_inv = d / (4 * (v + self.e_lambda)) + 0.5
        return x * e_inv.sigmoid()
