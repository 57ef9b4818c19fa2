"""Forward shapes, gradient flow and values of each plug-in module."""

from __future__ import annotations

import pytest
import torch

from pickpoint.errors import ConfigError
from pickpoint.models.modules import (
    CARAFE,
    CBAM,
    C2fStar,
    CMUNeXt,
    CoordAtt,
    DWSConv,
    SimAM,
    StarBlock,
)

CASES = [
    ("StarBlock", lambda: StarBlock(16), (2, 16, 12, 10), (2, 16, 12, 10)),
    ("C2fStar", lambda: C2fStar(16, 32, n=2), (2, 16, 12, 10), (2, 32, 12, 10)),
    ("CoordAtt", lambda: CoordAtt(32), (2, 32, 12, 10), (2, 32, 12, 10)),
    ("CBAM", lambda: CBAM(32), (2, 32, 12, 10), (2, 32, 12, 10)),
    ("CARAFE", lambda: CARAFE(16), (2, 16, 6, 5), (2, 16, 12, 10)),
    ("CARAFE x4", lambda: CARAFE(8, scale=4, k_up=3), (1, 8, 3, 4), (1, 8, 12, 16)),
    ("SimAM", lambda: SimAM(), (2, 8, 12, 10), (2, 8, 12, 10)),
    ("CMUNeXt", lambda: CMUNeXt(16, 24, n=2), (2, 16, 12, 10), (2, 24, 12, 10)),
    ("CMUNeXt same", lambda: CMUNeXt(16, 16, n=1), (2, 16, 12, 10), (2, 16, 12, 10)),
    ("DWSConv", lambda: DWSConv(8, 16, 3, 2), (2, 8, 12, 10), (2, 16, 6, 5)),
]


@pytest.mark.parametrize(
    ("name", "make", "shape_in", "shape_out"), CASES, ids=[c[0] for c in CASES]
)
def test_forward_shape_and_gradient_flow(name, make, shape_in, shape_out):
    torch.manual_seed(0)
    m = make().train()
    x = torch.randn(*shape_in, requires_grad=True)
    y = m(x)
    assert y.shape == shape_out and torch.isfinite(y).all()
    (y * torch.randn_like(y)).sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    for pname, p in m.named_parameters():
        assert p.grad is not None, f"{name}.{pname} got no gradient"
        assert torch.isfinite(p.grad).all()


def test_starblock_parameter_count_matches_starnet_layout():
    d = 16  # dw7x7+BN, 2 x 1x1 (d->3d, bias), 1x1 3d->d + BN, dw7x7 (all convs with bias)
    expected = (
        (49 * d + d + 2 * d) + 2 * (3 * d * d + 3 * d) + (3 * d * d + d + 2 * d) + (49 * d + d)
    )
    assert sum(p.numel() for p in StarBlock(d).parameters()) == expected


def test_starblock_residual_and_relu6_gate():
    m = StarBlock(4).eval()
    x = torch.randn(1, 4, 9, 9)
    with torch.no_grad():
        for p in m.dwconv2.parameters():
            p.zero_()  # last conv zero -> the block is exactly the identity
        assert torch.equal(m(x), x)
    assert isinstance(m.act, torch.nn.ReLU6)


def test_c2fstar_layout_like_c2f():
    m = C2fStar(32, 64, n=3)
    assert m.c == 32 and len(m.m) == 3
    assert m.cv1.conv.in_channels == 32 and m.cv1.conv.out_channels == 64
    assert m.cv2.conv.in_channels == (2 + 3) * 32


def test_coordatt_reduction_has_minimum_8_and_preserves_constant_gates():
    assert CoordAtt(64).conv1.out_channels == 8  # max(8, 64 // 32)
    assert CoordAtt(1024).conv1.out_channels == 32
    m = CoordAtt(16).eval()
    x = torch.ones(1, 16, 6, 6)
    y = m(x)
    # constant input -> every position gets the same gate: output constant per channel, in (0, 1)
    assert torch.allclose(y, y[..., :1, :1].expand_as(y))
    assert (y > 0).all() and (y < 1).all()


def test_coordatt_rejects_channel_change():
    with pytest.raises(ConfigError, match="preserves channels"):
        CoordAtt(16, 32)


def test_simam_is_parameter_free_and_matches_energy_formula():
    m = SimAM()
    assert sum(p.numel() for p in m.parameters()) == 0
    x = torch.randn(1, 2, 4, 4)
    mu = x.mean((2, 3), keepdim=True)
    var = ((x - mu) ** 2).sum((2, 3), keepdim=True) / 15
    expected = x * torch.sigmoid((x - mu) ** 2 / (4 * (var + 1e-4)) + 0.5)
    assert torch.allclose(m(x), expected, atol=1e-6)


def test_carafe_kernels_sum_to_one_so_constant_maps_stay_constant_inside():
    m = CARAFE(4, k_up=3).eval()
    x = torch.full((1, 4, 6, 6), 2.5)
    y = m(x)
    inner = y[..., 2:-2, 2:-2]  # away from the zero-padded border
    assert torch.allclose(inner, torch.full_like(inner, 2.5), atol=1e-5)


def test_carafe_rejects_even_kernel():
    with pytest.raises(ConfigError, match="odd"):
        CARAFE(8, k_up=4)


def test_cbam_attention_is_bounded_and_reduction_used():
    m = CBAM(64, reduction=16)
    assert m.mlp[0].out_channels == 4
    x = torch.rand(2, 64, 5, 5)
    y = m(x)
    assert (y.abs() <= x.abs() + 1e-6).all()  # gates are sigmoids in (0, 1)
    with pytest.raises(ConfigError):
        CBAM(8, kernel_size=4)
