"""What the camera saw: usable pixels, flying pixels, and where it saw through (free space).

Plane detection, segmentation and completion all read the depth image through these: a pixel is
usable when its depth is valid, not a flying pixel at a depth edge, and its point lies in the
workspace B; a world point is seen through (free space) when the camera observed a surface
beyond it along its ray.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from real2sim.backends.geometric.config import SegmentationConfig
from real2sim.camera import invert_rigid, project_points, transform_points
from real2sim.observation import Observation

__all__ = [
    "flying_pixels",
    "observed_depth",
    "pixel_mask",
    "seen_through_fraction",
    "seen_through_test",
    "usable_pixels",
]

_DEFAULT = SegmentationConfig()


def flying_pixels(depth: np.ndarray, cfg: SegmentationConfig = _DEFAULT) -> np.ndarray:
    """(H, W) float32 metres -> (H, W) bool, pixels at depth edges that float between surfaces
    (``cfg.flying_abs``, ``cfg.flying_rel``)."""
    d = depth.astype(np.float32)
    med = cv2.medianBlur(d, 5)
    valid = d > 0
    return valid & (np.abs(d - med) > cfg.flying_abs + cfg.flying_rel * d)


def usable_pixels(
    obs: Observation, points_world: np.ndarray, cfg: SegmentationConfig = _DEFAULT
) -> np.ndarray:
    """(H, W) bool: valid depth, not a flying pixel, and the point inside the workspace B.

    Args:
        points_world: (H, W, 3) float64 point map of ``obs``, metres, world frame.
    """
    usable = obs.valid & ~flying_pixels(obs.depth, cfg)
    usable &= obs.workspace.contains(points_world)
    return usable


def observed_depth(points: np.ndarray, depth: np.ndarray, K: np.ndarray, T_wc: np.ndarray):
    """For (N, 3) world points: the observed depth at their pixel (0 = outside the image or
    invalid) and their own depth along the camera axis, both (N,) [m].

    Args:
        depth: (H, W) float32 metres, 0 = invalid. K: (3, 3). T_wc: (4, 4) camera-to-world.
    """
    uv, z = project_points(transform_points(invert_rigid(T_wc), points), K)
    h, w = depth.shape
    inside = np.isfinite(uv).all(axis=1)
    uv = np.round(np.where(inside[:, None], uv, -1.0))
    inside &= (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    d_obs = np.zeros(len(z))
    d_obs[inside] = depth[uv[inside, 1].astype(np.int64), uv[inside, 0].astype(np.int64)]
    return d_obs, z


def seen_through_test(obs: Observation, margin: float = 0.02) -> Callable[[np.ndarray], np.ndarray]:
    """``(M, 3) world points [m] -> (M,) bool``: the camera observed a surface more than
    ``margin`` [m] beyond the point (free space)."""

    def seen_through(points):
        d_obs, z = observed_depth(points, obs.depth, obs.K, obs.T_wc)
        return (d_obs > 0) & (d_obs > z + margin)

    return seen_through


def seen_through_fraction(corners: np.ndarray, seen_through, n: int = 24) -> float:
    """Share of a rectangle ((4, 3) corners [m], world frame; a grid of n x n samples) that the
    camera saw past (free space); 0 where ``seen_through`` is None."""
    if seen_through is None:
        return 0.0
    s, t = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
    a, b = corners[1] - corners[0], corners[3] - corners[0]
    pts = corners[0] + s.reshape(-1, 1) * a + t.reshape(-1, 1) * b
    st = seen_through(pts)
    return float(st.mean())


def pixel_mask(
    shape: tuple[int, int], ys: np.ndarray, xs: np.ndarray, idx: np.ndarray
) -> np.ndarray:
    """(H, W) bool image of the points ``idx`` among the pixels ``(ys, xs)`` (both (N,) int)."""
    m = np.zeros(shape, bool)
    m[ys[idx], xs[idx]] = True
    return m
