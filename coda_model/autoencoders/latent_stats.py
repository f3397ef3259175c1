"""Per-channel latent normalisation, so that flow targets are ~N(0, 1) like the noise."""

from __future__ import annotations

import torch
from torch import nn


class LatentNormalizer(nn.Module):
    """Buffers mean (C,) and std (C,) fitted on encoded training data (saved in checkpoints)."""

    def __init__(self, channels: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(channels))
        self.register_buffer("std", torch.ones(channels))

    @torch.no_grad()
    def fit(self, latents: torch.Tensor) -> None:
        """latents (M, C) raw encoder means."""
        self.mean.copy_(latents.mean(0))
        self.std.copy_(
            latents.std(0).clamp(min=1e-4) if len(latents) > 1 else torch.ones_like(self.std)
        )

    def normalize(self, z: torch.Tensor, channel_dim: int = -1) -> torch.Tensor:
        shape = [1] * z.dim()
        shape[channel_dim] = -1
        return (z - self.mean.view(shape)) / self.std.view(shape)

    def denormalize(self, z: torch.Tensor, channel_dim: int = -1) -> torch.Tensor:
        shape = [1] * z.dim()
        shape[channel_dim] = -1
        return z * self.std.view(shape) + self.mean.view(shape)


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """Mean KL(N(mu, exp(logvar)) || N(0, 1)) per element."""
    return 0.5 * (mu.pow(2) + logvar.exp() - 1 - logvar).mean()
