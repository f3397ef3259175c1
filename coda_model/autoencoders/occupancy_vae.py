"""Occupancy VAE: coarse occupancy Omega (B, 1, R_c, R_c, R_c) <-> dense latent grid
(B, C, r, r, r), r = R_c / patch (TRELLIS sparse-structure VAE: 64^3 -> 16^3 x 8).

Encoder: every patch^3 block of Omega -> MLP -> hidden, then 3^3 convolutions on the r^3 grid
(mixing neighbours) -> (mu, logvar). Decoder: the mirror image, ending in per-block logits.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from coda_model.autoencoders.latent_stats import LatentNormalizer, kl_divergence
from coda_model.configs import OccupancyVAEConfig


def patchify(x: torch.Tensor, p: int) -> torch.Tensor:
    """(B, R, R, R) -> (B, p^3, r, r, r) with r = R / p."""
    b, r = x.shape[0], x.shape[1] // p
    x = x.reshape(b, r, p, r, p, r, p).permute(0, 2, 4, 6, 1, 3, 5)
    return x.reshape(b, p**3, r, r, r)


def unpatchify(x: torch.Tensor, p: int) -> torch.Tensor:
    """(B, p^3, r, r, r) -> (B, R, R, R)."""
    b, r = x.shape[0], x.shape[-1]
    x = x.reshape(b, p, p, p, r, r, r).permute(0, 4, 1, 5, 2, 6, 3)
    return x.reshape(b, r * p, r * p, r * p)


def _mixer(width: int, layers: int) -> list[nn.Module]:
    mods: list[nn.Module] = []
    for _ in range(layers):
        mods += [nn.Conv3d(width, width, 3, 1, 1), nn.GroupNorm(min(8, width), width), nn.SiLU()]
    return mods


class OccupancyVAE(nn.Module):
    def __init__(self, cfg: OccupancyVAEConfig):
        super().__init__()
        self.cfg = cfg
        p3, h = cfg.patch**3, cfg.hidden
        self.encoder = nn.Sequential(
            nn.Conv3d(p3, h, 1),
            nn.SiLU(),
            *_mixer(h, cfg.mixing),
            nn.Conv3d(h, 2 * cfg.latent_channels, 1),
        )
        self.decoder = nn.Sequential(
            nn.Conv3d(cfg.latent_channels, h, 3, 1, 1),
            nn.SiLU(),
            *_mixer(h, cfg.mixing),
            nn.Conv3d(h, h, 1),
            nn.SiLU(),
            nn.Conv3d(h, p3, 1),
        )
        self.stats = LatentNormalizer(cfg.latent_channels)

    def forward(self, omega: torch.Tensor, generator: torch.Generator | None = None) -> dict:
        """The training loss (so that DistributedDataParallel sees a forward call)."""
        return self.loss(omega, generator)

    def encode_raw(self, omega: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """omega (B, 1, R, R, R) {0, 1} -> mu, logvar (B, C, r, r, r)."""
        x = patchify(omega[:, 0].float() * 2 - 1, self.cfg.patch)  # (B, p^3, r, r, r)
        mu, logvar = self.encoder(x).chunk(2, dim=1)  # (B, C, r, r, r) each
        return mu, logvar.clamp(-30, 20)

    def _logits(self, z: torch.Tensor) -> torch.Tensor:
        return unpatchify(self.decoder(z), self.cfg.patch)[:, None]  # (B, 1, R, R, R)

    def encode(self, omega: torch.Tensor) -> torch.Tensor:
        """Deterministic normalised latent (B, C, r, r, r) (the flow's target space)."""
        return self.stats.normalize(self.encode_raw(omega)[0], channel_dim=1)

    def decode_logits(self, latent: torch.Tensor) -> torch.Tensor:
        """Normalised latent (B, C, r, r, r) -> occupancy logits (B, 1, R, R, R)."""
        return self._logits(self.stats.denormalize(latent, channel_dim=1))

    def decode(self, latent: torch.Tensor, threshold: float = 0.0) -> torch.Tensor:
        """Normalised latent -> Omega (B, R, R, R) bool."""
        return self.decode_logits(latent)[:, 0] > threshold

    def loss(self, omega: torch.Tensor, generator: torch.Generator | None = None) -> dict:
        """Training loss on a batch of Omega (B, 1, R, R, R)."""
        mu, logvar = self.encode_raw(omega)
        eps = torch.randn(mu.shape, generator=generator).to(mu.device)
        logits = self._logits(mu + (0.5 * logvar).exp() * eps)
        target = omega.float()
        bce = F.binary_cross_entropy_with_logits(
            logits, target, pos_weight=torch.tensor(self.cfg.pos_weight, device=mu.device)
        )
        kl = kl_divergence(mu, logvar)
        with torch.no_grad():
            pred, tgt = logits > 0, target > 0.5
            iou = (pred & tgt).sum() / (pred | tgt).sum().clamp(min=1)
        return {
            "loss": bce + self.cfg.kl_weight * kl,
            "bce": bce.detach(),
            "kl": kl.detach(),
            "iou": iou.detach(),
        }
