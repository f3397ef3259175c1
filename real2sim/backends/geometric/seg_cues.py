"""Pixel cues of the mask-free segmentation: surface normals, folds and concave creases of the
point map, and colour edges of the image. Each is a pure function of (H, W) arrays; the
segmentation (``segmentation.py``) cuts the pixel graph along creases and colour edges.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from real2sim.backends.geometric.config import SegmentationConfig

__all__ = ["color_edge_pixels", "crease_pixels", "fold_measure", "surface_normals"]


def surface_normals(
    points: np.ndarray, valid: np.ndarray, camera: np.ndarray, step: int = 3
) -> np.ndarray:
    """Normals of a point map by central differences over ``step`` pixels.

    Args:
        points: (H, W, 3) float64 metres; valid: (H, W) bool; camera: (3,) camera centre, same
            frame. Returns (H, W, 3) unit normals facing the camera (0 where undefined).
    """
    p = points
    dx = np.zeros_like(p)
    dy = np.zeros_like(p)
    dx[:, step:-step] = p[:, 2 * step :] - p[:, : -2 * step]
    dy[step:-step] = p[2 * step :] - p[: -2 * step]
    n = np.cross(dx, dy)
    ok = np.zeros(valid.shape, bool)
    ok[step:-step, step:-step] = (
        valid[2 * step :, step:-step]
        & valid[: -2 * step, step:-step]
        & valid[step:-step, 2 * step :]
        & valid[step:-step, : -2 * step]
        & valid[step:-step, step:-step]
    )
    norm = np.linalg.norm(n, axis=-1)
    ok &= norm > 1e-12
    n[ok] /= norm[ok][:, None]
    n[~ok] = 0
    flip = np.einsum("hwc,hwc->hw", n, camera - p) < 0
    n[flip] *= -1
    return n


def fold_measure(points: np.ndarray, normals: np.ndarray, step: int) -> np.ndarray:
    """How the surface folds at each pixel along y and along x, over ``step`` pixels either
    side: ``(n_b - n_a) . d / |d|`` (dimensionless, sin-like), negative where it folds towards
    the camera's side (concave), positive where it bends away (convex).

    Args:
        points: (H, W, 3) float64 [m]; normals: (H, W, 3) unit, 0 where undefined.

    Returns:
        (H, W, 2) float64: the fold along y (axis 0) and along x (axis 1), 0 where undefined.
    """
    s = step
    out = np.zeros(points.shape[:2] + (2,))
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        c = [slice(None), slice(None)]
        a[axis], b[axis], c[axis] = slice(2 * s, None), slice(None, -2 * s), slice(s, -s)
        dn = normals[tuple(a)] - normals[tuple(b)]
        dp = points[tuple(a)] - points[tuple(b)]
        length = np.linalg.norm(dp, axis=-1)
        ok = (np.linalg.norm(normals[tuple(a)], axis=-1) > 0) & (
            np.linalg.norm(normals[tuple(b)], axis=-1) > 0
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(ok & (length > 0), np.einsum("hwc,hwc->hw", dn, dp) / length, 0.0)
        out[tuple(c) + (axis,)] = k
    return out


def crease_pixels(
    points: np.ndarray, normals: np.ndarray, valid: np.ndarray, cfg: SegmentationConfig
) -> np.ndarray:
    """(H, W) bool: pixels in a concave crease (see SegmentationConfig.crease)."""
    return valid & (fold_measure(points, normals, cfg.crease_step).min(axis=-1) < -cfg.crease)


def color_edge_pixels(
    lab: np.ndarray, cfg: SegmentationConfig, convex: np.ndarray | None = None
) -> np.ndarray:
    """(H, W) bool: pixels on a colour edge (see ``SegmentationConfig.color_edge``).

    The colour change of a pixel along x (along y) is the weighted Lab distance between the
    pixels ``color_step`` before and after it along x (y), after a Gaussian blur; a change along
    an axis on which the surface folds convexly there is an object's own shaded edge and does
    not count. Edge pixels are those whose larger change is above ``color_edge_low``, connected
    (8-neighbours) to one above ``color_edge`` (hysteresis, as in Canny: a boundary that fades
    along its length stays closed).

    Args:
        lab: (H, W, 3) float32 CIELAB image (OpenCV scale: L in [0, 255]).
        convex: (H, W, 2) bool, the surface folds convexly along y (0) and x (1), or None.
    """
    s = cfg.color_step
    w = np.array([cfg.color_lightness, 1.0, 1.0], np.float32)
    sm = (cv2.GaussianBlur(lab, (0, 0), cfg.color_blur) if cfg.color_blur > 0 else lab) * w
    gy = np.zeros(lab.shape[:2], np.float32)
    gx = np.zeros(lab.shape[:2], np.float32)
    gx[:, s:-s] = np.linalg.norm(sm[:, 2 * s :] - sm[:, : -2 * s], axis=-1)
    gy[s:-s] = np.linalg.norm(sm[2 * s :] - sm[: -2 * s], axis=-1)
    if convex is not None:
        gy[convex[..., 0]] = 0
        gx[convex[..., 1]] = 0
    g = np.maximum(gx, gy)
    weak = g > min(cfg.color_edge_low, cfg.color_edge)
    comp, n = ndimage.label(weak, structure=np.ones((3, 3), bool))
    if n == 0:
        return weak
    strong = np.zeros(n + 1, bool)
    strong[np.unique(comp[g > cfg.color_edge])] = True
    strong[0] = False
    return strong[comp]
