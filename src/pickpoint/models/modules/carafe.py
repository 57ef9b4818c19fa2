"""CARAFE, content-aware reassembly of features (Wang et al., ICCV 2019), seed 001 §2.5.2 (Fig. 7).

Kernel prediction: a 1x1 channel compressor (c -> c_mid), a k_enc x k_enc content encoder producing
``scale^2 * k_up^2`` channels, pixel shuffle to the output resolution and a softmax over the
``k_up^2`` kernel weights (they sum to 1). Reassembly: each output pixel is the weighted sum of the
``k_up x k_up`` neighbourhood of its source pixel, with the same kernel for all channels.
YOLO-TMPPD uses CARAFE for both up-sampling steps of the neck (seed 001 §2.5). Defaults follow the
CARAFE paper: ``k_up=5``, ``k_enc=3``, ``c_mid=64``.

The reassembly is written as ``k_up^2`` shifted slices accumulated one at a time (no ``unfold``),
which keeps memory at one output map and exports to plain ONNX ops.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from pickpoint.errors import ConfigError

__all__ = ["CARAFE"]


class CARAFE(nn.Module):
    """Content-aware up-sampling by an integer ``scale``; channel-preserving.

    Args:
        c1: channels. scale: up-sampling factor. k_up: reassembly kernel. k_enc: encoder kernel.
        c_mid: compressed channels of the kernel-prediction branch.

    Shapes: ``(B, C, H, W) -> (B, C, scale*H, scale*W)``.

    Example:
        >>> CARAFE(16)(torch.zeros(1, 16, 5, 7)).shape
        torch.Size([1, 16, 10, 14])
    """

    def __init__(
        self, c1: int, scale: int = 2, k_up: int = 5, k_enc: int = 3, c_mid: int = 64
    ) -> None:
        super().__init__()
        if scale < 1 or k_up % 2 != 1 or k_enc % 2 != 1:
            raise ConfigError(
                f"CARAFE needs scale >= 1 and odd kernels, got {scale=}, {k_up=}, {k_enc=}"
            )
        self.scale, self.k_up = int(scale), int(k_up)
        self.comp = nn.Conv2d(c1, c_mid, 1)
        self.enc = nn.Conv2d(c_mid, self.scale**2 * self.k_up**2, k_enc, padding=k_enc // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        s, k = self.scale, self.k_up
        kernels = F.pixel_shuffle(self.enc(self.comp(x)), s).softmax(dim=1)  # (B, k*k, sH, sW)
        xp = F.pad(x, [k // 2] * 4)
        out = None
        for i in range(k * k):
            dy, dx = divmod(i, k)
            shifted = xp[:, :, dy : dy + h, dx : dx + w]
            if s > 1:
                shifted = F.interpolate(shifted, scale_factor=s, mode="nearest")
            term = shifted * kernels[:, i : i + 1]
            out = term if out is None else out + term
        return out
