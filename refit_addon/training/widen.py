"""A trained editing model made twice as wide, computing the same function (Net2WiderNet).

Training the wider configuration (``DenoiserConfig.wide()``) from scratch takes a day or more
on the CPU (model card, "A larger configuration"); widening the shipped model lets it start
where the shipped one is and use the extra width from there (Chen, Goodfellow and Shlens,
"Net2Net", ICLR 2016). Every unit of the residual stream, of each feed-forward layer and of
each embedding MLP is copied once, each attention head too (head width stays 32), and a layer
that reads copied units takes half of each weight, so the sum is the original's. A LayerNorm
over a stream of copies sees the same mean and spread. The sinusoid a step or progress
embedding starts from has twice the frequencies at twice the width; the original's are every
other one of them, and the new ones start unread. Small noise (``noise`` x each tensor's
spread) breaks the symmetry between a unit and its copy, as dropout does once training goes on.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from ..core.model import BodyPartCoordinator, Dense, DenoiserConfig, MotionDenoiser


def _dense(small: Dense, big: Dense, rows: np.ndarray, cols: np.ndarray, scale: float = 1.0) -> None:
    """big.weight[i, o] = small.weight[rows[i], cols[o]] * scale (0 where rows[i] < 0); scale
    0.5 for a layer that reads copied units."""
    w = small.weight.detach()[np.maximum(rows, 0)][:, cols] * scale
    w[torch.from_numpy(rows < 0)] = 0.0
    big.weight.data.copy_(w)
    big.bias.data.copy_(small.bias.detach()[cols])


def _norm(small: torch.nn.LayerNorm, big: torch.nn.LayerNorm, copy: np.ndarray) -> None:
    big.weight.data.copy_(small.weight.detach()[copy])
    big.bias.data.copy_(small.bias.detach()[copy])


HALF = 0.5   # a layer reading [x, x] takes half of each weight


class _Maps:
    """Index maps from the wide model's units to the small one's (twice the width)."""

    def __init__(self, small: DenoiserConfig):
        d, f = small.d_model, small.ffn
        self.d = np.arange(2 * d) % d                   # residual stream: [x, x]
        self.ffn = np.arange(2 * f) % f
        wide = np.arange(6 * d)                         # q, k, v of 2x the heads: each head twice
        self.qkv = (wide // (2 * d)) * d + (wide % (2 * d)) % d
        half = d // 2                                   # sinusoid: cos then sin of d/2 frequencies
        self.sinusoid = np.full(2 * d, -1)              # the wide code has 2x them: the small's are the even ones
        for m in range(d):
            k, part = m % half, m // half
            self.sinusoid[part * d + 2 * k] = m


def _widen_scalar_embedding(small, big, maps: _Maps) -> None:
    _dense(small.mlp[0], big.mlp[0], maps.sinusoid, maps.d)
    _dense(small.mlp[2], big.mlp[2], maps.d, maps.d, HALF)


def _widen_backbone(small, big, maps: _Maps) -> None:
    big.pos.data.copy_(small.pos.detach()[..., maps.d])
    for s, b in zip(small.blocks, big.blocks):
        _norm(s.norm1, b.norm1, maps.d)
        _dense(s.qkv, b.qkv, maps.d, maps.qkv, HALF)
        _dense(s.proj, b.proj, maps.d, maps.d, HALF)
        _norm(s.norm2, b.norm2, maps.d)
        _dense(s.ffn_in, b.ffn_in, maps.d, maps.ffn, HALF)
        _dense(s.ffn_out, b.ffn_out, maps.ffn, maps.d, HALF)
    _norm(small.norm, big.norm, maps.d)


def wider_config(config: DenoiserConfig) -> DenoiserConfig:
    return replace(config, d_model=2 * config.d_model, n_heads=2 * config.n_heads, ffn=2 * config.ffn)


def _noised(module: torch.nn.Module, noise: float, seed: int) -> None:
    generator = torch.Generator().manual_seed(seed)
    for p in module.parameters():
        if noise > 0 and p.numel() > 1:
            p.add_(torch.randn(p.shape, generator=generator) * noise * float(p.std()))


def _widen_shared(small, big, maps: _Maps) -> None:
    """What the denoiser and the coordinator both have: motion input, step embedding, backbone."""
    _dense(small.motion_in, big.motion_in, np.arange(small.config.n_features), maps.d)
    _widen_scalar_embedding(small.step_emb, big.step_emb, maps)
    _widen_backbone(small.backbone, big.backbone, maps)


@torch.no_grad()
def widen_denoiser(small: MotionDenoiser, noise: float = 0.0, seed: int = 0) -> MotionDenoiser:
    maps = _Maps(small.config)
    big = MotionDenoiser(wider_config(small.config))
    _widen_shared(small, big, maps)
    features = np.arange(small.config.n_features)
    _dense(small.source_in, big.source_in, features, maps.d)
    _dense(small.text_in, big.text_in, np.arange(small.config.text_dim), maps.d)
    big.text_mean.copy_(small.text_mean)
    big.text_std.copy_(small.text_std)
    _widen_scalar_embedding(small.progress_emb, big.progress_emb, maps)
    _dense(small.out, big.out, maps.d, features, HALF)
    _noised(big, noise, seed)
    return big


@torch.no_grad()
def widen_coordinator(small: BodyPartCoordinator, noise: float = 0.0, seed: int = 1) -> BodyPartCoordinator:
    maps = _Maps(small.config)
    big = BodyPartCoordinator(wider_config(small.config))
    _widen_shared(small, big, maps)
    _dense(small.head[0], big.head[0], maps.d, maps.d, HALF)
    _dense(small.head[2], big.head[2], maps.d, np.arange(1), HALF)
    _noised(big, noise, seed)
    return big
