"""The fast CPU backward of StarBlock's depth-wise convs is the same network (docs/models.md,
"Training speed"; :mod:`pickpoint.models.modules.depthwise`).

"Old formulation" below is the plain ``nn.Sequential.forward`` of ``ConvBN`` (``conv(x)`` then
BN, with PyTorch's own ``convolution_backward``), patched in for the reference run; "new" is the
shipped ``ConvBN.forward``. Outputs must agree to 1e-5 and every gradient to 1e-4 relative, on
random input for a fresh StarBL-YOLO and for the shipped checkpoint loaded with restricted
unpickling (the way ``tests/models/test_checkpoint_trust.py`` loads it).
"""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

import pickpoint.models as pm
from pickpoint.models.modules import ConvBN
from pickpoint.models.modules.depthwise import (
    _SameDepthwiseConv2d,
    depthwise_conv2d,
    fast_depthwise,
    fast_depthwise_applies,
)
from pickpoint.pipeline.weights import default_weights


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max().clamp_min(1e-12))


@pytest.mark.parametrize(
    ("c", "h", "w", "k", "bias", "sliced"),
    [(8, 13, 9, 7, True, False), (16, 20, 20, 7, False, True), (4, 6, 11, 3, True, True)],
)
def test_depthwise_gradients_equal_pytorch_backward(c, h, w, k, bias, sliced):
    torch.manual_seed(0)
    conv = nn.Conv2d(c, c, k, 1, k // 2, groups=c, bias=bias)
    base = torch.randn(3, 2 * c if sliced else c, h, w)
    x0 = base[:, c:] if sliced else base  # a channel slice is what C2f's chunk() hands over
    gy = torch.randn(3, c, h, w)
    grads = []
    for fast in (False, True):
        x = x0.clone().requires_grad_() if not sliced else x0.detach().requires_grad_()
        conv.zero_grad()
        with fast_depthwise(fast):
            assert fast_depthwise_applies(conv, x) is fast
            y = depthwise_conv2d(conv, x)
        assert (y.grad_fn.name() == "_SameDepthwiseConv2dBackward") is fast
        y.backward(gy)
        grads.append([y.detach(), x.grad, conv.weight.grad] + ([conv.bias.grad] if bias else []))
    for old, new in zip(*grads, strict=True):
        assert new.shape == old.shape
        assert _rel(new, old) < 1e-5


def test_depthwise_function_passes_gradcheck_in_float64():
    torch.manual_seed(1)
    args = (
        torch.randn(2, 3, 8, 7, dtype=torch.float64, requires_grad=True),
        torch.randn(3, 1, 5, 5, dtype=torch.float64, requires_grad=True),
        torch.randn(3, dtype=torch.float64, requires_grad=True),
    )
    assert torch.autograd.gradcheck(lambda x, w, b: _SameDepthwiseConv2d.apply(x, w, b, 2), args)


def test_fast_path_is_only_taken_for_cpu_training():
    conv = nn.Conv2d(4, 4, 7, 1, 3, groups=4)
    x = torch.randn(1, 4, 9, 9)
    assert fast_depthwise_applies(conv, x)  # weights want gradients
    with torch.no_grad():
        assert not fast_depthwise_applies(conv, x)  # inference: the module's own forward
    assert not fast_depthwise_applies(nn.Conv2d(4, 4, 7, 2, 3, groups=4), x)  # stride 2
    assert not fast_depthwise_applies(nn.Conv2d(4, 4, 7, 1, 2, groups=4), x)  # not "same"
    assert not fast_depthwise_applies(nn.Conv2d(4, 8, 7, 1, 3, groups=4), x)  # 2 filters each
    assert not fast_depthwise_applies(nn.Conv2d(4, 4, 7, 1, 3, groups=4, padding_mode="reflect"), x)


def _flat(out) -> torch.Tensor:
    """Every tensor of a model output (tensor, list/tuple or dict of them) in one flat vector."""
    if torch.is_tensor(out):
        return out.flatten()
    items = [out[k] for k in sorted(out)] if isinstance(out, dict) else list(out)
    return torch.cat([_flat(o) for o in items])


def _old_and_new(model: nn.Module, x: torch.Tensor, monkeypatch: pytest.MonkeyPatch, train: bool):
    """Outputs and parameter gradients of ``model(x)`` under the old and the new ConvBN.forward."""
    torch.manual_seed(2)
    results = []
    for old in (True, False):
        m = copy.deepcopy(model).train(train)  # BN running stats move in train mode
        with monkeypatch.context() as mp:
            if old:
                mp.setattr(ConvBN, "forward", nn.Sequential.forward)
            out = m(x)
            flat = _flat(out)
            if train:
                weight = torch.linspace(-1, 1, flat.numel())  # a fixed, non-trivial "loss"
                (flat * weight).sum().backward()
        grads = {n: p.grad.clone() for n, p in m.named_parameters() if p.grad is not None}
        results.append((flat.detach(), grads))
    return results


def _assert_same_gradients(model, x, g_old, g_new, monkeypatch) -> None:
    """Every gradient within 1e-4 relative, except those that are exactly zero in exact math.

    A conv bias that feeds a train-mode BatchNorm (directly, or through a 1x1 conv) has gradient
    zero in exact arithmetic (BN removes any per-channel shift); in float32 it is cancellation
    noise, which any reformulation changes. Those tensors are found with a float64 run of the old
    formulation and must stay tiny against the largest gradient instead.
    """
    (_, g64), _ = _old_and_new(model.double(), x.double(), monkeypatch, train=True)
    model.float()
    scale = max(float(g.abs().max()) for g in g64.values())
    zero = {k for k, g in g64.items() if float(g.abs().max()) <= 1e-9 * scale}
    assert g_new.keys() == g_old.keys() == g64.keys()
    assert len(zero) < len(g64) // 4  # BN-fed biases only, not the network
    worst = max(_rel(g_new[k], g_old[k]) for k in g_old if k not in zero)
    assert worst < 1e-4, worst
    assert max(float(g_new[k].abs().max()) for k in zero) < 1e-5 * scale


def test_starbl_yolo_outputs_and_gradients_equal_the_old_formulation(monkeypatch):
    model = pm.create("starbl-yolo").model
    n_dw = sum(
        isinstance(m, ConvBN) and m[0].groups > 1 and m[0].kernel_size == (7, 7)
        for m in model.modules()
    )
    # two 7x7 depth-wise convs per StarBlock; scale n: C2f-Star 1+2+2+1 (backbone), 4 x 1 (neck)
    assert n_dw == 2 * 10
    x = torch.rand(2, 4, 64, 64, generator=torch.Generator().manual_seed(3))
    (out_old, g_old), (out_new, g_new) = _old_and_new(model, x, monkeypatch, train=True)
    assert (out_new - out_old).abs().max() < 1e-5
    assert g_new.keys() == g_old.keys()
    assert len(g_new) == sum(p.requires_grad for p in model.parameters())  # all but DFL's conv
    _assert_same_gradients(model, x, g_old, g_new, monkeypatch)


def test_shipped_checkpoint_loads_and_predicts_the_same(monkeypatch):
    """Restricted loading still accepts the shipped file; the new code predicts what the old did."""
    yolo = pm.create(str(default_weights()))  # restricted unpickling (the default)
    model = yolo.model.float()
    convbns = [m for m in model.modules() if isinstance(m, ConvBN)]
    assert convbns and all(type(m) is ConvBN for m in convbns)  # pickled by reference: new code
    fresh = pm.create("starbl-yolo").model
    assert list(model.state_dict()) == list(fresh.state_dict())
    fresh.load_state_dict(model.state_dict())  # the same state dict loads into a new build
    x = torch.rand(1, 4, 96, 96, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        (eval_old, _), (eval_new, _) = _old_and_new(model, x, monkeypatch, train=False)
        assert (_flat(fresh.eval()(x)) - eval_new).abs().max() < 1e-5
    assert (eval_new - eval_old).abs().max() < 1e-5
    for p in model.parameters():
        p.requires_grad_(True)
    (out_old, g_old), (out_new, g_new) = _old_and_new(model, x, monkeypatch, train=True)
    assert (out_new - out_old).abs().max() < 1e-5
    _assert_same_gradients(model, x, g_old, g_new, monkeypatch)
