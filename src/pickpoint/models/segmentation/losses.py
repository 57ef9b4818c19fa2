"""Pixel losses of seed 003's DeepLab v3+ variants (seed 003 §3.3, Table 7): CE and focal.

Seed 003 trains with cross-entropy ("-CE" rows of Table 7) and with focal loss ("-Focal" rows)
and gives no focal parameters; pickpoint takes Lin et al.'s defaults (gamma = 2, no alpha
weighting).

Why not ``smp.losses.FocalLoss``: in ``multiclass`` mode it sums, over the classes, a *binary*
(sigmoid) focal loss of each class's logit against "is this class" (one-vs-rest). A DeepLab v3+
head here is a softmax over the classes (the prediction is the arg-max), so the matching loss is
the softmax focal loss of Lin et al. 2017, ``-(1 - p_t)^gamma log p_t`` with ``p_t`` the softmax
probability of the true class, which is exactly cross-entropy at ``gamma = 0``. smp's form is
not (at gamma 0 it is a sum of binary cross-entropies), and its ``alpha`` is a binary
positive/negative weight.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from pickpoint.errors import ConfigError

__all__ = ["IGNORE_INDEX", "LOSSES", "FocalLoss", "build_loss"]

#: Mask value of pixels that no loss or metric counts (seed 003 gives none; the usual 255).
IGNORE_INDEX = 255
#: Loss names of the variant registry.
LOSSES = ("ce", "focal")


class FocalLoss(nn.Module):
    """Softmax focal loss over pixels, ``mean_i -(1 - p_i)^gamma * log p_i`` (Lin et al. 2017).

    Args:
        gamma: focusing power; 0 gives cross-entropy exactly.
        alpha: optional per-class weights (length C), multiplied into each pixel's term; the mean
            is then taken over the weights (as ``torch.nn.CrossEntropyLoss(weight=...)`` does),
            so ``gamma=0`` with weights equals weighted cross-entropy.
        ignore_index: target value skipped by the loss (and by the mean).

    Shapes: ``logits`` (B, C, H, W) float, ``target`` (B, H, W) integer. A batch with every
    pixel ignored gives 0 (with a gradient of zeros), not NaN.

    Example:
        >>> logits = torch.tensor([[[[2.0]], [[0.0]]]])  # (1, 2, 1, 1)
        >>> target = torch.tensor([[[0]]])
        >>> p = torch.softmax(logits, 1)[0, 0, 0, 0]
        >>> bool(torch.isclose(FocalLoss(2.0)(logits, target), -(1 - p) ** 2 * p.log()))
        True
    """

    def __init__(
        self,
        gamma: float = 2.0,
        alpha: list[float] | tuple[float, ...] | None = None,
        ignore_index: int = IGNORE_INDEX,
    ) -> None:
        super().__init__()
        if not gamma >= 0:
            raise ConfigError(f"focal loss: gamma must be >= 0, got {gamma}")
        self.gamma = float(gamma)
        self.ignore_index = int(ignore_index)
        weight = None if alpha is None else torch.as_tensor(alpha, dtype=torch.float32)
        self.register_buffer("alpha", weight, persistent=False)

    def forward(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        valid = target != self.ignore_index
        safe = torch.where(valid, target, torch.zeros_like(target)).long()
        logp = F.log_softmax(logits.float(), dim=1).gather(1, safe.unsqueeze(1)).squeeze(1)
        loss = -logp if self.gamma == 0 else -((1.0 - logp.exp()) ** self.gamma) * logp
        weight = valid.to(loss.dtype)
        if self.alpha is not None:
            weight = weight * self.alpha.to(loss.device)[safe]
        return (loss * weight).sum() / weight.sum().clamp_min(1e-12)

    def extra_repr(self) -> str:
        return f"gamma={self.gamma}, ignore_index={self.ignore_index}"


def build_loss(name: str, ignore_index: int = IGNORE_INDEX, gamma: float = 2.0) -> nn.Module:
    """The loss of a variant: ``"ce"`` (``torch.nn.CrossEntropyLoss``) or ``"focal"``.

    Example:
        >>> build_loss("ce")
        CrossEntropyLoss()
    """
    if name == "ce":
        return nn.CrossEntropyLoss(ignore_index=ignore_index)
    if name == "focal":
        return FocalLoss(gamma=gamma, ignore_index=ignore_index)
    raise ConfigError(f"loss must be one of {', '.join(LOSSES)}, got {name!r}")
