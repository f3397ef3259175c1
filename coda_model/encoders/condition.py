"""Observation conditioning shared by the three flows.

``ObservationBatch`` holds the observation resized to S x S; ``ConditionEncoder`` turns it into
``Condition``: the cross-attention context (image tokens + point-map tokens, with optional
instance-mask tokens added to the image tokens) and the per-pixel features and points that
depth-guided feature matching scatters into voxels.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from coda_model.configs import ConditionConfig
from coda_model.encoders.image import build_image_encoder


@dataclass
class ObservationBatch:
    """A batch of observations resized to S x S.

    Attributes:
        rgb: (B, 3, S, S) float in [0, 1].
        points: (B, 3, S, S) float, per-pixel world XYZ normalised to B ([-0.5, 0.5]^3 inside).
        valid: (B, 1, S, S) float {0, 1}, pixel has a valid depth.
        mask: (B, 1, S, S) float {0, 1} instance mask (object-first variant) or None.
    """

    rgb: torch.Tensor
    points: torch.Tensor
    valid: torch.Tensor
    mask: torch.Tensor | None = None

    def to(self, device) -> ObservationBatch:
        return ObservationBatch(
            self.rgb.to(device),
            self.points.to(device),
            self.valid.to(device),
            None if self.mask is None else self.mask.to(device),
        )

    def repeat(self, k: int) -> ObservationBatch:
        """Repeat every observation k times along the batch (K samples of one scene)."""
        r = lambda x: None if x is None else x.repeat_interleave(k, dim=0)
        return ObservationBatch(r(self.rgb), r(self.points), r(self.valid), r(self.mask))


@dataclass
class Condition:
    """Encoded observation.

    Attributes:
        tokens: (B, T, D) context for cross-attention.
        pixel_feats: (B, P, C_pix) dense features, P = (S / pixel_stride)^2.
        pixel_points: (B, P, 3) normalised world points of those pixels.
        pixel_valid: (B, P) bool.
    """

    tokens: torch.Tensor
    pixel_feats: torch.Tensor
    pixel_points: torch.Tensor
    pixel_valid: torch.Tensor

    def repeat(self, k: int) -> Condition:
        """Each batch element k times (K samples of one observation share one encoding)."""
        r = lambda x: x.repeat_interleave(k, dim=0)
        return Condition(
            r(self.tokens), r(self.pixel_feats), r(self.pixel_points), r(self.pixel_valid)
        )


def _patchify(cin: int, width: int, patch: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, width, patch, patch), nn.GELU(), nn.Conv2d(width, width, 1))


class ConditionEncoder(nn.Module):
    """Image + point-map (+ mask) encoder of one flow."""

    def __init__(self, cfg: ConditionConfig):
        super().__init__()
        self.cfg = cfg
        side = cfg.image_size // cfg.patch
        self.image = build_image_encoder(cfg)
        self.pointmap = _patchify(4, cfg.width, cfg.patch)
        self.mask = _patchify(1, cfg.width, cfg.patch) if cfg.mask_encoder else None
        self.pos = nn.Parameter(torch.randn(1, side * side, cfg.width) * 0.02)
        self.kind = nn.Parameter(torch.randn(2, cfg.width) * 0.02)  # image / point-map type
        self.norm = nn.LayerNorm(cfg.width)

    def forward(self, obs: ObservationBatch) -> Condition:
        stride = self.cfg.pixel_stride
        img_tok, pixels = self.image(obs.rgb)  # (B, T, D), (B, C_pix, h, w)
        if self.mask is not None and obs.mask is not None:
            img_tok = img_tok + self.mask(obs.mask).flatten(2).transpose(1, 2)  # (B, T, D)
        pts_in = torch.cat([obs.points * obs.valid, obs.valid], dim=1)  # (B, 4, S, S)
        pt_tok = self.pointmap(pts_in).flatten(2).transpose(1, 2)  # (B, T, D)
        tokens = torch.cat(
            [img_tok + self.pos + self.kind[0], pt_tok + self.pos + self.kind[1]], dim=1
        )  # (B, 2T, D)
        # dense features and the 3D point of each feature pixel (nearest pixel, no depth mixing)
        pts = obs.points[:, :, ::stride, ::stride]  # (B, 3, h, w)
        val = obs.valid[:, :, ::stride, ::stride] > 0.5  # (B, 1, h, w)
        if pixels.shape[-2:] != pts.shape[-2:]:
            pixels = F.interpolate(
                pixels, size=pts.shape[-2:], mode="bilinear", align_corners=False
            )
        return Condition(
            tokens=self.norm(tokens),
            pixel_feats=pixels.flatten(2).transpose(1, 2),  # (B, P, C_pix)
            pixel_points=pts.flatten(2).transpose(1, 2),  # (B, P, 3)
            pixel_valid=val.flatten(1),  # (B, P)
        )
