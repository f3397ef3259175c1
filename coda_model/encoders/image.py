"""Image encoders. ``CNNImageEncoder`` is trained with each flow; ``DinoImageEncoder`` is the plug
point for frozen DINOv2/DINOv3 features when the weights are available locally.

Both map rgb (B, 3, S, S) in [0, 1] to
    tokens: (B, T, D) patch tokens for cross-attention, T = (S / patch)^2, and
    pixels: (B, C_pix, S / pixel_stride, S / pixel_stride) dense features for feature matching.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from coda_model.configs import ConditionConfig
from coda_model.errors import ConfigError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _conv(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1), nn.GroupNorm(min(8, cout), cout), nn.GELU()
    )


class CNNImageEncoder(nn.Module):
    """A small convolutional pyramid with an FPN-style dense head."""

    def __init__(self, cfg: ConditionConfig):
        super().__init__()
        levels = round(math.log2(cfg.patch))
        if 2**levels != cfg.patch:
            raise ConfigError(f"The CNN image encoder needs a power-of-two patch, got {cfg.patch}.")
        self.dense_level = round(math.log2(cfg.pixel_stride))
        chans = [min(cfg.width, 16 * 2**i) for i in range(levels + 1)]
        self.stem = _conv(3, chans[0], 1)
        self.down = nn.ModuleList(_conv(chans[i], chans[i + 1], 2) for i in range(levels))
        self.to_tokens = nn.Conv2d(chans[-1], cfg.width, 1)
        self.lateral = nn.Conv2d(chans[self.dense_level], cfg.pixel_channels, 1)
        self.top = nn.Conv2d(chans[-1], cfg.pixel_channels, 1)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), False)

    def forward(self, rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.stem((rgb - self.mean) / self.std)  # (B, c0, S, S)
        feats = [x]
        for layer in self.down:
            x = layer(x)
            feats.append(x)  # (B, c_i, S / 2^i, S / 2^i)
        tokens = self.to_tokens(x).flatten(2).transpose(1, 2)  # (B, T, D)
        fine = feats[self.dense_level]
        pixels = self.lateral(fine) + F.interpolate(
            self.top(x), size=fine.shape[-2:], mode="bilinear", align_corners=False
        )
        return tokens, pixels  # (B, T, D), (B, C_pix, h, w)


class DinoImageEncoder(nn.Module):
    """Frozen DINOv2/DINOv3 from a local torch.hub checkout, with trained linear adapters.

    Needs ``condition.dino_repo`` (a local clone of facebookresearch/dinov2 or dinov3) and,
    unless the repo's loader finds them itself, ``condition.dino_weights`` (a .pth file).
    """

    def __init__(self, cfg: ConditionConfig):
        super().__init__()
        if not cfg.dino_repo:
            raise ConfigError(
                "condition.image_encoder='dinov2' needs condition.dino_repo: a local clone of "
                "https://github.com/facebookresearch/dinov2 (and condition.dino_weights, a .pth "
                "file). No hub download is attempted. Use image_encoder='cnn' otherwise."
            )
        backbone = torch.hub.load(
            cfg.dino_repo, cfg.dino_model, source="local", pretrained=not cfg.dino_weights
        )
        if cfg.dino_weights:
            backbone.load_state_dict(torch.load(cfg.dino_weights, map_location="cpu"))
        backbone.requires_grad_(False).eval()
        self.backbone = backbone
        self.patch = cfg.patch
        self.out_hw = cfg.image_size // cfg.pixel_stride
        dim = backbone.embed_dim
        self.to_tokens = nn.Linear(dim, cfg.width)
        self.to_pixels = nn.Conv2d(dim, cfg.pixel_channels, 1)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), False)

    def train(self, mode: bool = True):
        super().train(mode)
        self.backbone.eval()  # frozen, always in eval mode
        return self

    def forward(self, rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            out = self.backbone.forward_features((rgb - self.mean) / self.std)
            patches = out["x_norm_patchtokens"]  # (B, T, C_dino)
        b, t, c = patches.shape
        side = round(math.sqrt(t))
        grid = patches.transpose(1, 2).reshape(b, c, side, side)
        pixels = self.to_pixels(
            F.interpolate(
                grid, size=(self.out_hw, self.out_hw), mode="bilinear", align_corners=False
            )
        )
        return self.to_tokens(patches), pixels  # (B, T, D), (B, C_pix, h, w)


def build_image_encoder(cfg: ConditionConfig) -> nn.Module:
    return CNNImageEncoder(cfg) if cfg.image_encoder == "cnn" else DinoImageEncoder(cfg)
