"""Sample diversity of a stochastic backend: D_vis and D_hid (paper, Table III).

D_vis / D_hid: mean pairwise voxel disagreement ``1 - IoU`` between the K samples' occupancies of
one target, restricted to the observed / unobserved region of the input view.

Choices where the paper is silent (tested in tests/test_eval_diversity.py):
- Grid: world-axis-aligned voxels of edge ``voxel_size`` (default: the paper's coarse occupancy
  resolution, 1/64 of the 1 m workspace = 15.625 mm), anchored at the world origin, spanning the
  union of the samples' bounding boxes plus one voxel.
- Occupancy of a sample: voxel centres inside the (watertight) mesh, united with the voxels that
  contain surface sample points (so thin or open shells still occupy voxels). A target that a
  sample failed to reconstruct (unmatched) has empty occupancy.
- Observed region: voxels whose centre projects inside the image onto a pixel with valid depth
  ``d`` and lies at camera depth ``z <= d + band`` (free space in front of the measured surface
  and a ``band`` = one voxel thick layer behind it). Everything else (behind the measured surface,
  outside the image, or on invalid depth) is the unobserved (hidden) region.
- A pair whose union in a region is empty agrees perfectly there (disagreement 0); a region in
  which every pair is empty yields NaN for that target (excluded from group means).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
import trimesh

from real2sim.camera import invert_rigid, transform_points
from real2sim.errors import InputError
from real2sim.eval.fscore import SamplingConfig, sample_surface


@dataclass(frozen=True)
class VoxelGrid:
    """Axis-aligned voxel grid.

    Attributes:
        origin: (3,) world position [m] of the centre of voxel (0, 0, 0).
        voxel_size: edge [m].
        shape: (nx, ny, nz).
    """

    origin: np.ndarray
    voxel_size: float
    shape: tuple[int, int, int]

    def centres(self) -> np.ndarray:
        """(nx*ny*nz, 3) float64 voxel centres [m], C order."""
        idx = np.stack(np.meshgrid(*[np.arange(n) for n in self.shape], indexing="ij"), -1)
        return self.origin + idx.reshape(-1, 3) * self.voxel_size

    def index(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) points -> (N,) flat voxel index, -1 outside the grid."""
        ijk = np.round((np.asarray(points) - self.origin) / self.voxel_size).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.array(self.shape)), axis=1)
        flat = np.ravel_multi_index(tuple(np.clip(ijk, 0, np.array(self.shape) - 1).T), self.shape)
        return np.where(inside, flat, -1)


def grid_for_meshes(meshes: list[trimesh.Trimesh | None], voxel_size: float) -> VoxelGrid | None:
    """A world-anchored grid covering every non-empty mesh (plus one voxel); None if all empty."""
    if not voxel_size > 0:
        raise InputError(f"voxel_size must be > 0 m, got {voxel_size}.")
    boxes = [m.bounds for m in meshes if m is not None and len(m.faces)]
    if not boxes:
        return None
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    i0 = np.floor(lo / voxel_size) - 1
    i1 = np.ceil(hi / voxel_size) + 1
    shape = tuple(int(n) for n in (i1 - i0 + 1))
    return VoxelGrid(origin=i0 * voxel_size, voxel_size=float(voxel_size), shape=shape)


def occupancy(mesh: trimesh.Trimesh | None, grid: VoxelGrid, seed: int = 0) -> np.ndarray:
    """(nx*ny*nz,) bool solid occupancy of ``mesh`` on ``grid`` (see module docstring)."""
    occ = np.zeros(int(np.prod(grid.shape)), bool)
    if mesh is None or len(mesh.faces) == 0:
        return occ
    c = grid.centres()
    lo, hi = mesh.bounds
    cand = np.all((c >= lo - grid.voxel_size) & (c <= hi + grid.voxel_size), axis=1)
    if mesh.is_watertight and cand.any():
        occ[np.nonzero(cand)[0][mesh.contains(c[cand])]] = True
    # surface voxels: sample at >= 16 points per voxel face area
    cfg = SamplingConfig(density=16.0 / grid.voxel_size**2, min_points=500, max_points=400_000)
    idx = grid.index(sample_surface(mesh, cfg, seed))
    occ[idx[idx >= 0]] = True
    return occ


def observed_region(
    grid: VoxelGrid, depth: np.ndarray, K: np.ndarray, T_wc: np.ndarray, band: float | None = None
) -> np.ndarray:
    """(nx*ny*nz,) bool: voxels in the observed region of the input view (module docstring).

    Args:
        depth: (H, W) observed depth [m], 0 = invalid. K: (3, 3). T_wc: (4, 4) camera-to-world.
        band: thickness [m] behind the measured surface that still counts as observed
            (default one voxel).
    """
    band = grid.voxel_size if band is None else float(band)
    h, w = depth.shape
    pc = transform_points(invert_rigid(np.asarray(T_wc, np.float64)), grid.centres())
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(K[0, 0] * pc[:, 0] / z + K[0, 2])
        v = np.round(K[1, 1] * pc[:, 1] / z + K[1, 2])
    inimg = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    out = np.zeros(len(z), bool)
    ui, vi = u[inimg].astype(np.int64), v[inimg].astype(np.int64)
    d = depth[vi, ui]
    out[np.nonzero(inimg)[0]] = (d > 0) & (z[inimg] <= d + band)
    return out


def pairwise_disagreement(occs: list[np.ndarray], region: np.ndarray) -> float:
    """Mean over sample pairs of ``1 - IoU`` of occupancies inside ``region``.

    Args:
        occs: K >= 2 flat bool occupancies on one grid.
        region: flat bool region mask on the same grid.

    Returns:
        Disagreement in [0, 1]; NaN if every pair is empty in the region (or K < 2).
    """
    vals = []
    any_nonempty = False
    for a, b in combinations(occs, 2):
        a, b = a & region, b & region
        union = np.logical_or(a, b).sum()
        if union == 0:
            vals.append(0.0)
            continue
        any_nonempty = True
        vals.append(1.0 - np.logical_and(a, b).sum() / union)
    if not vals or not any_nonempty:
        return float("nan")
    return float(np.mean(vals))


@dataclass(frozen=True)
class Diversity:
    """D_vis and D_hid of one target over K samples (NaN where undefined)."""

    d_vis: float
    d_hid: float


def sample_diversity(
    meshes: list[trimesh.Trimesh | None],
    depth: np.ndarray,
    K: np.ndarray,
    T_wc: np.ndarray,
    voxel_size: float = 1.0 / 64,
    seed: int = 0,
) -> Diversity:
    """D_vis / D_hid of one target from its K predicted meshes (None = not reconstructed).

    Args:
        meshes: the K samples' meshes of this target, metres, world frame.
        depth, K, T_wc: the input view (depth [m], intrinsics, camera-to-world).
        voxel_size: voxel edge [m].
        seed: surface-sampling seed for the shell voxels.
    """
    grid = grid_for_meshes(meshes, voxel_size)
    if grid is None or len(meshes) < 2:
        return Diversity(float("nan"), float("nan"))
    occs = [occupancy(m, grid, seed) for m in meshes]
    vis = observed_region(grid, depth, K, T_wc)
    return Diversity(pairwise_disagreement(occs, vis), pairwise_disagreement(occs, ~vis))
