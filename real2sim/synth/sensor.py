"""A structured-light / active-stereo depth sensor model (RealSense-D435-like).

Applied to a clean metric depth map (H, W) float32 [m] with its RGB image and intrinsics:

1. Noise growing with depth: axial std ``sigma_base + sigma_quad * z^2`` [m], half of it as
   smooth low-frequency error (a coarse random field, bilinearly upsampled) and half per pixel.
2. Disparity quantisation: stereo with ``baseline`` [m] and focal fx [px] measures disparity
   ``d = fx * b / z`` in steps of ``subpixel`` px, so depth steps grow with z^2.
3. Dropout: pixels next to a depth discontinuity (a jump > ``edge_jump`` within 1 px) with
   probability ``edge_dropout``; dark surfaces (albedo luminance below ``dark_threshold``) with a
   probability rising to ``dark_dropout``; grazing surfaces (incidence above ``grazing_deg``)
   (these two in spatially correlated clusters, as real holes are, not salt-and-pepper);
   and a few random blob-shaped holes (specular spots, IR-pattern failures).
4. Millimetre quantisation happens when the depth is written as a 16-bit PNG.

Everything is drawn from the given ``numpy.random.Generator``.
"""

from __future__ import annotations

import cv2
import numpy as np

from real2sim.synth.config import SensorConfig


def normals_incidence(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) cosine between the surface normal and the viewing ray (1 = facing the camera).

    For P = z(u, v) r(u, v) with r = ((u - cx)/fx, (v - cy)/fy, 1), the normal dP/du x dP/dv is
    parallel to n = (-fx z_u, -fy z_v, fx r_x z_u + fy r_y z_v + z) and n . r = z, so
    cos = z / (|n| |r|), from central differences of the depth alone.
    """
    h, w = depth.shape
    z = depth.astype(np.float32)
    zu = np.zeros_like(z)
    zv = np.zeros_like(z)
    zu[:, 1:-1] = 0.5 * (z[:, 2:] - z[:, :-2])
    zv[1:-1] = 0.5 * (z[2:] - z[:-2])
    rx = ((np.arange(w, dtype=np.float32) - K[0, 2]) / K[0, 0])[None, :]
    ry = ((np.arange(h, dtype=np.float32) - K[1, 2]) / K[1, 1])[:, None]
    fx, fy = np.float32(K[0, 0]), np.float32(K[1, 1])
    n0, n1 = -fx * zu, -fy * zv
    n2 = fx * rx * zu + fy * ry * zv + z
    norm_n = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2) + 1e-12
    norm_r = np.sqrt(rx * rx + ry * ry + 1)
    return np.abs(z) / (norm_n * norm_r)


def _blobby_uniform(rng: np.random.Generator, h: int, w: int, sigma: float) -> np.ndarray:
    """(H, W) values uniform in [0, 1] but spatially correlated (dropouts come in clusters)."""
    from scipy.special import ndtr

    f = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), sigma)
    return ndtr(f / max(float(f.std()), 1e-6)).astype(np.float32)


def apply_sensor_model(
    depth: np.ndarray,
    rgb: np.ndarray,
    K: np.ndarray,
    cfg: SensorConfig,
    rng: np.random.Generator,
    albedo: np.ndarray | None = None,
) -> np.ndarray:
    """Noisy depth (H, W) float32 [m], 0 = dropped; ``depth`` is not modified.

    Args:
        depth: (H, W) float32 clean depth [m], 0 = no hit.
        rgb: (H, W, 3) uint8 rendered colour.
        K: (3, 3) intrinsics [px].
        albedo: optional (H, W) surface albedo luminance in 0-255 (material colour, independent
            of the scene lighting, as an active IR sensor sees it); default: luminance of rgb.
    """
    z = depth.astype(np.float32).copy()
    valid = z > 0
    h, w = z.shape
    sigma = cfg.sigma_base + cfg.sigma_quad * z**2
    coarse = rng.normal(0, 1, (max(2, h // 16), max(2, w // 16))).astype(np.float32)
    smooth = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR)
    fine = rng.normal(0, 1, (h, w)).astype(np.float32)
    z = z + sigma * (0.7 * smooth + 0.7 * fine)
    # Disparity quantisation.
    fb = float(K[0, 0]) * cfg.baseline
    with np.errstate(divide="ignore", invalid="ignore"):
        disp = np.where(valid, fb / np.maximum(z, 1e-3), 0)
        disp = np.round(disp / cfg.subpixel) * cfg.subpixel
        z = np.where(valid & (disp > 0), fb / np.maximum(disp, 1e-6), 0).astype(np.float32)
    drop = ~valid
    # Depth discontinuities (dilated by one pixel).
    d0 = depth.astype(np.float32)
    jump = np.zeros((h, w), bool)
    jump[:, 1:] |= np.abs(d0[:, 1:] - d0[:, :-1]) > cfg.edge_jump
    jump[1:] |= np.abs(d0[1:] - d0[:-1]) > cfg.edge_jump
    jump = cv2.dilate(jump.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    drop |= jump & (rng.random((h, w)) < cfg.edge_dropout)
    # Dark surfaces.
    lum = (
        rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
        if albedo is None
        else np.asarray(albedo, np.float32)
    )
    p_dark = cfg.dark_dropout * np.clip((cfg.dark_threshold - lum) / cfg.dark_threshold, 0, 1)
    drop |= _blobby_uniform(rng, h, w, max(1.0, w / 320)) < p_dark
    # Grazing incidence.
    cos_inc = normals_incidence(d0, K)
    cos_lim = np.cos(np.deg2rad(cfg.grazing_deg))
    p_graze = np.clip((cos_lim - cos_inc) / max(cos_lim, 1e-3), 0, 1)
    drop |= valid & (_blobby_uniform(rng, h, w, max(1.0, w / 320)) < p_graze)
    # Random blobs.
    blobs = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.poisson(cfg.hole_blobs))):
        c = (int(rng.integers(w)), int(rng.integers(h)))
        ax = (int(rng.integers(2, max(3, w // 40))), int(rng.integers(2, max(3, h // 40))))
        cv2.ellipse(blobs, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    drop |= blobs > 0
    z[drop] = 0
    return z
