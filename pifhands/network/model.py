"""The model container: normalisation, backbone, a CIF head and a CAF head for one keypoint model."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import torch
from torch import nn

from pifhands.fields.meta import field_shape
from pifhands.skeletons import KeypointModel, get_model
from pifhands.network.backbones import create_backbone
from pifhands.network.heads import CompositeHead, HeadConfig, decode_fields

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class NetworkConfig:
    backbone: str = "compact"
    backbone_options: Mapping[str, Any] = field(default_factory=dict)
    head: HeadConfig = HeadConfig()

    def to_dict(self) -> dict[str, Any]:
        return {"backbone": self.backbone, "backbone_options": dict(self.backbone_options),
                "head": self.head.to_dict()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "NetworkConfig":
        return cls(backbone=str(data.get("backbone", "compact")),
                   backbone_options=dict(data.get("backbone_options", {})),
                   head=HeadConfig(**dict(data.get("head", {}))))


class PoseNetwork(nn.Module):
    """Images (N, 3, H, W) float in 0..1 -> {"cif": raw (N, K, 5, h, w), "caf": raw (N, B, 9, h, w)}.

    The field grid is `field_shape(W, H, stride)`: cell (i, j) sits at pixel (j*stride, i*stride).
    `fields(images)` returns the decoded fields (same meaning in train and eval mode).
    """

    def __init__(self, keypoint_model: KeypointModel | str, config: NetworkConfig = NetworkConfig(),
                 pretrained: str | bool | None = None) -> None:
        super().__init__()
        self.keypoint_model = get_model(keypoint_model)
        self.config = config
        self.backbone = create_backbone(config.backbone, pretrained=pretrained, **dict(config.backbone_options))
        stride = config.head.stride
        if self.backbone.stride % stride:
            raise ValueError(f"backbone stride {self.backbone.stride} is not a multiple of the field stride {stride}")
        up = self.backbone.stride // stride
        c = self.backbone.out_channels
        self.cif = CompositeHead(c, self.keypoint_model.n_keypoints, 5, up, config.head.prior)
        self.caf = CompositeHead(c, self.keypoint_model.n_bones, 9, up, config.head.prior)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    @property
    def stride(self) -> int:
        return self.config.head.stride

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        h, w = images.shape[-2:]
        out_hw = field_shape(w, h, self.stride)
        x = self.backbone((images - self.mean) / self.std)
        return {"cif": self.cif(x, out_hw), "caf": self.caf(x, out_hw)}

    def decode(self, raw: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {name: decode_fields(raw[name], self.config.head) for name in ("cif", "caf")}

    @torch.no_grad()
    def fields(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.decode(self(images))


def create_network(keypoint_model: KeypointModel | str, backbone: str = "compact",
                   pretrained: str | bool | None = None, **head_options: Any) -> PoseNetwork:
    """Convenience factory.

    >>> net = create_network("hand", backbone="compact-tiny")
    >>> {k: tuple(v.shape) for k, v in net(torch.zeros(1, 3, 65, 65)).items()}
    {'cif': (1, 21, 5, 9, 9), 'caf': (1, 20, 9, 9, 9)}
    """
    return PoseNetwork(keypoint_model, NetworkConfig(backbone=backbone, head=HeadConfig(**head_options)), pretrained)
