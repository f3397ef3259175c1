"""Stage 3, identity flow p_psi(A | Z, O): the sparse backbone of stage 2, input the noisy
identity latent A concatenated with the shape latent Z at the same sites, output the velocity of
A. It always starts from Gaussian noise (no observed-surface initialisation)."""

from __future__ import annotations

import torch

from coda_model.configs import CodaConfig
from coda_model.flows.shape_flow import SparseContext, SparseFlow


class IdentityFlow(SparseFlow):
    """v_psi([A_t, Z], t | O) -> (B, N, C_a)."""

    def __init__(self, cfg: CodaConfig):
        ca, cz = cfg.id_vae.latent_channels, cfg.shape_vae.latent_channels
        super().__init__(cfg, cfg.id_flow, ca + cz, ca)

    def forward(
        self, x: torch.Tensor, t: torch.Tensor, ctx: SparseContext, z: torch.Tensor
    ) -> torch.Tensor:
        """x (B, N, C_a) noisy A, z (B, N, C_z) shape latent, t (B,) -> (B, N, C_a)."""
        return self.velocity(torch.cat([x, z], dim=-1), t, ctx)  # (B, N, C_a)
