"""The lifting networks: a residual graph network over the skeleton's bones, and a residual MLP control.

Graph convolution (`GraphConv`): out = (Â + E) (X W ⊙ M) + b with Â the normalised adjacency of
the bones (with self loops), W shared by all joints, M (K, C_out) a per-joint modulation (each
joint its own weighting of the shared features) and E a learnable, symmetric adjacency offset
(starting at 0; it lets joints that no bone joins, such as two fingertips, exchange information).
Either can be switched off (`per_joint`, `learn_adjacency`); with both off it is a plain
shared-weight graph convolution.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

N_FEATURES = 4


@dataclass(frozen=True)
class LifterConfig:
    """Architecture of a lifter network."""

    kind: str = "graph"            # "graph" or "mlp"
    hidden: int = 128              # graph: channels per joint; mlp: width is hidden * 8
    blocks: int = 4
    dropout: float = 0.0
    per_joint: bool = True
    learn_adjacency: bool = True

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "LifterConfig":
        return cls(**data)


class GraphConv(nn.Module):
    def __init__(self, a_hat: torch.Tensor, c_in: int, c_out: int, per_joint: bool, learn_adjacency: bool):
        super().__init__()
        k = a_hat.shape[0]
        self.register_buffer("a_hat", a_hat)
        self.weight = nn.Parameter(torch.empty(c_in, c_out))
        nn.init.xavier_uniform_(self.weight)
        self.modulation = nn.Parameter(torch.ones(k, c_out)) if per_joint else None
        self.offset = nn.Parameter(torch.zeros(k, k)) if learn_adjacency else None
        self.bias = nn.Parameter(torch.zeros(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (N, K, C_in) -> (N, K, C_out)
        h = x @ self.weight
        if self.modulation is not None:
            h = h * self.modulation
        a = self.a_hat
        if self.offset is not None:
            a = a + 0.5 * (self.offset + self.offset.T)
        return torch.einsum("ij,njc->nic", a, h) + self.bias


class _GraphBlock(nn.Module):
    def __init__(self, a_hat: torch.Tensor, c: int, cfg: LifterConfig):
        super().__init__()
        self.g1 = GraphConv(a_hat, c, c, cfg.per_joint, cfg.learn_adjacency)
        self.g2 = GraphConv(a_hat, c, c, cfg.per_joint, cfg.learn_adjacency)
        self.n1 = nn.LayerNorm(c)
        self.n2 = nn.LayerNorm(c)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.drop(torch.relu(self.n1(self.g1(x))))
        h = self.drop(torch.relu(self.n2(self.g2(h))))
        return x + h


class GraphLifter(nn.Module):
    """(N, K, 4) features -> (N, K, 3) root-relative joints over the reference bone."""

    def __init__(self, a_hat: np.ndarray, cfg: LifterConfig):
        super().__init__()
        a = torch.as_tensor(a_hat, dtype=torch.float32)
        self.inp = GraphConv(a, N_FEATURES, cfg.hidden, cfg.per_joint, cfg.learn_adjacency)
        self.n0 = nn.LayerNorm(cfg.hidden)
        self.blocks = nn.ModuleList(_GraphBlock(a, cfg.hidden, cfg) for _ in range(cfg.blocks))
        self.out = GraphConv(a, cfg.hidden, 3, cfg.per_joint, cfg.learn_adjacency)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.n0(self.inp(x)))
        for b in self.blocks:
            h = b(h)
        return self.out(h)


class _MLPBlock(nn.Module):
    def __init__(self, width: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(width, width), nn.LayerNorm(width), nn.ReLU(), nn.Dropout(dropout),
                                 nn.Linear(width, width), nn.LayerNorm(width), nn.ReLU(), nn.Dropout(dropout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.net(x)


class MLPLifter(nn.Module):
    """The control: all joints flattened through residual fully connected blocks."""

    def __init__(self, k: int, cfg: LifterConfig):
        super().__init__()
        width = cfg.hidden * 8
        self.k = k
        self.inp = nn.Sequential(nn.Linear(k * N_FEATURES, width), nn.LayerNorm(width), nn.ReLU())
        self.blocks = nn.Sequential(*[_MLPBlock(width, cfg.dropout) for _ in range(max(1, cfg.blocks // 2))])
        self.out = nn.Linear(width, k * 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = x.shape[0]
        return self.out(self.blocks(self.inp(x.reshape(n, -1)))).reshape(n, self.k, 3)


def create_lifter(cfg: LifterConfig, a_hat: np.ndarray) -> nn.Module:
    if cfg.kind == "graph":
        return GraphLifter(a_hat, cfg)
    if cfg.kind == "mlp":
        return MLPLifter(len(a_hat), cfg)
    raise ValueError(f"unknown lifter kind {cfg.kind!r} (graph or mlp)")
