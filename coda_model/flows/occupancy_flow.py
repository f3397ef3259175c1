"""Stage 1, occupancy flow p_theta(Omega | O): a DiT over the dense latent grid of the
occupancy VAE (r^3 tokens of C channels, r = R_c / 4), decoded to Omega by the frozen VAE."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from coda_model.configs import CodaConfig
from coda_model.encoders.condition import Condition, ConditionEncoder, ObservationBatch
from coda_model.flows.feature_matching import FeatureInjector
from coda_model.flows.sparse_transformer import Backbone, FinalLayer, TimestepEmbedder, sincos_3d


@dataclass
class DenseContext:
    """Per-observation inputs reused at every ODE step.

    Attributes:
        cond: the encoded observation.
        matched: (B, r^3, C_m) averaged pixel features per latent cell, or None (no matching).
        kv: per-block cross-attention keys/values of the observation tokens.
    """

    cond: Condition
    matched: torch.Tensor | None
    kv: list


def latent_grid_coords(r: int) -> torch.Tensor:
    """(r^3, 3) int64 coordinates of the latent cells, token order (i * r + j) * r + k."""
    ax = torch.arange(r)
    return torch.stack(torch.meshgrid(ax, ax, ax, indexing="ij"), dim=-1).reshape(-1, 3)


class OccupancyFlow(nn.Module):
    """Velocity network v_theta(x_t, t | O) on the (B, C, r, r, r) occupancy latent."""

    def __init__(self, cfg: CodaConfig):
        super().__init__()
        f = cfg.occ_flow
        self.r = cfg.latent_resolution
        self.channels = cfg.occ_vae.latent_channels
        self.cond = ConditionEncoder(cfg.condition)
        self.inp = nn.Linear(self.channels, f.width)
        self.register_buffer(
            "pos", sincos_3d(latent_grid_coords(self.r)[None], f.width, self.r), persistent=False
        )
        self.t_embed = TimestepEmbedder(f.width)
        self.backbone = Backbone(
            f.width, f.depth, f.heads, f.mlp_ratio, cfg.condition.width, window=f.window
        )
        self.injector = (
            FeatureInjector(cfg.condition.pixel_channels, f.match_channels, f.width, f.depth)
            if f.feature_matching
            else None
        )
        self.final = FinalLayer(f.width, self.channels)

    def prepare(self, obs: ObservationBatch | None, cond: Condition | None = None) -> DenseContext:
        """Encode the observation (or take an encoded ``cond``) once per sampling run."""
        cond = self.cond(obs) if cond is None else cond
        matched = None
        if self.injector is not None:
            matched = self.injector.match(
                cond.pixel_points, cond.pixel_valid, cond.pixel_feats, self.r, None, self.r**3
            )  # (B, r^3, C_m)
        return DenseContext(cond, matched, self.backbone.keys_values(cond.tokens))

    def forward(self, x: torch.Tensor, t: torch.Tensor, ctx: DenseContext) -> torch.Tensor:
        """x (B, C, r, r, r), t (B,) -> velocity (B, C, r, r, r)."""
        b, c, r = x.shape[0], self.channels, self.r
        h = self.inp(x.flatten(2).transpose(1, 2)) + self.pos  # (B, r^3, D)
        temb = self.t_embed(t)  # (B, D)
        h = self.backbone(h, temb, ctx.kv, None, ctx.matched, self.injector)  # (B, r^3, D)
        v = self.final(h, temb)  # (B, r^3, C)
        return v.transpose(1, 2).reshape(b, c, r, r, r)
