"""Complete coarse voxel occupancy of a scene over the workspace B.

Voxel (i, j, k) of an (R, R, R) grid covers ``B.lower + [i, j, k] * B.size / R`` to the next
corner (x, y, z axes in that order; metres, world frame). A voxel is occupied when its centre is
inside a watertight mesh or when the mesh surface passes through it (surface samples), so thin
walls (bowls, shelf boards) are never lost between voxel centres.
"""

from __future__ import annotations

import numpy as np
import trimesh

from real2sim.observation import Workspace


def mesh_occupancy(
    mesh: trimesh.Trimesh, workspace: Workspace, resolution: int, seed: int = 0
) -> np.ndarray:
    """(R, R, R) bool occupancy of one watertight world-frame mesh."""
    R = resolution
    step = workspace.size / R
    occ = np.zeros((R, R, R), bool)
    lo = np.floor((mesh.bounds[0] - workspace.lower) / step).astype(int)
    hi = np.ceil((mesh.bounds[1] - workspace.lower) / step).astype(int)
    lo, hi = np.clip(lo, 0, R), np.clip(hi, 0, R)
    if (hi <= lo).any():
        return occ
    ax = [workspace.lower[a] + (np.arange(lo[a], hi[a]) + 0.5) * step[a] for a in range(3)]
    pts = np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1).reshape(-1, 3)
    if _is_box(mesh):
        inside = np.all((pts >= mesh.bounds[0]) & (pts <= mesh.bounds[1]), axis=1)
    else:
        inside = _inside_by_columns(mesh, ax[0], ax[1], ax[2]).reshape(-1)
    occ[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] = inside.reshape(hi - lo)
    # Surface samples: about 4 per voxel face area, at least one per face.
    n = int(min(200000, max(len(mesh.faces), 4 * mesh.area / float(step.min()) ** 2)))
    samples, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    samples = np.concatenate([samples, mesh.vertices])
    idx = np.floor((samples - workspace.lower) / step).astype(int)
    ok = np.all((idx >= 0) & (idx < R), axis=1)
    occ[tuple(idx[ok].T)] = True
    return occ


def _inside_by_columns(
    mesh: trimesh.Trimesh, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray
) -> np.ndarray:
    """(nx, ny, nz) bool: voxel centres inside a watertight mesh, by parity of the crossings of
    one vertical ray per (x, y) column (one ray per column instead of one per point)."""
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    n = X.size
    # A tiny fixed offset keeps rays off mesh edges and vertices (no double-counted crossings).
    origins = np.stack(
        [X.ravel() + 1.3e-7, Y.ravel() + 0.7e-7, np.full(n, mesh.bounds[0, 2] - 1.0)], 1
    )
    dirs = np.tile([0.0, 0.0, 1.0], (n, 1))
    locs, ray_idx, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
    locs, ray_idx = np.asarray(locs).reshape(-1, 3), np.asarray(ray_idx, int).reshape(-1)
    nz = len(zs)
    counts = np.zeros((n, nz + 1), np.int32)
    k = np.searchsorted(zs, locs[:, 2], side="right")  # the hit is below centres k, k+1, ...
    np.add.at(counts, (ray_idx, k), 1)
    inside = (np.cumsum(counts[:, :nz], axis=1) % 2) == 1
    return inside.reshape(len(xs), len(ys), nz)


def _is_box(mesh: trimesh.Trimesh) -> bool:
    return len(mesh.faces) == 12 and abs(mesh.volume - np.prod(mesh.extents)) < 1e-9


def scene_occupancy(
    object_meshes, env_meshes, workspace: Workspace, resolution: int = 64
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy of a whole scene.

    Returns:
        occupancy: (R, R, R) bool, any mesh.
        labels: (R, R, R) uint8, 0 = free, 1 = environment, 2 + k = object_k, i.e. 1 + its
            instance id (the later object wins where objects share a voxel).
    """
    labels = np.zeros((resolution,) * 3, np.uint8)
    for m in env_meshes:
        labels[mesh_occupancy(m, workspace, resolution)] = 1
    for k, m in enumerate(object_meshes):
        labels[mesh_occupancy(m, workspace, resolution, seed=k)] = 2 + k
    return labels > 0, labels
