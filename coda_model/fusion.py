"""Keep the seen surface exact: fuse the observation into a sampled fine field.

Each sample's decoded TSDF is the model's guess everywhere, the visible surface included. Where
the camera measured the surface, that guess can only lose (the model ends worse on visible
surfaces than the depth map it starts from). So, per fine cell of the active coarse cells, with
``s`` the projective TSDF of the depth map (KinectFusion's measurement: the distance from the
cell to the observed surface along the camera ray, in truncation units, > 0 in front of it):

* ``s >= 0`` (the camera saw through the cell, or the cell lies on the surface): the cell takes
  ``s``. Seen free space is outside, and the zero crossing sits at the measured depth;
* ``-1 < s < 0`` (the truncation band just behind the surface): the cell takes ``min(field, s)``,
  so there is inside behind every measured surface point, however thin the sample made it;
* otherwise (hidden behind the band, or no valid depth): the sample's own value, so the samples
  differ only where the camera did not see.
"""

from __future__ import annotations

import numpy as np

from coda_model.decode import bounding_box, drop_small_pieces
from coda_model.representation import (
    fine_cell_centers,
    fine_cell_indices,
    projective_tsdf_evidence,
)
from real2sim.camera import invert_rigid


def fuse_observation(field: np.ndarray, coords: np.ndarray, obs, cfg) -> np.ndarray:
    """The sampled fine field with the observed surface fused in (module docstring).

    Args:
        field: (R_f, R_f, R_f) float32 TSDF (< 0 inside), the decoded sample.
        coords: (N, 3) int active coarse cells (the fine cells of these are fused).
        obs: the real2sim Observation (depth, K, T_wc, workspace).
        cfg: the CodaConfig (grid sizes and truncation).

    Returns:
        A new (R_f, R_f, R_f) float32 field; ``field`` is left unchanged.
    """
    g = cfg.grid
    out = field.copy()
    coords = np.asarray(coords, np.int64).reshape(-1, 3)
    if not len(coords):
        return out
    idx = fine_cell_indices(coords, g.block).reshape(-1, 3)
    centres = obs.workspace.denormalize(fine_cell_centers(coords, g.block, g.fine).reshape(-1, 3))
    voxel = float(obs.workspace.size.max()) / g.fine
    sdf, valid = projective_tsdf_evidence(
        centres, obs.depth, obs.K, invert_rigid(obs.T_wc), voxel, g.truncation
    )
    cur = out[idx[:, 0], idx[:, 1], idx[:, 2]]
    front = valid & (sdf >= 0)
    band = valid & (sdf < 0) & (sdf > -1)
    new = np.where(front, sdf, np.where(band, np.minimum(cur, sdf), cur))
    out[idx[:, 0], idx[:, 1], idx[:, 2]] = new
    return out


def owner_grid(meshes: list, workspace, r: int) -> np.ndarray:
    """(R, R, R) int16: k + 1 on the fine cells that ``meshes[k]`` (closed, world frame) fills,
    0 elsewhere; a later mesh wins a cell two claim.

    The hidden-space prior :func:`lifted_identity` takes: which instance each hidden cell
    belongs to, from per-object completions of the same image segmentation (the geometric
    backend's prisms down to the support, reflected through the footprint's centre,
    Voronoi-split between neighbours). Each mesh is voxelized at the grid's pitch and filled
    (trimesh; surface voxels count as filled), and every filled voxel's centre marks its cell:
    0.1 CPU-s for a table's nine objects where a point-in-mesh test of each cell takes 20."""
    out = np.zeros((r, r, r), np.int16)
    pitch = float(workspace.size.max()) / r
    for k, m in enumerate(meshes):
        if m is None or not len(m.faces):
            continue
        centres = m.voxelized(pitch).fill().points  # (M, 3) world
        ijk = np.floor((workspace.normalize(centres) + 0.5) * r).astype(np.int64)
        ijk = ijk[((ijk >= 0) & (ijk < r)).all(axis=1)]
        out[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = k + 1
    return out


def _nearest_labels(grid: np.ndarray, known: np.ndarray, used: np.ndarray) -> np.ndarray:
    """(R, R, R) int16: every cell's label in ``grid`` where ``known``, elsewhere the label of
    the nearest known cell (exact Euclidean distance transform), correct on the cells
    ``used``; the others hold -1. The transform runs over the bounding box of the known and
    the used cells (all the candidates and all the queries: the same nearest cells, a part of
    the grid)."""
    from scipy import ndimage

    out = np.full(grid.shape, -1, np.int16)
    _, box = bounding_box(known | used, 0)
    idx = ndimage.distance_transform_edt(~known[box], return_distances=False, return_indices=True)
    out[box] = grid[box][idx[0], idx[1], idx[2]]
    return out


def lifted_identity(
    field: np.ndarray,
    obs,
    pixel_labels: np.ndarray,
    min_cells: int = 150,
    owners: np.ndarray | None = None,
    reach: float | None = None,
) -> np.ndarray:
    """Identity of every fine cell inside ``field`` from an instance labelling of the image.

    The observed points carry their pixel's label into the fine grid; every other cell inside
    the solid takes its label from ``owners`` where that names an instance, else the label of
    the nearest labelled cell (hidden parts go to the nearest seen object), and object pieces
    under ``min_cells`` fine cells become environment, as in
    :func:`coda_model.decode.label_solids`.

    With ``owners`` and ``reach``, the completions also bound the objects: a hidden cell that no
    completion claims and that lies farther than ``reach`` [m] from every cell an object's
    observed point or completion marks is given to no object (outside). The sampled solid
    there is the model's guess at space the segmentation did not see an object reach into
    (the hidden back of an occluder's neighbour, a gap filled between objects), and giving it
    to the nearest seen object made that object's surface wrong. With the shipped weights,
    ``reach`` 0 moved the fixed set's complete F@5 0.594 -> 0.612; on 12 of its views (75
    targets) a sweep gave 0.589 unbounded, 0.591 at four fine cells, 0.598 at two, 0.604 at
    one, 0.608 at 0 (precision 0.570 -> 0.619, recall 0.648 -> 0.637; docs/RESULTS.md).

    Args:
        field: (R, R, R) float32 fused field, < 0 inside.
        obs: the real2sim Observation (depth, points, workspace).
        pixel_labels: (H, W) int, 0 environment, k >= 1 instance k, -1 no label (the pixel
            gives no evidence).
        owners: optional (R, R, R) int, k >= 1 where instance k's completion claims the cell
            (:func:`owner_grid`), 0 where none does.
        reach: with ``owners``, how far [m] an object may extend beyond its instance's seen
            cells and the completions' cells into hidden space; None: without bound.

    Returns:
        (R, R, R) int16: 0 environment, j >= 1 objects, -1 outside; the labels of
        :func:`coda_model.decode.split_solids`.
    """
    from scipy import ndimage

    r = field.shape[0]
    inside = field < 0
    sel = (obs.depth > 0) & (pixel_labels >= 0)
    grid = np.full((r, r, r), -1, np.int16)
    pn = obs.workspace.normalize(obs.points_world()[sel])  # (M, 3) in [-0.5, 0.5]
    ijk = np.floor((pn + 0.5) * r).astype(np.int64)
    ok = ((ijk >= 0) & (ijk < r)).all(axis=1)
    lab = pixel_labels[sel][ok].astype(np.int16)
    ijk = ijk[ok]
    # environment points are written last: they win a cell they share with an object's
    order = np.argsort(lab == 0, kind="stable")
    grid[ijk[order, 0], ijk[order, 1], ijk[order, 2]] = lab[order]
    known = grid >= 0
    if not inside.any() or not known.any():
        return np.where(inside, 0, -1).astype(np.int16)
    lab = _nearest_labels(grid, known, inside)
    if owners is not None:
        claimed = ~known & (owners > 0)
        lab = np.where(claimed, owners, lab)
    out = np.where(inside, lab, -1).astype(np.int16)
    if owners is not None and reach is not None:
        anchor = (owners > 0) | (grid > 0)  # completions' cells, objects' seen cells
        if anchor.any():
            voxel = float(obs.workspace.size.max()) / r
            # reach 0 (the coda backend's): a cell is far iff it is not an anchor, no transform
            far = ~anchor if reach <= 0 else ndimage.distance_transform_edt(~anchor) > reach / voxel
            out[far & (out > 0)] = -1
    return drop_small_pieces(out, min_cells)
