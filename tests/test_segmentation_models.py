"""Seed 003's DeepLab v3+ variants (§3.3 Table 7): encoders, smp hook, losses, poly schedule."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from pickpoint.errors import ConfigError
from pickpoint.models.segmentation import deeplab, encoders
from pickpoint.models.segmentation.deeplab import (
    build_segmentation_model,
    count_parameters,
    encoder_name,
    variant_names,
    variant_table,
)
from pickpoint.models.segmentation.encoders import (
    DenseNet121Encoder,
    ResDenseEncoder,
    register_encoders,
)
from pickpoint.models.segmentation.losses import FocalLoss, build_loss
from pickpoint.models.segmentation.train import poly_lr

#: Parameters of each variant with 2 classes and its default backbone (smp 0.6.0, timm 1.0.31,
#: torchvision 0.29); docs/segmentation.md lists the same numbers.
PARAMS = {
    "xception-ce": 28_090_370,
    "resnet-ce": 12_329_554,
    "densenet121-ce": 8_785_298,
    "resnet-focal": 12_329_554,
    "resdense-focal": 20_634_066,
}


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One intra-op thread: faster than two on these tiny tensors, and far faster (about 10x
    measured) when the 2-core CPU is shared with other jobs."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _strides(features: list[torch.Tensor], size: int) -> tuple[int, ...]:
    return tuple(size // f.shape[-1] for f in features)


def test_variants_are_seed003_table7_in_order():
    assert variant_names() == list(PARAMS)
    rows = [deeplab.SEG_VARIANTS[n].table7_row for n in variant_names()]
    assert rows == ["Xception", "ResNet-CE", "DenseNet121", "ResNet-Focal", "ResDense-Focal"]
    losses = [deeplab.SEG_VARIANTS[n].loss for n in variant_names()]
    assert losses == ["ce", "ce", "ce", "focal", "focal"]
    best = deeplab.SEG_VARIANTS["resdense-focal"]
    assert (best.paper_miou, best.paper_fwiou) == (0.797248, 0.981818)
    from pickpoint.models.seg_commands import VARIANTS  # the CLI's torch-free copy

    assert list(VARIANTS) == variant_names()


@pytest.mark.parametrize("name", list(PARAMS))
def test_every_variant_builds_with_two_classes(name):
    torch.manual_seed(0)
    model = build_segmentation_model(name, 2).eval()
    with torch.inference_mode():
        out = model(torch.rand(2, 3, 64, 64))
    assert out.shape == (2, 2, 64, 64)
    assert model.encoder.output_stride == 16
    assert count_parameters(model) == sum(p.numel() for p in model.parameters()) == PARAMS[name]


def test_variant_table_reports_the_built_counts(capsys):
    rows = variant_table(num_classes=2, imgsz=512, print_table=True)
    assert {r["variant"]: r["params"] for r in rows} == PARAMS
    # GFLOPs of one 512 x 512 image, counted on the meta device (docs/segmentation.md)
    assert [r["gflops"] for r in rows] == [74.0, 36.5, 38.9, 36.5, 72.0]
    assert [r["encoder"] for r in rows] == [
        "tu-xception41", "resnet18", "pickpoint-densenet121", "resnet18", "pickpoint-resdense18",
    ]  # fmt: skip
    printed = capsys.readouterr().out
    assert (
        "| resdense-focal | ResDense-Focal | pickpoint-resdense18 | focal | 20.63 | 72.0 |"
        in printed
    )


def test_backbone_override_and_refusals():
    assert encoder_name("resnet-ce", "resnet34") == "resnet34"
    assert encoder_name("resdense-focal", "resnet50") == "pickpoint-resdense50"
    assert encoder_name("xception-ce", "xception65") == "tu-xception65"
    model = build_segmentation_model("resnet-focal", 3, backbone="resnet34")
    assert count_parameters(model) > PARAMS["resnet-focal"]
    with pytest.raises(ConfigError, match=r"resnet-ce: backbone must be one of resnet18, "):
        encoder_name("resnet-ce", "vgg16")
    with pytest.raises(ConfigError, match="backbone must be one of only densenet121"):
        encoder_name("densenet121-ce", "resnet18")
    with pytest.raises(ConfigError, match=r"unknown segmentation model 'unet'; expected one of"):
        build_segmentation_model("unet", 2)
    with pytest.raises(ConfigError, match="num_classes must be an integer >= 2, got 1"):
        build_segmentation_model("resnet-ce", 1)


def test_densenet_encoder_strides_and_channels():
    enc = DenseNet121Encoder().eval()
    x = torch.rand(1, 3, 64, 64)
    with torch.inference_mode():
        assert _strides(enc(x), 64) == (1, 2, 4, 8, 16, 32)  # undilated
        enc.make_dilated(16)
        feats = enc(x)
    assert _strides(feats, 64) == (1, 2, 4, 8, 16, 16)
    assert [f.shape[1] for f in feats] == enc.out_channels == [3, 64, 256, 512, 1024, 1024]
    assert enc.output_stride == 16
    assert isinstance(enc.features.transition3.pool, torch.nn.Identity)
    assert isinstance(enc.features.transition2.pool, torch.nn.AvgPool2d)
    convs = [m for m in enc.features.denseblock4.modules() if isinstance(m, torch.nn.Conv2d)]
    assert {m.dilation for m in convs if m.kernel_size == (3, 3)} == {(2, 2)}
    assert {m.padding for m in convs if m.kernel_size == (3, 3)} == {(2, 2)}
    enc8 = DenseNet121Encoder()
    enc8.make_dilated(8)
    with torch.inference_mode():
        assert _strides(enc8(x), 64) == (1, 2, 4, 8, 8, 8)
    with pytest.raises(ValueError, match="Output stride should be 16 or 8, got 4"):
        enc8.make_dilated(4)


def test_densenet_encoder_takes_torchvision_densenet121_weights():
    from torchvision.models import densenet121

    reference = densenet121(weights=None)
    enc = DenseNet121Encoder()
    enc.load_state_dict(reference.state_dict())  # strict, classifier dropped
    assert torch.equal(enc.features.conv0.weight, reference.features.conv0.weight)


def test_resdense_concatenates_both_branches_at_every_stage():
    torch.manual_seed(0)
    enc = ResDenseEncoder("resnet18").eval()
    enc.make_dilated(16)
    x = torch.rand(1, 3, 64, 64)
    with torch.inference_mode():
        feats, res, dense = enc(x), enc.resnet(x), enc.densenet(x)
    assert enc.out_channels == [3, 128, 320, 640, 1280, 1536]
    assert [f.shape[1] for f in feats] == enc.out_channels
    assert _strides(feats, 64) == (1, 2, 4, 8, 16, 16)
    assert torch.equal(feats[0], x)
    for f, r, d in zip(feats[1:], res[1:], dense[1:], strict=True):
        assert torch.equal(f, torch.cat((r, d), 1))
    with pytest.raises(ConfigError, match="ResDense: resnet must be one of"):
        ResDenseEncoder("resnet7")


def test_smp_registration_hook_is_idempotent_and_smp_still_uses_it():
    """Fails loudly when an smp release changes how ``get_encoder`` finds encoders."""
    import segmentation_models_pytorch as smp
    from segmentation_models_pytorch import encoders as smp_encoders

    register_encoders()
    register_encoders()
    table = smp_encoders.encoders
    for name, entry in encoders.PICKPOINT_ENCODERS.items():
        assert table[name] is entry
    assert {"encoder", "params", "pretrained_settings"} <= set(table["resnet18"])
    enc = smp_encoders.get_encoder("pickpoint-densenet121", weights=None, output_stride=16)
    assert isinstance(enc, DenseNet121Encoder) and enc.output_stride == 16
    model = smp.DeepLabV3Plus(encoder_name="pickpoint-resdense18", encoder_weights=None,
                              encoder_output_stride=16, classes=2)  # fmt: skip
    assert isinstance(model.encoder, ResDenseEncoder) and model.encoder.output_stride == 16
    # the reasons for pickpoint's own encoders (docs/segmentation.md) still hold in this smp:
    for stock in ("densenet121", "xception"):
        with pytest.raises(ValueError, match="dilated"):
            smp.DeepLabV3Plus(encoder_name=stock, encoder_weights=None, encoder_output_stride=16)


def test_smp_registration_refuses_a_name_taken_by_another_encoder(monkeypatch):
    from segmentation_models_pytorch import encoders as smp_encoders

    monkeypatch.setitem(smp_encoders.encoders, "pickpoint-resdense34", {"encoder": object})
    with pytest.raises(RuntimeError, match="'pickpoint-resdense34' that is not pickpoint's"):
        register_encoders()
    monkeypatch.setattr(smp_encoders, "encoders", [])
    with pytest.raises(RuntimeError, match="no longer smp's encoder registry"):
        register_encoders()


def test_poly_schedule_formula16_values():
    assert poly_lr(0.01, 0, 1000) == 0.01
    assert poly_lr(0.01, 500, 1000, 0.9) == pytest.approx(0.01 * 0.5**0.9)
    assert poly_lr(0.01, 500, 1000, 0.9) == pytest.approx(0.005358867, abs=1e-9)
    assert poly_lr(0.01, 250, 1000, 2.0) == pytest.approx(0.005625)
    assert poly_lr(0.01, 500, 1000, 1.0) == pytest.approx(0.005)
    assert poly_lr(0.01, 1000, 1000) == 0.0
    with pytest.raises(ConfigError, match="max_iter must be positive"):
        poly_lr(0.01, 0, 0)


def _logits_and_target(seed=0):
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(2, 3, 5, 7, generator=g)
    target = torch.randint(0, 3, (2, 5, 7), generator=g)
    target[0, :2, :3] = 255
    return logits, target


def test_focal_loss_is_cross_entropy_at_gamma_zero():
    logits, target = _logits_and_target()
    ce = F.cross_entropy(logits, target, ignore_index=255)
    assert torch.allclose(FocalLoss(gamma=0.0)(logits, target), ce, atol=1e-6)
    torch.testing.assert_close(build_loss("ce")(logits, target), ce)
    weights = [0.2, 1.0, 3.0]
    wce = F.cross_entropy(logits, target, weight=torch.tensor(weights), ignore_index=255)
    assert torch.allclose(FocalLoss(0.0, alpha=weights)(logits, target), wce, atol=1e-6)


def test_focal_loss_hand_value_and_ignored_pixels():
    logits = torch.tensor([[[[2.0, 0.0, 5.0]], [[0.0, 1.0, -5.0]]]])  # (1, 2, 1, 3)
    target = torch.tensor([[[0, 1, 255]]])
    p0 = math.exp(2) / (math.exp(2) + 1)  # true class 0 of pixel 0
    p1 = math.exp(1) / (math.exp(1) + 1)  # true class 1 of pixel 1
    hand = (-((1 - p0) ** 2) * math.log(p0) - (1 - p1) ** 2 * math.log(p1)) / 2
    assert FocalLoss(2.0)(logits, target).item() == pytest.approx(hand, rel=1e-6)
    # the ignored pixel neither counts nor receives a gradient, whatever its logits
    x = logits.clone().requires_grad_(True)
    loss = FocalLoss(2.0)(x, target)
    loss.backward()
    assert torch.all(x.grad[..., 2] == 0)
    changed = logits.clone()
    changed[..., 2] = torch.tensor([[-9.0], [9.0]])
    assert FocalLoss(2.0)(changed, target).item() == pytest.approx(loss.item())
    assert FocalLoss()(logits, torch.full_like(target, 255)).item() == 0.0  # not NaN
    with pytest.raises(ConfigError, match="gamma must be >= 0"):
        FocalLoss(-1.0)
    with pytest.raises(ConfigError, match="loss must be one of ce, focal, got 'dice'"):
        build_loss("dice")


def test_smp_focal_loss_is_not_cross_entropy_at_gamma_zero():
    """Why pickpoint has its own focal loss (losses.py): smp's multiclass form is one-vs-rest."""
    from segmentation_models_pytorch.losses import FocalLoss as SmpFocal

    logits, target = _logits_and_target()
    ce = F.cross_entropy(logits, target, ignore_index=255)
    smp_value = SmpFocal("multiclass", gamma=0.0, ignore_index=255)(logits, target)
    assert not torch.allclose(smp_value, ce, atol=1e-3)
