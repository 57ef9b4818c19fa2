"""smp-compatible encoders for seed 003's DeepLab v3+ backbones (seed 003 §3.3, Table 7).

segmentation-models-pytorch (smp) builds a DeepLab v3+ from an *encoder name*; its DenseNet
encoders refuse the dilated mode DeepLab v3+ needs ("DenseNet encoders do not support dilated
mode due to pooling operation for downsampling!"), and smp has no ResNet+DenseNet backbone. This
module supplies both, written against smp's encoder interface (``EncoderMixin``:
``out_channels``, ``output_stride``, ``make_dilated``, ``forward`` returning the list of
``depth + 1`` features, the input first):

* :class:`DenseNet121Encoder` - torchvision's DenseNet-121 layout (state-dict keys as
  torchvision's ``densenet121`` minus the classifier, like smp's own ``densenet121``) that *does*
  support output stride 16 and 8: the average pooling of each transition whose stage runs
  beyond the output stride is removed and the following dense block's 3x3 convolutions are
  dilated by ``stage_stride // output_stride`` (the "atrous" recipe of DeepLab).
* :class:`ResDenseEncoder` - seed 003's "ResDense" backbone: a ResNet and a DenseNet-121 run in
  parallel on the image, their features concatenated at every stage (see its docstring for why
  concatenation only).

:func:`register_encoders` makes them known to smp under ``pickpoint-densenet121`` and
``pickpoint-resdense18/34/50/101``. smp 0.6 has no public registration call: ``get_encoder``
looks the name up in the module-level dict ``segmentation_models_pytorch.encoders.encoders``.
Inserting into that dict (never editing smp's files) is pickpoint's one hook into smp; it lives
in this function only, is idempotent, and ``tests/test_segmentation_models.py`` fails loudly
when an smp release changes the mechanism.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from segmentation_models_pytorch.encoders._base import EncoderMixin
from segmentation_models_pytorch.encoders._utils import replace_strides_with_dilation
from segmentation_models_pytorch.encoders.resnet import ResNetEncoder, resnet_encoders
from torch import nn
from torchvision.models.densenet import DenseNet

from pickpoint.errors import ConfigError

__all__ = [
    "DENSENET121_CHANNELS",
    "PICKPOINT_ENCODERS",
    "RESNETS",
    "DenseNet121Encoder",
    "ResDenseEncoder",
    "register_encoders",
]

#: Channels of DenseNet-121's six features (input, then strides 2, 4, 8, 16, 32), as smp's own
#: ``densenet121`` entry lists them.
DENSENET121_CHANNELS = (3, 64, 256, 512, 1024, 1024)
#: ResNets a ResDense backbone (and the ResNet variants) may use; smp's own entries.
RESNETS = ("resnet18", "resnet34", "resnet50", "resnet101")


def _check_output_stride(output_stride: int) -> None:
    if output_stride not in (8, 16):
        raise ValueError(f"Output stride should be 16 or 8, got {output_stride}.")


class DenseNet121Encoder(DenseNet, EncoderMixin):
    """DenseNet-121 as an smp encoder, with dilated mode (output stride 16 or 8).

    Features, as smp's ``DenseNetEncoder`` returns them: the input; ``relu0`` (stride 2, 64
    channels); ``denseblock1`` through ``transition1``'s BN-ReLU (stride 4, 256); likewise after
    blocks 2 and 3 (stride 8, 512; stride 16, 1024); ``denseblock4`` + ``norm5`` (stride 32,
    1024). :meth:`make_dilated` keeps every stage beyond the output stride at the output
    stride: the transition's 2x2 average pooling before it becomes an identity and the block's
    3x3 convolutions get dilation (and padding) ``stage_stride // output_stride``, so the
    receptive field grows as it would have with the pooling.

    Example:
        >>> enc = DenseNet121Encoder(output_stride=32)
        >>> enc.make_dilated(16)
        >>> [f.shape[-1] for f in enc(torch.zeros(1, 3, 64, 64))]
        [64, 32, 16, 8, 4, 4]
    """

    def __init__(self, depth: int = 5, output_stride: int = 32, **_: Any) -> None:
        if not 1 <= depth <= 5:
            raise ValueError(f"{type(self).__name__} depth should be in range [1, 5], got {depth}")
        super().__init__(growth_rate=32, block_config=(6, 12, 24, 16), num_init_features=64)
        del self.classifier
        self._depth = depth
        self._in_channels = 3
        self._out_channels = list(DENSENET121_CHANNELS)
        self._output_stride = output_stride

    def get_stages(self) -> dict[int, list[nn.Module]]:
        """Stride of each pooled stage -> [the transition before it, its dense block]."""
        f = self.features
        return {16: [f.transition2, f.denseblock3], 32: [f.transition3, f.denseblock4]}

    def make_dilated(self, output_stride: int) -> None:
        _check_output_stride(output_stride)
        for stage_stride, (transition, block) in self.get_stages().items():
            if stage_stride <= output_stride:
                continue
            transition.pool = nn.Identity()
            replace_strides_with_dilation(block, stage_stride // output_stride)
        self._output_stride = output_stride

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        f = self.features
        features = [x]
        if self._depth >= 1:
            x = f.relu0(f.norm0(f.conv0(x)))
            features.append(x)
        if self._depth >= 2:
            x = f.denseblock1(f.pool0(x))
            x = f.transition1.relu(f.transition1.norm(x))
            features.append(x)
        if self._depth >= 3:
            x = f.denseblock2(f.transition1.pool(f.transition1.conv(x)))
            x = f.transition2.relu(f.transition2.norm(x))
            features.append(x)
        if self._depth >= 4:
            x = f.denseblock3(f.transition2.pool(f.transition2.conv(x)))
            x = f.transition3.relu(f.transition3.norm(x))
            features.append(x)
        if self._depth >= 5:
            x = f.norm5(f.denseblock4(f.transition3.pool(f.transition3.conv(x))))
            features.append(x)
        return features

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """Accepts torchvision ``densenet121`` weights (the classifier is dropped)."""
        state_dict = {k: v for k, v in state_dict.items() if not k.startswith("classifier.")}
        return super().load_state_dict(state_dict, strict=strict, assign=assign)


class ResDenseEncoder(nn.Module, EncoderMixin):
    """Seed 003's ResDense backbone: a ResNet and a DenseNet-121 in parallel, fused per stage.

    Seed 003 §3.3 names the backbone "ResDense" (Table 7, best row: mIoU 0.797, fwIoU 0.982)
    and describes nothing of it. pickpoint's reading (docs/decisions.md, "Seed 003 branch
    segmentation"): both networks see the same image; at each of the five stages (strides 2, 4,
    8, 16, 32 - or 16 at the dilated end) their feature maps, which have the same size, are
    **concatenated** along channels; the ResNet's residual features and the DenseNet's densely
    reused features both reach the decoder. Concatenation only, no 1x1 fusion convolution:
    every feature DeepLab v3+'s decoder reads (stride 4 and the deepest stage) goes first
    through the decoder's own 1x1 convolutions (the 48-channel projection, the ASPP branches),
    so a fusion 1x1 convolution in front would be a second linear map in a row, and the stages
    the decoder does not read would carry dead parameters. The two branches do not exchange
    features inside the backbone (the paper gives no cross-connections).

    Channels per stage: ResNet's + DenseNet's, e.g. ``(3, 128, 320, 640, 1280, 1536)`` with
    ResNet-18. Both branches follow :meth:`make_dilated`.

    Example:
        >>> enc = ResDenseEncoder("resnet18")
        >>> enc.out_channels
        [3, 128, 320, 640, 1280, 1536]
    """

    def __init__(self, resnet: str = "resnet18", depth: int = 5, output_stride: int = 32):
        super().__init__()
        if resnet not in RESNETS:
            raise ConfigError(
                f"ResDense: resnet must be one of {', '.join(RESNETS)}, got {resnet!r}"
            )
        if not 1 <= depth <= 5:
            raise ValueError(f"{type(self).__name__} depth should be in range [1, 5], got {depth}")
        params = copy.deepcopy(resnet_encoders[resnet]["params"])
        self.resnet = ResNetEncoder(**params, depth=depth, output_stride=output_stride)
        self.densenet = DenseNet121Encoder(depth=depth, output_stride=output_stride)
        self.resnet_name = resnet
        self._depth = depth
        self._in_channels = 3
        self._output_stride = output_stride
        res, dense = params["out_channels"], DENSENET121_CHANNELS
        self._out_channels = [3] + [r + d for r, d in zip(res[1:], dense[1:], strict=True)]

    def make_dilated(self, output_stride: int) -> None:
        _check_output_stride(output_stride)
        self.resnet.make_dilated(output_stride)
        self.densenet.make_dilated(output_stride)
        self._output_stride = output_stride

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        res, dense = self.resnet(x), self.densenet(x)
        return [x] + [torch.cat((r, d), dim=1) for r, d in zip(res[1:], dense[1:], strict=True)]


def _entry(encoder: type, **params: Any) -> dict[str, Any]:
    # smp's entry layout: the class, its constructor's parameters (smp adds depth and
    # output_stride) and the named pretrained weights (none: pickpoint never downloads weights).
    return {"encoder": encoder, "params": params, "pretrained_settings": {}}


#: smp encoder name -> smp registry entry, added by :func:`register_encoders`.
PICKPOINT_ENCODERS: dict[str, dict[str, Any]] = {
    "pickpoint-densenet121": _entry(DenseNet121Encoder),
    **{f"pickpoint-resdense{r[6:]}": _entry(ResDenseEncoder, resnet=r) for r in RESNETS},
}


def register_encoders() -> None:
    """Make pickpoint's encoders buildable by name in smp (``smp.DeepLabV3Plus(encoder_name=
    "pickpoint-resdense18", encoder_weights=None)``); idempotent.

    The one place pickpoint touches smp's state: it adds :data:`PICKPOINT_ENCODERS` to
    ``segmentation_models_pytorch.encoders.encoders``, the dict ``get_encoder`` reads.

    Raises:
        RuntimeError: smp no longer has that dict (a release changed its mechanism), or one of
            the names already means another encoder there.
    """
    from segmentation_models_pytorch import encoders as smp_encoders

    table = getattr(smp_encoders, "encoders", None)
    if not isinstance(table, dict) or "resnet18" not in table:
        raise RuntimeError(
            "segmentation_models_pytorch.encoders.encoders is no longer smp's encoder registry "
            "(dict of name -> entry); pickpoint.models.segmentation.encoders.register_encoders "
            "needs updating for this smp release"
        )
    for name, entry in PICKPOINT_ENCODERS.items():
        present = table.get(name)
        if present is None:
            table[name] = entry
        elif present is not entry:
            raise RuntimeError(f"smp already has an encoder named {name!r} that is not pickpoint's")
