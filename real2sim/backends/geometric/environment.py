"""The environment model of one observation (step 1): its planes and the pixels they explain.

A pixel is explained by the environment when its point lies on a detected plane's surface (within
the surface clearance, measured against the plane's fitted quadratic surface near a support) or
inside its slab, within a margin of its patch; below the lowest support everything in its
footprint is environment too (table legs, the floor under a table, a cabinet base). The rest of
the usable pixels are the candidates of segmentation (step 2).

Plane detection lives in ``planes.py`` and ``edge_boards.py``, the slabs in ``slabs.py``; their
names are re-exported here for the code that imported them from this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from real2sim.backends.geometric.config import (
    EnvironmentConfig,
    GeometricConfig,
    SupportConfig,
    ThinObjectConfig,
)
from real2sim.backends.geometric.planes import EnvPlane, detect_planes, surface_residual
from real2sim.backends.geometric.slabs import clip_to_workspace, grow_under, slab_mesh
from real2sim.backends.geometric.support import support_below
from real2sim.backends.geometric.visibility import seen_through_test, usable_pixels
from real2sim.observation import Observation
from real2sim.reconstruction import EnvironmentPart

# EnvironmentConfig, EnvPlane, detect_planes, surface_residual, clip_to_workspace,
# grow_under and slab_mesh are re-exported from config.py, planes.py and slabs.py
__all__ = [
    "EnvPlane",
    "EnvironmentConfig",
    "EnvironmentModel",
    "clip_to_workspace",
    "detect_planes",
    "environment_model",
    "grow_under",
    "slab_mesh",
    "surface_residual",
    "thin_object_pixels",
]

_DEFAULT = GeometricConfig()
_SUPPORT = SupportConfig()


@dataclass
class EnvironmentModel:
    """Environment planes and slabs of one observation, plus per-pixel bookkeeping.

    Attributes:
        planes: detected planes (world frame).
        parts: their slabs as EnvironmentPart (watertight, clipped to B).
        points_world: (H, W, 3) float64 point map, metres, world frame.
        usable: (H, W) bool, valid, non-flying, inside B.
        env_pixels: (H, W) bool, pixels explained by the environment (or below / behind it).
    """

    planes: list[EnvPlane]
    parts: list[EnvironmentPart]
    points_world: np.ndarray
    usable: np.ndarray
    env_pixels: np.ndarray

    def support_below(
        self, points: np.ndarray, clearance: float, cfg: SupportConfig = _SUPPORT
    ) -> tuple[float, int | None]:
        """The support under (N, 3) points [m], world frame: (top height [m], plane index or
        None); see ``support.support_below``."""
        return support_below(self.planes, points, clearance, cfg)


def environment_model(obs: Observation, cfg: GeometricConfig = _DEFAULT) -> EnvironmentModel:
    """Detect the environment planes of ``obs`` and mark the pixels they explain.

    Returns:
        The model with ``parts`` empty (``slabs.build_slabs`` fills them once the objects
        resting on each support are known).
    """
    ecfg = cfg.environment
    pw = obs.points_world()
    usable = usable_pixels(obs, pw, cfg.segmentation)
    ys, xs = np.nonzero(usable)
    pts = pw[ys, xs]
    cam = obs.T_wc[:3, 3]
    seen_through = seen_through_test(obs, ecfg.free_space_margin)
    planes = detect_planes(pts, cam, ecfg, seen_through=seen_through, image_pixels=obs.depth.size)
    env = np.zeros(obs.depth.shape, bool)
    c = ecfg.surface_clearance
    supports = [p for p in planes if p.kind == "support"]
    lowest = min(supports, key=lambda p: p.height) if supports else None
    for p in planes:
        env[ys[p.point_idx], xs[p.point_idx]] = True
        sd = p.plane.signed_distance(pts)  # > 0 on the camera side
        if p.kind == "support" and not p.edge_only:
            near_plane = np.abs(sd) < ecfg.residual_band
            sd = np.where(near_plane, np.inf, sd)
            sd[near_plane] = surface_residual(p, pts[p.point_idx], pts[near_plane])
            # the table continues beyond its seen patch (behind the clutter, to its edge)
            inside = p.contains_xy(
                pts[:, :2], margin=ecfg.lowest_margin if p is lowest else ecfg.patch_margin
            )
        elif p.kind == "support":  # a board seen edge-on: its edge and slab only
            inside = p.contains_xy(pts[:, :2], margin=ecfg.patch_margin)
        else:
            inside = _in_rectangle(p, pts, margin=ecfg.patch_margin)
        # on the surface or inside its slab; below the lowest support (table legs, floor
        # under a table, a cabinet base) everything in its footprint is environment too
        thick = ecfg.wall_thickness if p.kind == "wall" else ecfg.support_thickness
        near = (sd < c) & ((sd > -thick - c) | (p is lowest))
        env[ys[near & inside], xs[near & inside]] = True
        if p.kind == "support" and not p.edge_only and cfg.thin.contrast > 0:
            height = np.full(obs.depth.shape, np.nan)
            band = near & inside
            height[ys[band], xs[band]] = sd[band]
            env &= ~thin_object_pixels(height, obs.rgb, cfg.thin)
    return EnvironmentModel(planes, [], pw, usable, env)


def thin_object_pixels(height: np.ndarray, rgb: np.ndarray, cfg: ThinObjectConfig) -> np.ndarray:
    """(H, W) bool: the pixels of thin objects lying flat on a support (see ThinObjectConfig).

    A thin object's pixels are within the surface clearance of its support, as the surface's
    own are, and the support's fitted surface is a few millimetres off in places; what tells
    them apart is colour and local relief. Pixels whose colour differs by more than
    ``cfg.contrast`` from the local surface colour (a median over ``cfg.ring`` * 5 pixels) form
    blobs; a blob of at least ``cfg.min_pixels`` is an object when it rises above the surface
    in a ring of ``cfg.ring`` pixels around it: by ``cfg.low`` at its median and ``cfg.top`` at
    its 90th percentile. Shadows and printed patterns differ in colour but do not rise.

    Args:
        height: (H, W) float64 height above the support's fitted surface [m] of the pixels
            that count as its surface, NaN elsewhere.
        rgb: (H, W, 3) uint8.
    """
    import cv2
    from scipy import ndimage

    band = np.isfinite(height)
    out = np.zeros(height.shape, bool)
    if not band.any():
        return out
    lab8 = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB)
    w = np.array([cfg.lightness, 1.0, 1.0], np.float32)
    bg = cv2.medianBlur(lab8, 5 * cfg.ring + 1 - (5 * cfg.ring) % 2).astype(np.float32)
    diff = np.linalg.norm((lab8.astype(np.float32) - bg) * w, axis=-1)
    distinct = band & (diff > cfg.contrast)
    comp, n = ndimage.label(distinct, structure=np.ones((3, 3), bool))
    if n == 0:
        return out
    min_px = max(5, round(cfg.min_pixels * height.size / (640 * 480)))
    sizes = np.bincount(comp.ravel())
    kernel = np.ones((2 * cfg.ring + 1, 2 * cfg.ring + 1), np.uint8)
    for k in np.nonzero(sizes >= min_px)[0]:
        if k == 0:
            continue
        m = comp == k
        ring = (cv2.dilate(m.astype(np.uint8), kernel) > 0) & band & ~distinct
        if ring.sum() < min_px:
            continue
        base = np.median(height[ring])
        if np.median(height[m]) - base < cfg.low or np.percentile(height[m], 90) - base < cfg.top:
            continue
        out |= m
    return out


def _in_rectangle(p: EnvPlane, pts: np.ndarray, margin: float) -> np.ndarray:
    """(N, 3) points [m] -> (N,) bool: within ``margin`` [m] of ``p``'s patch rectangle, measured
    in the rectangle's plane (along its sides)."""
    c = p.corners
    a, b = c[1] - c[0], c[3] - c[0]
    la, lb = np.linalg.norm(a), np.linalg.norm(b)
    d = pts - c[0]
    s, t = d @ (a / la), d @ (b / lb)
    return (s >= -margin) & (s <= la + margin) & (t >= -margin) & (t <= lb + margin)
