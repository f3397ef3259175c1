"""Stage 2, shape flow p_phi(Z | Omega, O): a sparse DiT over the N active sites of Omega that
predicts the 32-channel shape latent Z at fixed coordinates. ``SparseFlow`` is the backbone that
stage 3 reuses (:mod:`coda_model.flows.identity_flow`).

Sites are a padded batch: coords (B, N, 3) int64 coarse-voxel coordinates, mask (B, N) bool.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from coda_model.configs import CodaConfig, FlowConfig
from coda_model.encoders.condition import Condition, ConditionEncoder, ObservationBatch
from coda_model.flows.feature_matching import FeatureInjector, site_lookup
from coda_model.flows.sparse_transformer import (
    Backbone,
    FinalLayer,
    TimestepEmbedder,
    gather_tokens,
    scatter_tokens,
    serialization_order,
    sincos_3d,
)


@dataclass
class SparseContext:
    """Per-observation, per-site-set inputs reused at every ODE step (serialized order).

    Attributes:
        cond: the encoded observation.
        order: (B, N) Morton serialization of the sites (padding last).
        mask: (B, N) bool valid sites, serialized.
        pos: (B, N, D) position features, serialized.
        matched: (B, N, C_m) matched pixel features, serialized, or None.
        kv: per-block cross-attention keys/values of the observation tokens.
    """

    cond: Condition
    order: torch.Tensor
    mask: torch.Tensor
    pos: torch.Tensor
    matched: torch.Tensor | None
    kv: list


class SparseFlow(nn.Module):
    """Velocity network on per-site features (B, N, C_in) -> (B, N, C_out)."""

    def __init__(self, cfg: CodaConfig, f: FlowConfig, in_channels: int, out_channels: int):
        super().__init__()
        self.resolution = cfg.grid.coarse
        self.width = f.width
        self.cond = ConditionEncoder(cfg.condition)
        self.inp = nn.Linear(in_channels, f.width)
        self.t_embed = TimestepEmbedder(f.width)
        self.backbone = Backbone(
            f.width, f.depth, f.heads, f.mlp_ratio, cfg.condition.width, window=f.window
        )
        self.injector = (
            FeatureInjector(cfg.condition.pixel_channels, f.match_channels, f.width, f.depth)
            if f.feature_matching
            else None
        )
        self.final = FinalLayer(f.width, out_channels)

    def prepare(
        self,
        obs: ObservationBatch | None,
        coords: torch.Tensor,
        mask: torch.Tensor,
        cond: Condition | None = None,
    ) -> SparseContext:
        """Encode the observation (or take an encoded ``cond``) and lay out the sites
        (coords (B, N, 3), mask (B, N))."""
        cond = self.cond(obs) if cond is None else cond
        order = serialization_order(coords, mask)  # (B, N)
        coords_s = gather_tokens(coords, order)
        mask_s = gather_tokens(mask, order)
        pos = sincos_3d(coords_s, self.width, self.resolution) * mask_s[..., None]  # (B, N, D)
        matched = None
        if self.injector is not None:
            table = site_lookup(coords_s, mask_s, self.resolution)  # (B, R^3)
            matched = self.injector.match(
                cond.pixel_points,
                cond.pixel_valid,
                cond.pixel_feats,
                self.resolution,
                table,
                coords.shape[1],
            )
        return SparseContext(
            cond, order, mask_s, pos, matched, self.backbone.keys_values(cond.tokens)
        )

    def velocity(self, x: torch.Tensor, t: torch.Tensor, ctx: SparseContext) -> torch.Tensor:
        """x (B, N, C_in) in site order, t (B,) -> (B, N, C_out) in site order."""
        m = ctx.mask[..., None].to(x.dtype)
        h = (self.inp(gather_tokens(x, ctx.order)) + ctx.pos) * m  # (B, N, D)
        temb = self.t_embed(t)  # (B, D)
        h = self.backbone(h, temb, ctx.kv, ctx.mask, ctx.matched, self.injector)
        v = self.final(h, temb) * m  # (B, N, C_out)
        return scatter_tokens(v, ctx.order)


class ShapeFlow(SparseFlow):
    """Stage 2: input the noisy Z, output its velocity."""

    def __init__(self, cfg: CodaConfig):
        c = cfg.shape_vae.latent_channels
        super().__init__(cfg, cfg.shape_flow, c, c)

    def forward(self, x: torch.Tensor, t: torch.Tensor, ctx: SparseContext) -> torch.Tensor:
        """x (B, N, C_z), t (B,) -> velocity (B, N, C_z)."""
        return self.velocity(x, t, ctx)
