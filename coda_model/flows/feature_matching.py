"""Depth-guided feature matching: pixel features go to the voxel that contains their 3D point.

A learned projection reduces each pixel's feature; every pixel with a valid depth is assigned to
the voxel containing its world point P(u) (normalised to B = [-0.5, 0.5]^3); features are averaged
per voxel; points outside B or in voxels that are not tokens of the current stage are dropped.
Before every transformer block a block-specific projection maps the averages to the token width
and adds them to the matched tokens only (projections have no bias, and unmatched tokens receive
an exact zero).
"""

from __future__ import annotations

import copy
import itertools

import torch
from torch import nn


def voxel_of_points(points: torch.Tensor, resolution: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Voxel containing each point.

    Args:
        points: (B, P, 3) float, coordinates normalised to B, in [-0.5, 0.5]^3.
        resolution: R, voxels per axis over B.

    Returns:
        ijk: (B, P, 3) int64 voxel indices (garbage where not inside);
        inside: (B, P) bool, the point lies in B.
    """
    inside = ((points >= -0.5) & (points <= 0.5)).all(dim=-1)
    ijk = torch.floor((points + 0.5) * resolution).long().clamp(0, resolution - 1)
    return ijk, inside


def site_lookup(coords: torch.Tensor, mask: torch.Tensor, resolution: int) -> torch.Tensor:
    """(B, R^3) int64 table: token index of each voxel, -1 where the voxel is not a token.

    Args:
        coords: (B, N, 3) int64 voxel coordinates of the tokens.
        mask: (B, N) bool valid tokens.
    """
    b, _n, _ = coords.shape
    table = torch.full((b, resolution**3), -1, dtype=torch.long, device=coords.device)
    lin = (coords[..., 0] * resolution + coords[..., 1]) * resolution + coords[..., 2]  # (B, N)
    bi, ni = torch.nonzero(mask, as_tuple=True)
    table[bi, lin[bi, ni]] = ni
    return table


def scatter_to_tokens(
    points: torch.Tensor,
    valid: torch.Tensor,
    feats: torch.Tensor,
    resolution: int,
    table: torch.Tensor | None,
    n_tokens: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Average pixel features per token voxel.

    Args:
        points: (B, P, 3) normalised world points of the pixels.
        valid: (B, P) bool pixels with a valid depth.
        feats: (B, P, C) pixel features.
        resolution: R of the token grid.
        table: (B, R^3) voxel -> token index (-1 = not a token), or None for a dense grid whose
            token index is the linear voxel index (i * R + j) * R + k.
        n_tokens: N, tokens per batch element.

    Returns:
        mean: (B, N, C) averaged features (0 for tokens without pixels);
        count: (B, N) float number of pixels per token.
    """
    b, _p, c = feats.shape
    ijk, inside = voxel_of_points(points, resolution)
    lin = (ijk[..., 0] * resolution + ijk[..., 1]) * resolution + ijk[..., 2]  # (B, P)
    tok = lin if table is None else torch.gather(table, 1, lin)  # (B, P)
    keep = valid & inside & (tok >= 0)
    flat = (torch.arange(b, device=feats.device)[:, None] * n_tokens + tok.clamp(min=0))[keep]
    total = torch.zeros(b * n_tokens, c, dtype=feats.dtype, device=feats.device)
    total.index_add_(0, flat, feats[keep])
    count = torch.zeros(b * n_tokens, dtype=feats.dtype, device=feats.device)
    count.index_add_(0, flat, torch.ones_like(flat, dtype=feats.dtype))
    mean = total / count.clamp(min=1)[:, None]
    return mean.reshape(b, n_tokens, c), count.reshape(b, n_tokens)


class FeatureInjector(nn.Module):
    """Learned reduction of pixel features plus one bias-free projection per transformer block.

    Args:
        pixel_channels: C_pix of the dense image features.
        match_channels: C_m after the learned reduction.
        width: token width D.
        depth: number of blocks (one projection each).
    """

    def __init__(self, pixel_channels: int, match_channels: int, width: int, depth: int):
        super().__init__()
        self.reduce = nn.Linear(pixel_channels, match_channels)
        self.proj = nn.ModuleList(
            nn.Linear(match_channels, width, bias=False) for _ in range(depth)
        )

    def match(
        self,
        points: torch.Tensor,
        valid: torch.Tensor,
        pixel_feats: torch.Tensor,
        resolution: int,
        table: torch.Tensor | None,
        n_tokens: int,
    ) -> torch.Tensor:
        """(B, P, C_pix) pixel features -> (B, N, C_m) matched per-token features (0 = none)."""
        reduced = self.reduce(pixel_feats)  # (B, P, C_m)
        mean, count = scatter_to_tokens(points, valid, reduced, resolution, table, n_tokens)
        return mean * (count > 0)[..., None].to(mean.dtype)  # (B, N, C_m)

    def forward(self, block: int, x: torch.Tensor, matched: torch.Tensor) -> torch.Tensor:
        """x (B, N, D) + block-specific projection of matched (B, N, C_m)."""
        return x + self.proj[block](matched)  # (B, N, D)


def without_feature_matching(flow: nn.Module) -> nn.Module:
    """``flow`` (a flow network with an ``injector``) with feature matching switched off.

    A new module tree sharing every parameter and buffer of ``flow`` (no weights are copied),
    whose ``injector`` is None; ``flow`` itself keeps its injector.
    """
    shared = {id(t): t for t in itertools.chain(flow.parameters(), flow.buffers())}
    out = copy.deepcopy(flow, shared)
    out.injector = None
    return out
