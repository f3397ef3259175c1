"""Per-cell VAEs of the structured latents: one coarse cell's fine block <-> one latent vector.

- ShapeVAE: TSDF block (N, b^3) in [-1, 1] <-> Z_i (N, 32); meshes come out of marching cubes on
  the decoded fine field (:mod:`coda_model.decode`).
- IdentityVAE: identity codes of the block (N, 6, b^3) in [0, 1] <-> A_i (N, 32); its loss counts
  only fine cells near the surface (where triangles are).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from coda_model.autoencoders.latent_stats import LatentNormalizer, kl_divergence
from coda_model.configs import CellVAEConfig


def _mlp(cin: int, hidden: int, layers: int, cout: int) -> nn.Sequential:
    mods: list[nn.Module] = [nn.Linear(cin, hidden), nn.SiLU()]
    for _ in range(layers - 1):
        mods += [nn.Linear(hidden, hidden), nn.SiLU()]
    mods.append(nn.Linear(hidden, cout))
    return nn.Sequential(*mods)


class CellVAE(nn.Module):
    """MLP VAE on flattened blocks of ``in_channels`` x b^3 values."""

    def __init__(self, cfg: CellVAEConfig, in_channels: int, block: int):
        super().__init__()
        self.cfg = cfg
        self.in_channels, self.block = in_channels, block
        d = in_channels * block**3
        self.encoder = _mlp(d, cfg.hidden, cfg.layers, 2 * cfg.latent_channels)
        self.decoder = _mlp(cfg.latent_channels, cfg.hidden, cfg.layers, d)
        self.stats = LatentNormalizer(cfg.latent_channels)

    def forward(self, *args, **kwargs) -> dict:
        """The training loss (so that DistributedDataParallel sees a forward call)."""
        return self.loss(*args, **kwargs)

    def _flat(self, x: torch.Tensor) -> torch.Tensor:
        return x.reshape(x.shape[0], -1)  # (N, C * b^3)

    def encode_raw(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, logvar = self.encoder(self._prep(self._flat(x))).chunk(2, dim=-1)  # (N, L) each
        return mu, logvar.clamp(-30, 20)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Blocks (N, [C,] b, b, b) -> normalised latent (N, L)."""
        return self.stats.normalize(self.encode_raw(x)[0])

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Normalised latent (..., L) -> blocks (..., C, b, b, b)."""
        out = self._post(self.decoder(self.stats.denormalize(z)))
        b = self.block
        return out.reshape(*z.shape[:-1], self.in_channels, b, b, b)

    def _sample(self, x, generator):
        mu, logvar = self.encode_raw(x)
        eps = torch.randn(mu.shape, generator=generator).to(mu.device)
        return mu, logvar, self.decoder(mu + (0.5 * logvar).exp() * eps)

    # subclasses define the value range
    def _prep(self, flat: torch.Tensor) -> torch.Tensor:
        return flat

    def _post(self, raw: torch.Tensor) -> torch.Tensor:
        return raw


class ShapeVAE(CellVAE):
    """TSDF blocks; decoded values pass through tanh (range [-1, 1])."""

    def __init__(self, cfg: CellVAEConfig, block: int):
        super().__init__(cfg, 1, block)

    def _post(self, raw):
        return torch.tanh(raw)

    def loss(self, tsdf: torch.Tensor, generator: torch.Generator | None = None) -> dict:
        """tsdf (N, b, b, b) targets. L1, with near-surface cells weighted x4."""
        mu, logvar, raw = self._sample(tsdf, generator)
        target = self._flat(tsdf)
        pred = torch.tanh(raw)
        w = 1 + 3 * (target.abs() < 0.99).float()
        l1 = (w * (pred - target).abs()).sum() / w.sum()
        kl = kl_divergence(mu, logvar)
        sign = ((pred > 0) == (target > 0)).float().mean()
        return {
            "loss": l1 + self.cfg.kl_weight * kl,
            "l1": l1.detach(),
            "kl": kl.detach(),
            "sign_acc": sign.detach(),
        }


class IdentityVAE(CellVAE):
    """Six-channel identity blocks; decoded values pass through a sigmoid (range [0, 1])."""

    def __init__(self, cfg: CellVAEConfig, block: int, code_dim: int = 6):
        super().__init__(cfg, code_dim, block)

    def _post(self, raw):
        return torch.sigmoid(raw)

    def loss(
        self, codes: torch.Tensor, weight: torch.Tensor, generator: torch.Generator | None = None
    ) -> dict:
        """codes (N, 6, b, b, b) targets, weight (N, b, b, b) (1 near the surface, else 0)."""
        mu, logvar, raw = self._sample(codes, generator)
        w = weight.reshape(weight.shape[0], 1, -1).expand(-1, self.in_channels, -1)
        w = w.reshape(w.shape[0], -1)
        target = self._flat(codes)
        bce = (
            F.binary_cross_entropy_with_logits(raw, target, reduction="none") * w
        ).sum() / w.sum().clamp(min=1)
        kl = kl_divergence(mu, logvar)
        return {"loss": bce + self.cfg.kl_weight * kl, "bce": bce.detach(), "kl": kl.detach()}
