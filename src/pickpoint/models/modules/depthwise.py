"""A faster CPU backward for the 7x7 depth-wise convolutions of StarBlock (seed 000 §2.2.2).

Same network, same parameters, same outputs: only how the gradients are computed changes. On the
CPU, PyTorch's depth-wise ``convolution_backward`` (oneDNN) was the single largest cost of a
StarBL-YOLO training step (docs/models.md, "Training speed"): for a stride-1 "same" depth-wise
convolution both gradients can instead be written as *forward* convolutions, which oneDNN runs
far faster:

- input gradient: the correlation of the output gradient with the spatially flipped kernel,
  ``dL/dx = conv2d(dL/dy, flip(w), padding=p, groups=C)`` (stride 1, padding ``p = k // 2``);
- weight gradient: ``dL/dw[c, i, j] = sum_{b,h,w} x_pad[b, c, h+i, w+j] * dL/dy[b, c, h, w]``,
  one grouped convolution of the padded input (batch folded into the channels, ``C * B`` groups)
  with the output gradient as an ``H x W`` kernel, then a sum over the batch;
- bias gradient: ``dL/dy`` summed over batch and space.

These are exact identities; results differ from the stock backward only by float summation order
(about 1e-6 relative, pinned by ``tests/models/test_depthwise_speed.py``). The fast path is used
only where it applies (CPU, gradients wanted, stride 1, dilation 1, zero "same" padding, one filter
per channel) and never while tracing or exporting; everywhere else the module's own ``forward``
runs, so inference, ONNX export and CUDA training are untouched.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["depthwise_conv2d", "fast_depthwise", "fast_depthwise_applies"]

_FAST = True


@contextlib.contextmanager
def fast_depthwise(enabled: bool) -> Iterator[None]:
    """Switch the fast path on or off inside a ``with`` block (tests compare both; default on)."""
    global _FAST
    before, _FAST = _FAST, bool(enabled)
    try:
        yield
    finally:
        _FAST = before


class _SameDepthwiseConv2d(torch.autograd.Function):
    """Stride-1, zero-padded ("same") depth-wise conv2d with forward-conv backward passes."""

    @staticmethod
    def forward(ctx, x, weight, bias, pad: int):  # noqa: D102 - see module docstring
        ctx.save_for_backward(x, weight)
        ctx.pad = pad
        ctx.has_bias = bias is not None
        return F.conv2d(x, weight, bias, 1, pad, 1, x.shape[1])

    @staticmethod
    def backward(ctx, grad_out):  # noqa: D102 - see module docstring
        x, weight = ctx.saved_tensors
        p = ctx.pad
        b, c, h, w = x.shape
        k = weight.shape[-1]
        grad_out = grad_out.contiguous()
        gx = gw = gb = None
        if ctx.needs_input_grad[0]:
            gx = F.conv2d(grad_out, weight.flip(-2, -1), None, 1, p, 1, c)
        if ctx.needs_input_grad[1]:
            xp = F.pad(x, (p, p, p, p)).transpose(0, 1).reshape(1, c * b, h + 2 * p, w + 2 * p)
            kernel = grad_out.transpose(0, 1).reshape(c * b, 1, h, w)
            gw = F.conv2d(xp, kernel, None, 1, 0, 1, c * b).view(c, b, k, k).sum(1)
            gw = gw.view_as(weight)
        if ctx.has_bias and ctx.needs_input_grad[2]:
            gb = grad_out.sum((0, 2, 3))
        return gx, gw, gb, None


def fast_depthwise_applies(conv: nn.Conv2d, x: torch.Tensor) -> bool:
    """Whether :func:`depthwise_conv2d` would take the fast CPU training path for ``conv(x)``."""
    k = conv.kernel_size
    return (
        _FAST
        and x.device.type == "cpu"
        and x.dim() == 4
        and x.dtype in (torch.float32, torch.float64)
        and torch.is_grad_enabled()
        and (x.requires_grad or conv.weight.requires_grad)
        and conv.groups == conv.in_channels == conv.out_channels == x.shape[1]
        and conv.weight.shape[1] == 1
        and k[0] == k[1]
        and k[0] % 2 == 1
        and conv.stride == (1, 1)
        and conv.dilation == (1, 1)
        and conv.padding == (k[0] // 2, k[0] // 2)
        and conv.padding_mode == "zeros"
        and not torch.jit.is_scripting()
        and not torch.jit.is_tracing()
        and not torch.onnx.is_in_onnx_export()
    )


def depthwise_conv2d(conv: nn.Conv2d, x: torch.Tensor) -> torch.Tensor:
    """``conv(x)``, with the fast CPU backward where :func:`fast_depthwise_applies`.

    Args:
        conv: a depth-wise ``nn.Conv2d`` (``groups == in_channels == out_channels``).
        x: ``(B, C, H, W)`` input.

    Returns:
        ``(B, C, H, W)``, equal to ``conv(x)`` (the same forward convolution is run).

    Example:
        >>> conv = nn.Conv2d(4, 4, 7, 1, 3, groups=4)
        >>> depthwise_conv2d(conv, torch.zeros(1, 4, 8, 8)).shape
        torch.Size([1, 4, 8, 8])
    """
    if fast_depthwise_applies(conv, x):
        return _SameDepthwiseConv2d.apply(x, conv.weight, conv.bias, conv.kernel_size[0] // 2)
    return conv(x)
