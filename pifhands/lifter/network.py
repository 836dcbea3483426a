"""The lifting networks: a residual graph network over the skeleton's bones, and a residual MLP control.

Graph convolution (`GraphConv`): out = (Â + E) (X W ⊙ M) + b with Â the normalised adjacency of
the bones (with self loops), W shared by all joints, M (K, C_out) a per-joint modulation (each
joint its own weighting of the shared features) and E a learnable, symmetric adjacency offset
(starting at 0; it lets joints that no bone joins, such as two fingertips, exchange information).
Either can be switched off (`per_joint`, `learn_adjacency`); with both off it is a plain
shared-weight graph convolution. `joint_weights` gives every joint a weight matrix of its own
(W (K, C_in, C_out), no sharing; the modulation is then redundant and not used). `refine` adds a
final fully connected layer from all joints' last features to a correction of the output (it
starts at zero, so the network starts as the plain graph network).

Inside, the activations are held joints first, (K, N, C): each product is one matrix product.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
import torch
from torch import nn

from pifhands.errors import UserError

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
    joint_weights: bool = False    # graph: a weight matrix per joint instead of a shared one (added later: False)
    refine: bool = False           # graph: a final fully connected correction from all joints' features

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "LifterConfig":
        """Settings missing from an older file take the values it was trained with (`SETTINGS_BEFORE`)."""
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise UserError(f"lifter network settings {', '.join(unknown)} are unknown to this pifhands "
                            f"(a file from a newer version?)")
        return cls(**{**SETTINGS_BEFORE, **data})


#: settings added after the first lifter files, with the value those files were trained with
SETTINGS_BEFORE = {"joint_weights": False, "refine": False}


class GraphConv(nn.Module):
    def __init__(self, a_hat: torch.Tensor, c_in: int, c_out: int, per_joint: bool, learn_adjacency: bool,
                 joint_weights: bool = False):
        super().__init__()
        k = a_hat.shape[0]
        self.register_buffer("a_hat", a_hat)
        if joint_weights:  # one (C_in, C_out) matrix per joint, each initialised as the shared one would be
            self.weight = nn.Parameter(torch.empty(k, c_in, c_out))
            for w in self.weight.data:
                nn.init.xavier_uniform_(w)
        else:
            self.weight = nn.Parameter(torch.empty(c_in, c_out))
            nn.init.xavier_uniform_(self.weight)
        self.modulation = nn.Parameter(torch.ones(k, c_out)) if per_joint and not joint_weights else None
        self.offset = nn.Parameter(torch.zeros(k, k)) if learn_adjacency else None
        self.bias = nn.Parameter(torch.zeros(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(K, N, C_in) -> (K, N, C_out), joints first: both products are single matrix products
        ((K N, C_in) x (C_in, C_out), then (K, K) x (K, N C_out)), with no permutation of the batch."""
        k, n, _ = x.shape
        h = torch.bmm(x, self.weight) if self.weight.dim() == 3 else x @ self.weight
        if self.modulation is not None:
            h = h * self.modulation[:, None, :]
        a = self.a_hat
        if self.offset is not None:
            a = a + 0.5 * (self.offset + self.offset.T)
        return (a @ h.reshape(k, -1)).reshape(k, n, -1) + self.bias


class _GraphBlock(nn.Module):
    def __init__(self, a_hat: torch.Tensor, c: int, cfg: LifterConfig):
        super().__init__()
        self.g1 = GraphConv(a_hat, c, c, cfg.per_joint, cfg.learn_adjacency, cfg.joint_weights)
        self.g2 = GraphConv(a_hat, c, c, cfg.per_joint, cfg.learn_adjacency, cfg.joint_weights)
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
        k = a.shape[0]
        self.inp = GraphConv(a, N_FEATURES, cfg.hidden, cfg.per_joint, cfg.learn_adjacency, cfg.joint_weights)
        self.n0 = nn.LayerNorm(cfg.hidden)
        self.blocks = nn.ModuleList(_GraphBlock(a, cfg.hidden, cfg) for _ in range(cfg.blocks))
        self.out = GraphConv(a, cfg.hidden, 3, cfg.per_joint, cfg.learn_adjacency, cfg.joint_weights)
        self.refine = nn.Linear(k * cfg.hidden, k * 3) if cfg.refine else None
        if self.refine is not None:
            nn.init.zeros_(self.refine.weight)
            nn.init.zeros_(self.refine.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.n0(self.inp(x.transpose(0, 1).contiguous())))  # joints first inside
        for b in self.blocks:
            h = b(h)
        out = self.out(h).transpose(0, 1)
        if self.refine is not None:
            n = x.shape[0]
            out = out + self.refine(h.transpose(0, 1).reshape(n, -1)).reshape(n, -1, 3)
        return out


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
