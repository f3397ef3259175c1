"""Solids as unions of axis-aligned boxes: exact collision geometry for fixed, concave parts.

A convex decomposition of a concave fixed part (a shelf, a bin wall cut around the objects in
it, a merged cluster kept as environment) bulges into its concavities, where the objects are.
Boxes covering its voxels follow it to one voxel and never bulge; MuJoCo collides boxes fast.
"""

from __future__ import annotations

import numpy as np
import trimesh


def grid_boxes(grid: np.ndarray) -> np.ndarray:
    """Greedy cover of a (R, R, R) bool grid by disjoint axis-aligned boxes of cells.

    Each still-uncovered cell (lexicographic order) starts a box that grows along the last
    axis, then the middle, then the first, while every cell it adds is set and uncovered.

    Returns:
        (M, 2, 3) int64: [min index, max index + 1] per box.
    """
    g = np.asarray(grid, bool).copy()
    n = g.shape
    out = []
    for i, j, k in np.argwhere(g):
        if not g[i, j, k]:
            continue
        k2 = k + 1
        while k2 < n[2] and g[i, j, k2]:
            k2 += 1
        j2 = j + 1
        while j2 < n[1] and g[i, j2, k:k2].all():
            j2 += 1
        i2 = i + 1
        while i2 < n[0] and g[i2, j:j2, k:k2].all():
            i2 += 1
        g[i:i2, j:j2, k:k2] = False
        out.append(((i, j, k), (i2, j2, k2)))
    return np.array(out, np.int64).reshape(-1, 2, 3)


def mesh_boxes(
    mesh: trimesh.Trimesh, pitch: float = 0.005, max_boxes: int = 1500, max_cells: int = 400_000
) -> list[trimesh.Trimesh]:
    """Boxes covering the solid of a watertight ``mesh`` (world frame, metres), never bulging
    out of it by more than half a cell.

    The mesh is voxelised at ``pitch`` [m] (surface cells, then filled inside); cells on the
    surface whose centres lie outside the mesh would thicken a thin part by a cell, so the
    filled set is eroded by one cell where that leaves the part at least one cell thick. The
    cells are merged by :func:`grid_boxes`. The pitch grows by 1.5x until the grid has at most
    ``max_cells`` cells and at most ``max_boxes`` boxes remain.

    Returns:
        trimesh boxes (world frame); empty if the mesh has no cells.
    """
    from scipy import ndimage

    lo, hi = mesh.bounds
    while np.prod(np.ceil((hi - lo) / pitch) + 1) > max_cells:
        pitch *= 1.5
    while True:
        vox = mesh.voxelized(pitch).fill()
        grid = np.asarray(vox.matrix, bool)
        inner = ndimage.binary_erosion(grid)
        # keep a cell layer where erosion would remove a part entirely (thinner than 3 cells)
        lab, n = ndimage.label(grid)
        keep_all = np.setdiff1d(np.arange(1, n + 1), np.unique(lab[inner]))
        grid = inner | np.isin(lab, keep_all)
        cells = grid_boxes(grid)
        if len(cells) <= max_boxes:
            break
        pitch *= 1.5
    origin = vox.transform[:3, 3]  # centre of cell (0, 0, 0)
    step = float(vox.transform[0, 0])
    return [
        trimesh.creation.box(
            bounds=np.stack([origin + (a - 0.5) * step, origin + (b - 0.5) * step])
        )
        for a, b in cells
    ]


def box_bounds(mesh: trimesh.Trimesh, tol: float = 1e-9) -> np.ndarray | None:
    """The (2, 3) [min corner, max corner] of ``mesh`` [m] if it is an axis-aligned box (eight
    vertices and twelve faces, one vertex at each corner of its bounds to ``tol`` [m]), else
    None.

    Such a part is written as a MuJoCo box primitive instead of a mesh file
    (``real2sim.sim.convert.write_bodies``): the same solid, no file, and MuJoCo needs neither
    a convex hull nor a mesh inertia for it.
    """
    v = np.asarray(mesh.vertices, np.float64)
    if len(v) != 8 or len(mesh.faces) != 12:
        return None
    lo, hi = v.min(axis=0), v.max(axis=0)
    if not (hi - lo > tol).all():
        return None
    at_corner = (np.abs(v - lo) <= tol) | (np.abs(v - hi) <= tol)
    corners = {tuple((np.abs(x - hi) <= tol).astype(int)) for x in v}
    if not at_corner.all() or len(corners) != 8:
        return None
    return np.stack([lo, hi])
