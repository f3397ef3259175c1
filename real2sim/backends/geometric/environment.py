"""Environment from planes: table tops, shelf boards, walls, bin floors and walls.

Dominant horizontal and vertical planes with a large connected extent become solid slabs of
plausible thickness behind the observed surface (away from the camera), clipped to the
workspace B. Pure functions on numpy arrays; meshes are trimesh boxes (watertight).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from scipy import ndimage

from real2sim.geometry.plane import Plane, fit_plane_ransac, orient_towards, plane_basis
from real2sim.observation import Workspace


@dataclass(frozen=True)
class EnvironmentConfig:
    """Plane detection and slab construction.

    Attributes:
        plane_threshold: RANSAC inlier distance [m].
        min_plane_fraction: a plane must explain this share of the points in B ...
        min_plane_points: ... and at least this many points.
        min_extent: its largest connected patch must span this much in both in-plane axes [m]
            (object faces are smaller; tables, boards and walls are larger).
        max_planes: stop after this many planes.
        support_thickness: slab thickness under horizontal surfaces [m].
        wall_thickness: slab thickness behind vertical surfaces [m].
        cell: raster cell for the connected-patch analysis [m].
        seed: RANSAC seed.
    """

    plane_threshold: float = 0.008
    min_plane_fraction: float = 0.03
    min_plane_points: int = 1500
    min_extent: float = 0.25
    max_planes: int = 6
    support_thickness: float = 0.04
    wall_thickness: float = 0.02
    cell: float = 0.02
    seed: int = 0


@dataclass(frozen=True)
class EnvPlane:
    """A detected environment surface.

    Attributes:
        plane: normal facing the camera, world frame.
        kind: "support" (horizontal, facing up), "ceiling" (horizontal, facing down) or "wall".
        corners: (4, 3) float64, rectangle of the patch on the plane [m], world frame.
        point_idx: (M,) int indices (into the points given to detect_planes) of the patch.
    """

    plane: Plane
    kind: str
    corners: np.ndarray
    point_idx: np.ndarray

    @property
    def height(self) -> float:
        """Mean z of the patch [m] (meaningful for horizontal planes)."""
        return float(self.corners[:, 2].mean())

    def contains_xy(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N, 2) world xy -> (N,) bool, inside the patch rectangle's xy footprint (+margin)."""
        c = self.corners[:, :2]
        o, a, b = c[0], c[1] - c[0], c[3] - c[0]
        la, lb = np.linalg.norm(a), np.linalg.norm(b)
        d = np.asarray(xy) - o
        s, t = d @ a / la, d @ b / lb
        return (s >= -margin) & (s <= la + margin) & (t >= -margin) & (t <= lb + margin)


def _largest_patch(p2: np.ndarray, cell: float) -> np.ndarray:
    """(N, 2) in-plane coordinates -> (N,) bool of the largest 8-connected raster patch."""
    lo = p2.min(axis=0)
    ij = np.floor((p2 - lo) / cell).astype(np.int64)
    shape = ij.max(axis=0) + 1
    grid = np.zeros(shape, bool)
    grid[ij[:, 0], ij[:, 1]] = True
    grid = ndimage.binary_closing(grid, iterations=1) | grid
    lab, n = ndimage.label(grid, structure=np.ones((3, 3)))
    if n == 0:
        return np.zeros(len(p2), bool)
    counts = np.bincount(lab[ij[:, 0], ij[:, 1]], minlength=n + 1)
    counts[0] = 0
    return lab[ij[:, 0], ij[:, 1]] == counts.argmax()


def detect_planes(points: np.ndarray, camera_pos: np.ndarray,
                  cfg: EnvironmentConfig = EnvironmentConfig()) -> list[EnvPlane]:
    """Find environment planes in a world-frame point cloud.

    Args:
        points: (N, 3) float64, metres, world frame (+z up), the observed points inside B.
        camera_pos: (3,) camera centre, world frame.

    Returns:
        Environment planes, horizontal ones first, each a large connected patch.
    """
    n_total = len(points)
    min_pts = max(cfg.min_plane_points, int(cfg.min_plane_fraction * n_total))
    remaining = np.arange(n_total)
    out: list[EnvPlane] = []
    filters = [("h", lambda n: abs(n[2]) > 0.97), ("v", lambda n: abs(n[2]) < 0.15)]
    for tag, filt in filters:
        failures = 0
        while len(out) < cfg.max_planes and len(remaining) >= min_pts and failures < 2:
            pl = fit_plane_ransac(points[remaining], cfg.plane_threshold, 250,
                                  seed=cfg.seed + len(out) + 17 * failures, normal_filter=filt)
            if pl is None or pl.inliers.sum() < min_pts:
                break
            pl = orient_towards(pl, camera_pos)
            idx = remaining[pl.inliers]
            R = plane_basis(pl.normal)
            p2 = points[idx] @ R[:, :2]
            patch = _largest_patch(p2, cfg.cell)
            rect = cv2.minAreaRect(p2[patch].astype(np.float32))
            (w, h) = rect[1]
            if patch.sum() < min_pts or min(w, h) < cfg.min_extent:
                failures += 1
                # exclude the patch from further hypotheses of this orientation
                remaining = np.setdiff1d(remaining, idx[patch], assume_unique=True)
                continue
            corners2 = cv2.boxPoints(rect).astype(np.float64)  # (4, 2)
            corners = corners2 @ R[:, :2].T + pl.normal * pl.offset
            if tag == "h":
                kind = "support" if pl.normal[2] > 0 else "ceiling"
            else:
                kind = "wall"
            out.append(EnvPlane(pl, kind, corners, idx[patch]))
            remaining = np.setdiff1d(remaining, idx[patch], assume_unique=True)
    return out


def slab_mesh(env: EnvPlane, workspace: Workspace, cfg: EnvironmentConfig,
              margin: float = 0.01) -> trimesh.Trimesh | None:
    """Solid box behind an environment patch (away from the camera), clipped to B.

    Returns None if nothing of it lies inside B.
    """
    thick = cfg.wall_thickness if env.kind == "wall" else cfg.support_thickness
    c = env.corners
    a, b = c[1] - c[0], c[3] - c[0]
    la, lb = np.linalg.norm(a), np.linalg.norm(b)
    n = env.plane.normal
    T = np.eye(4)
    T[:3, 0] = a / la                       # in-plane, along the first rectangle side
    T[:3, 2] = n                            # plane normal (towards the camera)
    T[:3, 1] = np.cross(n, T[:3, 0])        # in-plane, along the second side
    T[:3, 3] = c[0] + a / 2 + b / 2 - n * thick / 2
    box = trimesh.creation.box(extents=[la + 2 * margin, lb + 2 * margin, thick], transform=T)
    return clip_to_workspace(box, workspace)


def clip_to_workspace(mesh: trimesh.Trimesh, workspace: Workspace) -> trimesh.Trimesh | None:
    """Intersection of a watertight mesh with the box B (manifold3d); None if empty."""
    import manifold3d as m3d

    def to_manifold(t):
        return m3d.Manifold(m3d.Mesh(vert_properties=np.asarray(t.vertices, np.float32),
                                     tri_verts=np.asarray(t.faces, np.uint32)))

    bbox = trimesh.creation.box(extents=workspace.size,
                                transform=trimesh.transformations.translation_matrix(workspace.center))
    res = (to_manifold(mesh) ^ to_manifold(bbox)).to_mesh()
    if len(res.tri_verts) == 0:
        return None
    return trimesh.Trimesh(np.asarray(res.vert_properties[:, :3], np.float64),
                           np.asarray(res.tri_verts), process=True)
