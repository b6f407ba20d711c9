"""Multi-head attention with rotary 3D relative position encoding and key padding masks.

Rotary encoding (RoPE) in 3D: within each head, the largest multiple of 6 channels is split into
three equal thirds rotated by the x, y and z coordinate respectively (pairs of channels rotate by
angle = frequency * coordinate); leftover channels (e.g. 3 of 15 at embedding 120 / 8 heads)
carry content only. Because q_i . k_j then depends on positions only through p_i - p_j, attention
is invariant to shifting every query and key point by the same vector. Each head gets its own
frequency band so the heads together cover coarse to fine scales. Positions are expected in
workspace-normalised units ([-1, 1] spans the box).
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F


class Rotary3D(nn.Module):
    """cos/sin tables for 3D RoPE: positions (B, N, 3) -> (B, H, N, pairs) each."""

    def __init__(self, num_heads: int, head_dim: int, min_freq: float = 1.0, max_freq: float = 64.0):
        super().__init__()
        self.rotated = head_dim // 6 * 6   # channels that rotate; the rest pass through
        pairs_per_axis = self.rotated // 6
        total = max(num_heads * pairs_per_axis, 1)
        freqs = torch.logspace(math.log10(min_freq), math.log10(max_freq), total)
        # head h gets frequencies h, h + H, h + 2H, ...: every head spans coarse to fine
        self.register_buffer("freqs", freqs.reshape(pairs_per_axis, num_heads).T.contiguous(), persistent=False)

    def forward(self, pos: torch.Tensor):
        angles = pos[:, None, :, :, None] * self.freqs[None, :, None, None, :]  # (B, H, N, 3, P)
        angles = angles.flatten(-2)                                                # (B, H, N, 3P)
        return angles.cos(), angles.sin()

    def rotate(self, x: torch.Tensor, cos_sin) -> torch.Tensor:
        """x (B, H, N, head_dim): rotate channel pairs (2i, 2i+1) of the first `rotated` channels."""
        if self.rotated == 0:
            return x
        cos, sin = cos_sin
        rot, rest = x[..., :self.rotated], x[..., self.rotated:]
        even, odd = rot[..., 0::2], rot[..., 1::2]
        rot = torch.stack([even * cos - odd * sin, even * sin + odd * cos], dim=-1).flatten(-2)
        return torch.cat([rot, rest], dim=-1)


class MultiHeadAttention(nn.Module):
    """Multi-head attention; queries and keys carry 3D points for the rotary encoding.

    query (B, Nq, D), context (B, Nk, D), query_pos (B, Nq, 3), context_pos (B, Nk, 3),
    key_mask (B, Nk) bool (True = valid). Invalid keys receive zero attention weight; a query
    with no valid key at all gets an all-zero output (not NaN). Returns (B, Nq, D).
    """

    def __init__(self, dim: int, num_heads: int):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"embedding {dim} is not divisible by {num_heads} heads")
        self.num_heads, self.head_dim = num_heads, dim // num_heads
        self.q, self.k, self.v, self.out = (nn.Linear(dim, dim) for _ in range(4))
        self.rotary = Rotary3D(num_heads, self.head_dim)

    def _heads(self, x):
        B, N, _ = x.shape
        return x.view(B, N, self.num_heads, self.head_dim).transpose(1, 2)

    def forward(self, query, context, query_pos, context_pos, key_mask=None):
        q = self.rotary.rotate(self._heads(self.q(query)), self.rotary(query_pos))
        k = self.rotary.rotate(self._heads(self.k(context)), self.rotary(context_pos))
        v = self._heads(self.v(context))
        attn_mask, has_key = None, None
        if key_mask is not None:
            has_key = key_mask.any(-1)                                   # (B,)
            attn_mask = (key_mask | ~has_key[:, None])[:, None, None, :]  # empty rows: attend, then zero
        x = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask)
        x = self.out(x.transpose(1, 2).flatten(2))
        if has_key is not None:
            x = x * has_key[:, None, None].to(x.dtype)
        return x


class AdaptiveLayerNorm(nn.Module):
    """LayerNorm whose scale and shift come from a conditioning vector (identity-initialised).

    x (B, N, D), cond (B, D) or None (then a plain learned LayerNorm)."""

    def __init__(self, dim: int, conditioned: bool):
        super().__init__()
        self.norm = nn.LayerNorm(dim, elementwise_affine=not conditioned)
        self.modulation = None
        if conditioned:
            self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 2 * dim))
            nn.init.zeros_(self.modulation[1].weight)
            nn.init.zeros_(self.modulation[1].bias)

    def forward(self, x, cond=None):
        x = self.norm(x)
        if self.modulation is None:
            return x
        scale, shift = self.modulation(cond)[:, None].chunk(2, dim=-1)
        return x * (1 + scale) + shift


class AttentionLayer(nn.Module):
    """Pre-norm block: x + attn(norm(x), context) then x + FFN(norm(x)); FFN hidden = embedding.

    Self-attention when called with context = x. With `conditioned`, the norms are adaptive
    (timestep + history conditioning of the diffusion head)."""

    def __init__(self, dim: int, num_heads: int, conditioned: bool = False):
        super().__init__()
        self.norm1 = AdaptiveLayerNorm(dim, conditioned)
        self.attn = MultiHeadAttention(dim, num_heads)
        self.norm2 = AdaptiveLayerNorm(dim, conditioned)
        self.ffn = nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, dim))

    def forward(self, x, x_pos, context, context_pos, key_mask=None, cond=None, self_attention=False):
        h = self.norm1(x, cond)
        if self_attention:
            x = x + self.attn(h, h, x_pos, x_pos, key_mask)
        else:
            x = x + self.attn(h, context, x_pos, context_pos, key_mask)
        return x + self.ffn(self.norm2(x, cond))
