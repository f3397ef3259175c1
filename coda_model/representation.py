"""Voxel representation of a scene over the workspace B (pure numpy functions).

Grids cover B normalised to [-0.5, 0.5]^3 (``Workspace.normalize``: centred, divided by the max
edge). Fine cell (i, j, k) of an R_f grid has its centre at ((i, j, k) + 0.5) / R_f - 0.5.
Coarse cell c owns fine cells c * b .. c * b + b - 1 per axis, b = R_f / R_c.

- fine occupancy and labels: ray-parity voxelisation of every watertight mesh, label -1 empty,
  0 environment, j >= 1 object j (objects ordered by distance of their centroid from the camera,
  nearest first: :func:`object_order`);
- TSDF: signed distance to the occupied set [fine voxels], positive outside, clipped at the
  truncation and divided by it (values in [-1, 1]);
- Omega: coarse cells whose block holds a surface-adjacent fine cell (|sdf| < 1 voxel), the
  active sites of the structured latents (TRELLIS-style surface sparse structure);
- identity: each fine cell takes the label of its nearest occupied fine cell, mapped to a
  six-channel codebook entry.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy import ndimage

from coda_model.errors import DataError


# -- codebook -------------------------------------------------------------------------------
def make_codebook(size: int, dim: int = 6) -> np.ndarray:
    """(Q, dim) float32 well-separated codes in [0, 1]^dim, c_0 = 0 (the environment).

    Codes are vertices of the unit hypercube picked by farthest-point selection (deterministic),
    so any two differ by at least 1 in Euclidean distance while Q <= 2^dim.
    """
    if size > 2**dim:
        raise DataError(
            f"A codebook of {size} codes needs dim >= {int(np.ceil(np.log2(size)))}, got dim={dim}."
        )
    verts = ((np.arange(2**dim)[:, None] >> np.arange(dim)) & 1).astype(np.float32)
    chosen = [0]
    d = np.linalg.norm(verts - verts[0], axis=1)
    for _ in range(size - 1):
        j = int(np.argmax(d))
        chosen.append(j)
        d = np.minimum(d, np.linalg.norm(verts - verts[j], axis=1))
    return verts[chosen]


def nearest_code(values: np.ndarray, codebook: np.ndarray) -> np.ndarray:
    """(M, dim) predictions -> (M,) int64 index of the nearest code (Euclidean)."""
    v = np.asarray(values, np.float32)
    c = np.asarray(codebook, np.float32)
    d = (c * c).sum(1)[None] - 2 * v @ c.T  # |v - c|^2 - |v|^2
    return d.argmin(axis=1)


# -- voxelisation ---------------------------------------------------------------------------
def voxelize_mesh(vertices: np.ndarray, faces: np.ndarray, resolution: int) -> np.ndarray:
    """Solid occupancy of a closed mesh on the R^3 grid over [-0.5, 0.5]^3 by z-ray parity.

    Args:
        vertices: (V, 3) float, normalised coordinates. faces: (F, 3) int.
        resolution: R.

    Returns:
        (R, R, R) bool, cell centre inside the mesh. Parts outside the grid are clipped.
    """
    r = resolution
    tri = (np.asarray(vertices, np.float64)[faces] + 0.5) * r - 0.5  # (F, 3, 3) in cell units
    tri[..., 0] += 1.2345671e-6  # keep column centres off shared edges (different offsets
    tri[..., 1] += 2.7182818e-6  # in x and y, or centres on a diagonal edge stay on it)
    x, y = tri[..., 0], tri[..., 1]
    i0 = np.clip(np.ceil(x.min(1)), 0, r).astype(np.int64)
    i1 = np.clip(np.floor(x.max(1)), -1, r - 1).astype(np.int64)
    j0 = np.clip(np.ceil(y.min(1)), 0, r).astype(np.int64)
    j1 = np.clip(np.floor(y.max(1)), -1, r - 1).astype(np.int64)
    ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    count = ni * nj
    toggles = np.zeros((r, r, r + 1), np.int32)
    if count.sum() == 0:
        return np.zeros((r, r, r), bool)
    f = np.repeat(np.arange(len(tri)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    ci = i0[f] + local // nj[f]
    cj = j0[f] + local % nj[f]
    a, b, c = tri[f, 0], tri[f, 1], tri[f, 2]
    # barycentric coordinates of the column centre (ci, cj) in the triangle's xy projection
    det = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    l1 = ((b[:, 1] - c[:, 1]) * (ci - c[:, 0]) + (c[:, 0] - b[:, 0]) * (cj - c[:, 1])) / det
    l2 = ((c[:, 1] - a[:, 1]) * (ci - c[:, 0]) + (a[:, 0] - c[:, 0]) * (cj - c[:, 1])) / det
    l3 = 1 - l1 - l2
    hit = ok & (l1 >= 0) & (l2 >= 0) & (l3 >= 0)
    z = l1 * a[:, 2] + l2 * b[:, 2] + l3 * c[:, 2]
    k = np.clip(np.ceil(z), 0, r).astype(np.int64)  # first cell centre above the crossing
    np.add.at(toggles, (ci[hit], cj[hit], k[hit]), 1)
    return (np.cumsum(toggles, axis=2)[..., :r] % 2).astype(bool)


def object_order(centroids_world: np.ndarray, camera_center_world: np.ndarray) -> np.ndarray:
    """Fixed object ordering of the identity codes: by distance from the camera, nearest first.

    Args:
        centroids_world: (M, 3) object centroids [m], world frame.
        camera_center_world: (3,) camera centre [m] (T_wc[:3, 3]).

    Returns:
        (M,) int64 permutation; object order[0] gets code 1, order[1] code 2, ...
    """
    d = np.linalg.norm(np.asarray(centroids_world) - camera_center_world, axis=1)
    return np.argsort(d, kind="stable")


def label_grid(
    meshes_env: list[trimesh.Trimesh], meshes_obj: list[trimesh.Trimesh], normalize, resolution: int
) -> np.ndarray:
    """(R, R, R) int16 labels: -1 empty, 0 environment, j >= 1 the j-th object of meshes_obj.

    Meshes are in the world frame; ``normalize`` maps (N, 3) world points to [-0.5, 0.5]^3.
    Objects override the environment where they overlap.
    """
    labels = np.full((resolution,) * 3, -1, np.int16)
    for m in meshes_env:
        labels[voxelize_mesh(normalize(m.vertices), m.faces, resolution)] = 0
    for j, m in enumerate(meshes_obj, start=1):
        labels[voxelize_mesh(normalize(m.vertices), m.faces, resolution)] = j
    return labels


def signed_distance(occ: np.ndarray) -> np.ndarray:
    """(R, R, R) bool occupancy -> float32 signed distance [voxels] between cell centres and the
    occupied set's boundary: +d outside, -d inside, +-0.5 at the cells next to the surface."""
    if not occ.any():
        return np.full(occ.shape, 1e3, np.float32)
    out = ndimage.distance_transform_edt(~occ)
    inside = ndimage.distance_transform_edt(occ)
    return np.where(occ, -(inside - 0.5), out - 0.5).astype(np.float32)


def blocks_of(field: np.ndarray, coords: np.ndarray, block: int) -> np.ndarray:
    """Fine blocks of coarse cells: field (..., R_f, R_f, R_f) with C leading channels or none,
    coords (N, 3) coarse indices -> (N, ..., b, b, b)."""
    lead = field.shape[:-3]
    rc = field.shape[-1] // block
    f = field.reshape(*lead, rc, block, rc, block, rc, block)
    nl = len(lead)
    perm = (nl, nl + 2, nl + 4, *range(nl), nl + 1, nl + 3, nl + 5)
    f = f.transpose(perm)  # (rc, rc, rc, ..., b, b, b)
    return f[coords[:, 0], coords[:, 1], coords[:, 2]]


def coarse_any(fine: np.ndarray, block: int) -> np.ndarray:
    """(R_f^3) bool -> (R_c^3) bool, any fine cell of the block set."""
    rc = fine.shape[0] // block
    return fine.reshape(rc, block, rc, block, rc, block).any(axis=(1, 3, 5))


def nearest_labels(labels: np.ndarray) -> np.ndarray:
    """Each cell takes the label of its nearest occupied cell (labels >= 0); (R^3) int16."""
    empty = labels < 0
    if empty.all():
        return np.zeros_like(labels)
    idx = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
    return labels[idx[0], idx[1], idx[2]]


def observed_occupancy(points_norm: np.ndarray, resolution: int) -> np.ndarray:
    """(P, 3) normalised observed points -> (R, R, R) bool cells containing a point (in B)."""
    p = np.asarray(points_norm)
    inside = np.all((p >= -0.5) & (p <= 0.5), axis=1)
    ijk = np.clip(np.floor((p[inside] + 0.5) * resolution).astype(np.int64), 0, resolution - 1)
    occ = np.zeros((resolution,) * 3, bool)
    occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    return occ


def fine_cell_indices(coords: np.ndarray, block: int) -> np.ndarray:
    """(N, 3) int coarse coords -> (N, b, b, b, 3) int indices of their fine cells."""
    o = np.arange(block)
    off = np.stack(np.meshgrid(o, o, o, indexing="ij"), axis=-1)  # (b, b, b, 3)
    return coords[:, None, None, None, :] * block + off[None]


def fine_cell_centers(coords: np.ndarray, block: int, fine: int) -> np.ndarray:
    """(N, 3) coarse coords -> (N, b, b, b, 3) normalised centres of their fine cells."""
    return (fine_cell_indices(coords, block) + 0.5) / fine - 0.5


def projective_tsdf(
    centers_world: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    T_cw: np.ndarray,
    voxel_size: float,
    truncation: float,
) -> np.ndarray:
    """Partial geometry seen in a depth map, as a projective TSDF (KinectFusion).

    Args:
        centers_world: (..., 3) fine cell centres [m], world frame.
        depth: (H, W) metres, 0 = invalid. K: (3, 3). T_cw: (4, 4) world-to-camera.
        voxel_size: fine voxel edge [m]. truncation: [fine voxels].

    Returns:
        (...) float32 in [-1, 1]: (depth at the cell's pixel - cell depth) / (voxel_size *
        truncation), clipped; +1 where the cell projects outside the image or on invalid depth
        (no evidence of surface).
    """
    return projective_tsdf_evidence(centers_world, depth, K, T_cw, voxel_size, truncation)[0]


def projective_tsdf_evidence(
    centers_world: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    T_cw: np.ndarray,
    voxel_size: float,
    truncation: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`projective_tsdf` and where it is measured: ``(sdf, valid)``, both of shape
    (...), ``valid`` True where the cell projects into the image onto a valid depth pixel."""
    shp = centers_world.shape[:-1]
    p = centers_world.reshape(-1, 3) @ T_cw[:3, :3].T + T_cw[:3, 3]
    z = p[:, 2]
    h, w = depth.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(K[0, 0] * p[:, 0] / z + K[0, 2])
        v = np.round(K[1, 1] * p[:, 1] / z + K[1, 2])
    ok = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    d = np.zeros_like(z)
    d[ok] = depth[v[ok].astype(np.int64), u[ok].astype(np.int64)]
    ok &= d > 0
    sdf = np.where(ok, (d - z) / (voxel_size * truncation), 1.0)
    return np.clip(sdf, -1, 1).astype(np.float32).reshape(shp), ok.reshape(shp)
