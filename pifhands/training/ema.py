"""Exponential moving average of a network's weights (buffers are copied as they are)."""
from __future__ import annotations

from typing import Mapping

import torch
from torch import nn


class WeightEMA:
    """`state` = decay * state + (1 - decay) * weights after each `update`; integer buffers copied."""

    def __init__(self, net: nn.Module, decay: float) -> None:
        self.decay = decay
        self.state = {k: v.detach().clone() for k, v in net.state_dict().items()}

    @torch.no_grad()
    def update(self, net: nn.Module) -> None:
        for k, v in net.state_dict().items():
            e = self.state[k]
            if v.dtype.is_floating_point:
                e.mul_(self.decay).add_(v.detach(), alpha=1.0 - self.decay)
            else:
                e.copy_(v)

    def load(self, state: Mapping[str, torch.Tensor]) -> None:
        self.state = {k: v.clone() for k, v in state.items()}
