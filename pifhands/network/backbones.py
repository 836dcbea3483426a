"""Backbones: feature extractors that end at stride 8 or 16, found by name in one registry.

Every backbone is an `nn.Module` with two attributes read by the model container:
`out_channels` (channels of the returned feature map) and `stride` (8 or 16). Backbones at
stride 16 get a x2 sub-pixel upsampling in the heads so that the fields live at stride 8.

Example::

    >>> net = create_backbone("compact")
    >>> net.stride, net.out_channels
    (8, 128)
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch
from torch import nn

from pifhands.errors import UserError

BackboneFactory = Callable[..., nn.Module]
_REGISTRY: dict[str, BackboneFactory] = {}


def register_backbone(name: str) -> Callable[[BackboneFactory], BackboneFactory]:
    """Decorator: add a backbone factory `f(pretrained: str | bool | None, **kw) -> nn.Module`."""
    def wrap(fn: BackboneFactory) -> BackboneFactory:
        if name in _REGISTRY:
            raise ValueError(f"backbone {name!r} registered twice")
        _REGISTRY[name] = fn
        return fn
    return wrap


def list_backbones() -> list[str]:
    return sorted(_REGISTRY)


def create_backbone(name: str, pretrained: str | bool | None = None, **kwargs) -> nn.Module:
    """Build a backbone by name; `pretrained` is False/None, True (ImageNet) or a weights file path."""
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise UserError(f"unknown backbone {name!r}: choose one of {', '.join(list_backbones())}") from None
    return factory(pretrained=pretrained, **kwargs)


# ---------------------------------------------------------------------------------------------
# the compact default: dense 3x3 residual stages to stride 16, x2 upsample fused with stride 8
# ---------------------------------------------------------------------------------------------

def _conv_bn(cin: int, cout: int, stride: int = 1, kernel: int = 3, groups: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride=stride, padding=kernel // 2, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class ResidualBlock(nn.Module):
    """Two 3x3 convolutions with an identity shortcut."""

    def __init__(self, channels: int, dilation: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)
        nn.init.zeros_(self.bn2.weight)  # each block starts as the identity: stable from random init

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(x + self.bn2(self.conv2(y)))


def _stage(cin: int, cout: int, blocks: int, dilations: tuple[int, ...] = ()) -> nn.Sequential:
    layers: list[nn.Module] = [_conv_bn(cin, cout, stride=2)]
    for i in range(blocks):
        layers.append(ResidualBlock(cout, dilations[i] if i < len(dilations) else 1))
    return nn.Sequential(*layers)


class CompactNet(nn.Module):
    """A small residual net for CPU training from scratch.

    Stages reach stride 16 (wide context for bones), then a x2 upsampling is added to a lateral
    projection of the stride-8 features, so that the fields see fine detail for small hands.
    """

    def __init__(self, width: int = 32, blocks: tuple[int, int, int, int] = (1, 1, 2, 3),
                 out_channels: int = 128) -> None:
        super().__init__()
        w = width
        self.stem = _conv_bn(3, w, stride=2)                      # /2
        self.stage1 = _stage(w, w * 2, blocks[0])                 # /4
        self.stage2 = _stage(w * 2, w * 3, blocks[1])             # /8
        self.stage3 = _stage(w * 3, w * 4, blocks[2])             # /8 (dilated below)
        self.stage4 = _stage(w * 4, w * 6, blocks[3], (1, 2, 4))  # /16 with growing dilation
        self.stage3[0][0].stride = (1, 1)                         # keep stride 8 for stage 3
        self.lateral = nn.Sequential(nn.Conv2d(w * 4, out_channels, 1, bias=False), nn.BatchNorm2d(out_channels))
        self.top = nn.Sequential(nn.Conv2d(w * 6, out_channels * 4, 1, bias=False),
                                 nn.BatchNorm2d(out_channels * 4), nn.PixelShuffle(2))
        self.fuse = _conv_bn(out_channels, out_channels)
        self.out_channels = out_channels
        self.stride = 8

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.stage2(self.stage1(self.stem(x)))
        s8 = self.stage3(x)
        s16 = self.stage4(s8)
        up = self.top(s16)[:, :, : s8.shape[2], : s8.shape[3]]
        return self.fuse(torch.relu(self.lateral(s8) + up))


@register_backbone("compact")
def compact(pretrained: str | bool | None = None, width: int = 32, out_channels: int = 128) -> nn.Module:
    net = CompactNet(width=width, out_channels=out_channels)
    if pretrained:
        if pretrained is True:
            raise UserError("backbone 'compact' has no ImageNet weights; train it from scratch "
                            "or give `pretrained` the path of a weights file")
        _load_local(net, pretrained)
    return net


@register_backbone("compact-tiny")
def compact_tiny(pretrained: str | bool | None = None) -> nn.Module:
    """For tests: a very small CompactNet."""
    return compact(pretrained=pretrained, width=8, out_channels=16)


# ---------------------------------------------------------------------------------------------
# torchvision backbones at stride 16
# ---------------------------------------------------------------------------------------------

class _Trunk(nn.Module):
    """A torchvision feature trunk with its last stride removed (stride 32 -> 16)."""

    def __init__(self, body: nn.Module, out_channels: int) -> None:
        super().__init__()
        self.body = body
        self.out_channels = out_channels
        self.stride = 16

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


def _unstride(module: nn.Module) -> None:
    """Set every stride-2 convolution or pooling inside `module` to stride 1."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.MaxPool2d, nn.AvgPool2d)):
            s = m.stride if isinstance(m.stride, tuple) else (m.stride, m.stride)
            if s != (1, 1):
                m.stride = (1, 1) if isinstance(m, nn.Conv2d) else 1


def _load_local(net: nn.Module, path: str | bool) -> None:
    p = Path(str(path))
    if not p.is_file():
        raise UserError(f"pretrained weights file {p} does not exist")
    state = torch.load(p, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    missing, unexpected = net.load_state_dict(state, strict=False)
    matched = len(net.state_dict()) - len(missing)
    if matched == 0:
        raise UserError(f"weights file {p} matches none of the backbone's parameters")


def _torchvision_model(name: str, pretrained: str | bool | None) -> nn.Module:
    import torchvision

    if pretrained is True:
        try:
            weights = torchvision.models.get_model_weights(name).DEFAULT
            return torchvision.models.get_model(name, weights=weights)
        except Exception as exc:  # network errors come in many types
            raise UserError(
                f"could not get torchvision's ImageNet weights for {name} ({type(exc).__name__}: {exc}). "
                f"Without internet, download them elsewhere and give `pretrained` the file's path, "
                f"or train from random initialisation (the default)") from None
    net = torchvision.models.get_model(name, weights=None)
    if pretrained:
        _load_local(net, pretrained)
    return net


@register_backbone("resnet18")
def resnet18(pretrained: str | bool | None = None) -> nn.Module:
    return _resnet("resnet18", pretrained, 512)


@register_backbone("resnet50")
def resnet50(pretrained: str | bool | None = None) -> nn.Module:
    return _resnet("resnet50", pretrained, 2048)


def _resnet(name: str, pretrained: str | bool | None, channels: int) -> nn.Module:
    net = _torchvision_model(name, pretrained)
    _unstride(net.layer4)
    body = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool, net.layer1, net.layer2, net.layer3, net.layer4)
    return _Trunk(body, channels)


@register_backbone("shufflenetv2")
def shufflenetv2(pretrained: str | bool | None = None) -> nn.Module:
    net = _torchvision_model("shufflenet_v2_x1_0", pretrained)
    _unstride(net.stage4)
    body = nn.Sequential(net.conv1, net.maxpool, net.stage2, net.stage3, net.stage4, net.conv5)
    return _Trunk(body, 1024)


@register_backbone("mobilenetv3")
def mobilenetv3(pretrained: str | bool | None = None) -> nn.Module:
    net = _torchvision_model("mobilenet_v3_large", pretrained)
    features = net.features
    # the last stride-2 block is the first of the final stage (index 13 in torchvision's layout)
    last = max(i for i, m in enumerate(features)
               if any(isinstance(c, nn.Conv2d) and c.stride == (2, 2) for c in m.modules()))
    for block in list(features)[last:]:
        _unstride(block)
    return _Trunk(features, 960)
