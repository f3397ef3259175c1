"""DiT backbone shared by the three flows: adaLN-Zero blocks with self-attention, cross-attention
to the observation tokens and an MLP.

Sparse sites are kept as a padded batch: coordinates (B, N, 3) int64, features (B, N, C) and a
validity mask (B, N) bool. Self-attention is *serialized window attention*: the sites of each
batch element are sorted along a z-order (Morton) curve once, cut into contiguous windows of
``window`` tokens, and every other block shifts the windows by half a window so information
crosses window borders. Cost grows linearly with N. ``window = 0`` gives full attention (the dense
stage-1 grid).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


# -- serialization --------------------------------------------------------------------------
def morton_code(coords: torch.Tensor, bits: int = 10) -> torch.Tensor:
    """(..., 3) int64 voxel coordinates in [0, 2^bits) -> (...,) int64 z-order codes."""
    c = coords.long()
    code = torch.zeros(c.shape[:-1], dtype=torch.long, device=c.device)
    for b in range(bits):
        for axis in range(3):
            code |= ((c[..., axis] >> b) & 1) << (3 * b + axis)
    return code


def serialization_order(coords: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, N) permutation sorting each batch element's valid sites by Morton code, padding last."""
    code = morton_code(coords)  # (B, N)
    code = torch.where(mask, code, torch.full_like(code, torch.iinfo(torch.long).max))
    return torch.argsort(code, dim=1, stable=True)


def gather_tokens(x: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
    """x (B, N, ...) reordered along N by order (B, N)."""
    idx = order.reshape(*order.shape, *([1] * (x.dim() - 2))).expand(*order.shape, *x.shape[2:])
    return torch.gather(x, 1, idx)


def scatter_tokens(x: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`gather_tokens`."""
    out = torch.empty_like(x)
    idx = order.reshape(*order.shape, *([1] * (x.dim() - 2))).expand_as(x)
    return out.scatter_(1, idx, x)


# -- embeddings -----------------------------------------------------------------------------
def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """(B,) times in [0, 1] -> (B, dim) sinusoidal features of 1000 t (DiT)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device) / half)
    args = 1000.0 * t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


def sincos_3d(coords: torch.Tensor, dim: int, resolution: int) -> torch.Tensor:
    """(B, N, 3) voxel coordinates -> (B, N, dim) fixed sin-cos position features."""
    per = (dim // 6) * 2
    half = per // 2
    freqs = (
        torch.exp(
            -math.log(resolution * 4.0) * torch.arange(half, device=coords.device) / max(half, 1)
        )
        * math.pi
    )
    feats = []
    for axis in range(3):
        a = coords[..., axis : axis + 1].float() * freqs  # (B, N, half)
        feats += [torch.sin(a), torch.cos(a)]
    out = torch.cat(feats, dim=-1)
    return F.pad(out, (0, dim - out.shape[-1]))


class TimestepEmbedder(nn.Module):
    """(B,) t -> (B, width) conditioning vector of the adaLN modulation."""

    def __init__(self, width: int, freq_dim: int = 256):
        super().__init__()
        self.freq_dim = freq_dim
        self.mlp = nn.Sequential(nn.Linear(freq_dim, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        return self.mlp(timestep_embedding(t, self.freq_dim))  # (B, D)


# -- attention ------------------------------------------------------------------------------
class SelfAttention(nn.Module):
    """Multi-head self-attention, full or over serialized windows."""

    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)

    def _attend(self, x: torch.Tensor, key_mask: torch.Tensor | None) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        attn_mask = None if key_mask is None else key_mask[:, None, None, :]  # (b, 1, 1, n)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask)  # (b, H, n, d/H)
        return self.proj(y.transpose(1, 2).reshape(b, n, d))  # (b, n, D)

    def forward(
        self, x: torch.Tensor, mask: torch.Tensor | None, window: int = 0, shift: int = 0
    ) -> torch.Tensor:
        """x (B, N, D) in serialized order, mask (B, N) bool valid sites (None = all)."""
        b, n, d = x.shape
        if window <= 0 or window >= n:
            return self._attend(x, mask)
        if mask is None:
            mask = torch.ones(b, n, dtype=torch.bool, device=x.device)
        # pad `shift` tokens at the front and the rest at the back to whole windows
        n_win = math.ceil((n + shift) / window)
        pad_back = n_win * window - n - shift
        xp = F.pad(x, (0, 0, shift, pad_back))  # (B, n_win * W, D)
        mp = F.pad(mask, (shift, pad_back), value=False)  # (B, n_win * W)
        xw = xp.reshape(b * n_win, window, d)  # (B * n_win, W, D)
        mw = mp.reshape(b * n_win, window)
        # a window of padding only would give softmax over nothing (NaN): let it see its first
        # slot; its outputs are padding and are discarded below
        empty = ~mw.any(dim=1)
        mw = mw.clone()
        mw[empty, 0] = True
        y = self._attend(xw, mw).reshape(b, n_win * window, d)
        return y[:, shift : shift + n]  # (B, N, D)


class CrossAttention(nn.Module):
    """Queries from the voxel tokens, keys and values from the observation tokens."""

    def __init__(self, width: int, context_width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(width, width)
        self.kv = nn.Linear(context_width, 2 * width)
        self.proj = nn.Linear(width, width)

    def keys_values(self, context: torch.Tensor) -> torch.Tensor:
        """(B, T, Dc) -> (2, B, H, T, D/H): independent of x and t, so the sampler computes it
        once per observation, not once per ODE step."""
        b, t, _ = context.shape
        h, d = self.heads, self.q.out_features
        return self.kv(context).reshape(b, t, 2, h, d // h).permute(2, 0, 3, 1, 4)

    def forward(self, x: torch.Tensor, kv: torch.Tensor) -> torch.Tensor:
        """x (B, N, D) queries, kv (2, B, H, T, D/H) from :meth:`keys_values`."""
        b, n, d = x.shape
        h = self.heads
        q = self.q(x).reshape(b, n, h, d // h).transpose(1, 2)  # (B, H, N, d/H)
        k, v = kv[0], kv[1]  # (B, H, T, d/H)
        y = F.scaled_dot_product_attention(q, k, v)  # (B, H, N, d/H)
        return self.proj(y.transpose(1, 2).reshape(b, n, d))  # (B, N, D)


class DiTBlock(nn.Module):
    """adaLN-Zero block: x += gate * SelfAttn(mod(LN x)); x += CrossAttn(LN x);
    x += gate * MLP(mod(LN x)). The modulation is zero-initialised so every block starts as the
    identity (DiT), which keeps a deep stack trainable from scratch."""

    def __init__(
        self,
        width: int,
        heads: int,
        mlp_ratio: float,
        context_width: int,
        window: int = 0,
        shift: int = 0,
    ):
        super().__init__()
        self.window, self.shift = window, shift
        self.norm1 = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.attn = SelfAttention(width, heads)
        self.norm2 = nn.LayerNorm(width, eps=1e-6)
        self.cross = CrossAttention(width, context_width, heads)
        self.norm3 = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        hidden = int(width * mlp_ratio)
        self.mlp = nn.Sequential(
            nn.Linear(width, hidden), nn.GELU(approximate="tanh"), nn.Linear(hidden, width)
        )
        self.adaLN = nn.Sequential(nn.SiLU(), nn.Linear(width, 6 * width))
        nn.init.zeros_(self.adaLN[1].weight)  # adaLN-Zero: the block starts as the identity
        nn.init.zeros_(self.adaLN[1].bias)

    def forward(
        self, x: torch.Tensor, c: torch.Tensor, kv: torch.Tensor, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """x (B, N, D) serialized tokens, c (B, D) time embedding, kv: this block's
        cross-attention keys/values of the observation (see CrossAttention.keys_values)."""
        s1, sc1, g1, s2, sc2, g2 = self.adaLN(c)[:, None].chunk(6, dim=-1)  # 6 x (B, 1, D)
        h = self.norm1(x) * (1 + sc1) + s1  # (B, N, D)
        x = x + g1 * self.attn(h, mask, self.window, self.shift)  # (B, N, D)
        x = x + self.cross(self.norm2(x), kv)  # (B, N, D)
        h = self.norm3(x) * (1 + sc2) + s2
        x = x + g2 * self.mlp(h)  # (B, N, D)
        if mask is not None:
            x = x * mask[..., None].to(x.dtype)  # padding stays exactly zero
        return x


class FinalLayer(nn.Module):
    """adaLN-modulated LayerNorm + zero-initialised linear head (the flow starts at v = 0)."""

    def __init__(self, width: int, out_channels: int):
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.adaLN = nn.Sequential(nn.SiLU(), nn.Linear(width, 2 * width))
        self.linear = nn.Linear(width, out_channels)
        for lin in (self.adaLN[1], self.linear):
            nn.init.zeros_(lin.weight)
            nn.init.zeros_(lin.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift, scale = self.adaLN(c)[:, None].chunk(2, dim=-1)  # (B, 1, D) each
        return self.linear(self.norm(x) * (1 + scale) + shift)  # (B, N, C_out)


class Backbone(nn.Module):
    """A stack of DiT blocks with depth-guided feature injection before every block.

    Args:
        width, depth, heads, mlp_ratio: transformer size.
        context_width: width of the observation tokens.
        window: serialized window (0 = full attention); odd blocks are shifted by window / 2.
        injector: optional :class:`~coda_model.flows.feature_matching.FeatureInjector` with one
            projection per block.
    """

    def __init__(
        self,
        width: int,
        depth: int,
        heads: int,
        mlp_ratio: float,
        context_width: int,
        window: int = 0,
    ):
        super().__init__()
        self.blocks = nn.ModuleList(
            DiTBlock(
                width,
                heads,
                mlp_ratio,
                context_width,
                window,
                shift=(window // 2 if (window and i % 2) else 0),
            )
            for i in range(depth)
        )

    def keys_values(self, context: torch.Tensor) -> list[torch.Tensor]:
        """Per-block cross-attention keys/values of the context (B, T, Dc)."""
        return [block.cross.keys_values(context) for block in self.blocks]

    def forward(
        self,
        x: torch.Tensor,
        c: torch.Tensor,
        kv: list[torch.Tensor],
        mask: torch.Tensor | None = None,
        matched: torch.Tensor | None = None,
        injector: nn.Module | None = None,
    ) -> torch.Tensor:
        """x (B, N, D), c (B, D), kv from :meth:`keys_values`, matched (B, N, Cm) or None."""
        for i, block in enumerate(self.blocks):
            if injector is not None and matched is not None:
                x = injector(i, x, matched)  # (B, N, D): adds only to matched tokens
            x = block(x, c, kv[i], mask)  # (B, N, D)
        return x
