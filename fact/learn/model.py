"""The Point Transformer classification network (Zhao et al. 2021) that FACT uses, in plain PyTorch.

Layout as in the reference reimplementation (qq456cvb/Point-Transformers, "Hengshuang" cls model):
input MLP -> point transformer block -> ``nblocks`` x (transition down -> point transformer block)
-> global average pool -> 3-layer head. Inputs are the aligned-frame coordinates (B, N, 3) and the
per-point features (B, N, F); the input MLP sees ``[coords, features]`` (the reference feeds xyz
and the point attributes together), standardised by buffers set from the training set.
Positions enter the position encodings and the grouping divided by ``coord_scale`` (10 m): the
reference works on unit-sphere shapes, and raw metres would swamp the features (kNN and FPS do not
depend on the scale).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from functools import cache
from typing import Literal

import pydantic
import torch
import torch.nn.functional as F
from pydantic import ConfigDict
from torch import nn

from fact.yamlfile import first_error

Head = Literal["classification", "regression"]


@dataclass(frozen=True)
class ModelConfig:
    """Hyper-parameters of the network; ``paper()`` and ``small()`` are the two presets."""

    __pydantic_config__ = ConfigDict(extra="forbid", allow_inf_nan=False)  # from_dict: known keys, finite numbers

    in_features: int = 8
    n_classes: int = 5
    head: Head = "classification"
    npoints: int = 2048  # points per sample fed to the network (the data module subsamples to this)
    nblocks: int = 4  # transition-down stages after the first (5 stages in all)
    nneighbor: int = 16
    base_channels: int = 32  # stage i has base_channels * 2**i channels
    transformer_dim: int = 256
    head_hidden: tuple[int, int] = (256, 64)
    dropout: float = 0.0
    downsample: int = 4  # FPS rate of each transition down
    coords_in_input: bool = True
    coord_scale: float = 10.0  # metres per unit of the positions seen by position encodings and grouping

    def __post_init__(self):
        object.__setattr__(self, "head_hidden", tuple(self.head_hidden))  # YAML gives lists

    @classmethod
    def paper(cls, **overrides) -> ModelConfig:
        """The paper's network: 2048 points, transformer_dim 256, 4 transition downs, k=16."""
        return cls(**overrides)

    @classmethod
    def small(cls, **overrides) -> ModelConfig:
        """A CPU-sized variant: 1024 points, transformer_dim 64, half the channel widths."""
        base = dict(npoints=1024, transformer_dim=64, base_channels=16, head_hidden=(128, 32), dropout=0.1)
        return cls(**{**base, **overrides})

    @property
    def out_dim(self) -> int:
        """Width of the network output: class logits, or one value for regression."""
        return self.n_classes if self.head == "classification" else 1

    def to_dict(self) -> dict:
        """Plain dict (lists, no tuples) for YAML and weights files."""
        d = asdict(self)
        d["head_hidden"] = list(self.head_hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        """Inverse of ``to_dict``; ValueError naming the first unknown key or value of the wrong type."""
        try:
            return _config_adapter().validate_python(d)
        except pydantic.ValidationError as exc:
            raise ValueError(first_error(exc)) from None


@cache
def _config_adapter() -> pydantic.TypeAdapter:
    return pydantic.TypeAdapter(ModelConfig)


PRESETS = {"paper": ModelConfig.paper, "small": ModelConfig.small}


@contextmanager
def denormals_flushed() -> Iterator[None]:
    """Flush subnormal floats to zero inside the block only (this thread), then turn flushing off again.

    Subnormal activations made forwards ~3.7x and later training epochs 3-4x slower on this CPU (measured while
    training the 7c0757b3a916 weights, 2026-12-15), with identical predictions. Never left on: scipy's cKDTree
    crashed the process (segfault) building a tree over a real HDL-32E scan with flushing on, and feature
    extraction runs in the same process.
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def model_config(name: str, **overrides) -> ModelConfig:
    """The preset called ``name`` ('paper' | 'small') with field overrides."""
    if name not in PRESETS:
        raise ValueError(f"unknown model preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name](**overrides)


# --- geometric helpers -------------------------------------------------------------------------


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows of x (B, N, C) at idx (B, S) or (B, S, K) -> (B, S, [K,] C)."""
    B = x.shape[0]
    flat = idx.reshape(B, -1)
    out = torch.gather(x, 1, flat[..., None].expand(-1, -1, x.shape[-1]))
    return out.reshape(*idx.shape, x.shape[-1])


def knn(query: torch.Tensor, points: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (B, M, k) of the k nearest points (B, N, 3) of each query (B, M, 3), nearest first."""
    d = torch.cdist(query, points, compute_mode="donot_use_mm_for_euclid_dist")
    return d.topk(min(k, points.shape[1]), dim=-1, largest=False, sorted=True).indices


@torch.no_grad()
def farthest_point_sample(xyz: torch.Tensor, n: int) -> torch.Tensor:
    """Indices (B, n) of a farthest point sampling of xyz (B, N, 3).

    Starts from the point farthest from the centroid (not a random one), so the choice is
    deterministic and follows the points under any permutation of the input.
    """
    B, N, _ = xyz.shape
    n = min(n, N)
    batch = torch.arange(B, device=xyz.device)
    idx = torch.empty(B, n, dtype=torch.long, device=xyz.device)
    farthest = ((xyz - xyz.mean(1, keepdim=True)) ** 2).sum(-1).argmax(-1)
    dist = torch.full((B, N), math.inf, device=xyz.device, dtype=xyz.dtype)
    for i in range(n):
        idx[:, i] = farthest
        d = ((xyz - xyz[batch, farthest][:, None]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        farthest = dist.argmax(-1)
    return idx


# --- blocks ------------------------------------------------------------------------------------


def mlp2(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    """Linear -> ReLU -> Linear."""
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.ReLU(), nn.Linear(d_hidden, d_out))


class PointTransformerBlock(nn.Module):
    """Linear -> vector self-attention over the k nearest neighbours -> linear, with a residual."""

    def __init__(self, channels: int, dim: int, k: int):
        super().__init__()
        self.k = k
        self.fc_in = nn.Linear(channels, dim)
        self.fc_out = nn.Linear(dim, channels)
        self.phi = nn.Linear(dim, dim, bias=False)  # query
        self.psi = nn.Linear(dim, dim, bias=False)  # key
        self.alpha = nn.Linear(dim, dim, bias=False)  # value
        self.theta = mlp2(3, dim, dim)  # position encoding delta
        self.gamma = mlp2(dim, dim, dim)  # attention weights from q - k + delta

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
        """New features (B, N, C) of points xyz (B, N, 3) with features feats (B, N, C)."""
        idx = knn(xyz, xyz, self.k)
        x = self.fc_in(feats)
        delta = self.theta(xyz[:, :, None] - gather(xyz, idx))  # B N K D
        q, key, v = self.phi(x), gather(self.psi(x), idx), gather(self.alpha(x), idx)
        attn = self.gamma(q[:, :, None] - key + delta)
        attn = F.softmax(attn / math.sqrt(attn.shape[-1]), dim=-2)  # over neighbours, per channel
        y = (attn * (v + delta)).sum(dim=2)
        return self.fc_out(y) + feats


class TransitionDown(nn.Module):
    """FPS to 1/rate of the points, kNN grouping from the input points, (linear, BN, ReLU) x 2, max-pool."""

    def __init__(self, c_in: int, c_out: int, k: int, rate: int):
        super().__init__()
        self.k, self.rate = k, rate
        self.lin1, self.bn1 = nn.Linear(c_in + 3, c_out), nn.BatchNorm1d(c_out)
        self.lin2, self.bn2 = nn.Linear(c_out, c_out), nn.BatchNorm1d(c_out)

    @staticmethod
    def _bn_relu(bn: nn.BatchNorm1d, x: torch.Tensor) -> torch.Tensor:
        return F.relu(bn(x.reshape(-1, x.shape[-1])).reshape(x.shape))

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Sampled points (B, S, 3) and their pooled features (B, S, c_out)."""
        new_xyz = gather(xyz, farthest_point_sample(xyz, max(1, xyz.shape[1] // self.rate)))
        idx = knn(new_xyz, xyz, self.k)
        grouped = torch.cat([gather(xyz, idx) - new_xyz[:, :, None], gather(feats, idx)], dim=-1)
        x = self._bn_relu(self.bn1, self.lin1(grouped))
        x = self._bn_relu(self.bn2, self.lin2(x))
        return new_xyz, x.max(dim=2).values


class PointTransformerNet(nn.Module):
    """FACT's classifier: logits (B, n_classes), or epsilon in metres (B,) with the regression head."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = c = config
        d_in = c.in_features + (3 if c.coords_in_input else 0)
        self.register_buffer("input_mean", torch.zeros(d_in))
        self.register_buffer("input_std", torch.ones(d_in))
        self.fc_in = mlp2(d_in, c.base_channels, c.base_channels)
        self.block0 = PointTransformerBlock(c.base_channels, c.transformer_dim, c.nneighbor)
        widths = [c.base_channels * 2**i for i in range(c.nblocks + 1)]
        self.downs = nn.ModuleList(
            TransitionDown(w_in, w_out, c.nneighbor, c.downsample) for w_in, w_out in zip(widths, widths[1:])
        )
        self.blocks = nn.ModuleList(PointTransformerBlock(w, c.transformer_dim, c.nneighbor) for w in widths[1:])
        h1, h2 = c.head_hidden
        self.head = nn.Sequential(
            nn.Linear(widths[-1], h1),
            nn.ReLU(),
            nn.Dropout(c.dropout),
            nn.Linear(h1, h2),
            nn.ReLU(),
            nn.Dropout(c.dropout),
            nn.Linear(h2, c.out_dim),
        )

    def set_input_stats(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Standardisation of the input vector [coords, features] (from training-set statistics)."""
        self.input_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.input_std.copy_(torch.as_tensor(std, dtype=torch.float32).clamp_min(1e-6))

    def forward(self, coords: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """Class logits (B, n_classes) or, for the regression head, softplus output (B,)."""
        x = torch.cat([coords, features], dim=-1) if self.config.coords_in_input else features
        x = (x - self.input_mean) / self.input_std
        xyz = coords / self.config.coord_scale
        h = self.block0(xyz, self.fc_in(x))
        for down, block in zip(self.downs, self.blocks):
            xyz, h = down(xyz, h)
            h = block(xyz, h)
        out = self.head(h.mean(dim=1))
        return F.softplus(out[:, 0]) if self.config.head == "regression" else out


def build_model(config: ModelConfig) -> PointTransformerNet:
    """The network for a config."""
    return PointTransformerNet(config)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


@torch.no_grad()
def predict_proba(model: PointTransformerNet, coords: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """Class probabilities (B, n_classes) in eval mode; the regression head has none (ValueError)."""
    if model.config.head != "classification":
        raise ValueError("predict_proba needs a classification head; this model regresses epsilon")
    was_training = model.training
    model.eval()
    try:
        return F.softmax(model(coords, features), dim=-1)
    finally:
        model.train(was_training)


__all__ = [
    "ModelConfig",
    "PointTransformerNet",
    "build_model",
    "count_parameters",
    "farthest_point_sample",
    "gather",
    "knn",
    "model_config",
    "predict_proba",
]
