"""From decoded latents to meshes (pure numpy functions on the fine grid over B).

- :func:`assemble_field`: decoded TSDF blocks at the active coarse cells -> full (R_f^3) field;
  each connected region of inactive cells is +1 (free space) or -1 (inside a solid) after the
  sign of the decoded values that border it, so thick solids close.
- :func:`extract_mesh`: marching cubes at level 0 -> a triangle mesh in the world frame; it is
  watertight wherever the surface closes inside B (the field is padded with +1 at the border).
- :func:`split_by_identity`: per-vertex identity codes, averaged per triangle, nearest codebook
  entry per triangle -> environment and object meshes, geometry unchanged (the pieces are open
  along the boundaries where identities meet). Used for the per-triangle codes.
- :func:`label_solids` + :func:`split_solids`: the same identities on the *volume*: every fine
  cell inside the scene's solid takes the nearest code of the identity field, and each identity's
  cells are meshed on their own, so environment and objects come out as closed, watertight
  solids that meet without overlapping (what a physics simulator needs; a surface piece of the
  environment cannot be made watertight, and its convex hull would swallow the objects).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage
from skimage.measure import marching_cubes

from coda_model.representation import nearest_code
from real2sim.geometry.boxes import grid_boxes


def assemble_field(coords: np.ndarray, blocks: np.ndarray, coarse: int) -> np.ndarray:
    """coords (N, 3) int, blocks (N, b, b, b) float TSDF -> (R_f, R_f, R_f) float32 field.

    Every connected region of inactive coarse cells takes one sign, that of the mean decoded
    value of the active fine cells touching it (-1 inside a solid, +1 in free space); so thick
    solids close, also where they leave B.
    """
    b = blocks.shape[-1] if len(blocks) else 1
    r = coarse * b
    active = np.zeros((coarse,) * 3, bool)
    active[coords[:, 0], coords[:, 1], coords[:, 2]] = True
    field = np.zeros((r, r, r), np.float32)
    if len(coords):
        f = field.reshape(coarse, b, coarse, b, coarse, b).transpose(0, 2, 4, 1, 3, 5)
        f[coords[:, 0], coords[:, 1], coords[:, 2]] = blocks
        field = np.ascontiguousarray(f.transpose(0, 3, 1, 4, 2, 5).reshape(r, r, r))
    active_f = np.repeat(np.repeat(np.repeat(active, b, 0), b, 1), b, 2)
    lab, _n = ndimage.label(~active)
    for comp, sl in enumerate(ndimage.find_objects(lab), start=1):
        lo = [max(s.start - 1, 0) for s in sl]
        hi = [min(s.stop + 1, coarse) for s in sl]
        region = lab[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] == comp
        region_f = np.repeat(np.repeat(np.repeat(region, b, 0), b, 1), b, 2)
        fs = tuple(slice(a * b, c * b) for a, c in zip(lo, hi))
        ring = ndimage.binary_dilation(region_f) & active_f[fs]
        sign = -1.0 if ring.any() and field[fs][ring].mean() < 0 else 1.0
        sub = field[fs]
        sub[region_f] = sign
    return field


def extract_mesh(field: np.ndarray, workspace) -> trimesh.Trimesh:
    """Zero level set of a (R, R, R) field over B -> mesh, metres, world frame."""
    inside = field < 0
    if not inside.any() or inside.all():
        return _empty_mesh()
    lo, box = bounding_box(inside, 2)
    return _crop_mesh(field[box], lo, field.shape[0], workspace)


def _empty_mesh() -> trimesh.Trimesh:
    return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))


def bounding_box(mask: np.ndarray, grow: int) -> tuple[np.ndarray, tuple[slice, ...]]:
    """(lo (3,) int, slices) of the bounding box of a non-empty (R, R, R) bool ``mask``, grown
    by ``grow`` cells on every side and clipped to the grid."""
    lo, hi = [], []
    for axis in range(3):
        hit = np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis)))
        lo.append(max(int(hit[0]) - grow, 0))
        hi.append(min(int(hit[-1]) + grow + 1, mask.shape[axis]))
    return np.array(lo), tuple(slice(a, b) for a, b in zip(lo, hi))


def _crop_mesh(crop: np.ndarray, lo: np.ndarray, r: int, workspace) -> trimesh.Trimesh:
    """Zero level set of ``crop``, the part of an (r, r, r) field from cell ``lo`` on that
    holds all of its cells < 0 and two cells around them (clipped to the grid) -> mesh,
    metres, world frame."""
    crop = np.pad(crop, 1, constant_values=1.0)
    verts, faces, _, _ = marching_cubes(crop, level=0.0)
    cell = verts - 1 + lo  # fine-cell index coordinates (centres at integers)
    norm = (cell + 0.5) / r - 0.5
    mesh = trimesh.Trimesh(workspace.denormalize(norm), faces, process=True)
    if mesh.volume < 0:  # outward normals (skimage's winding depends on the gradient sign)
        mesh.invert()
    return mesh


def vertex_codes(
    vertices_norm: np.ndarray,
    coords: np.ndarray,
    code_blocks: np.ndarray,
    coarse: int,
    fine: int,
    default: np.ndarray,
) -> np.ndarray:
    """Identity prediction at mesh vertices.

    Args:
        vertices_norm: (V, 3) normalised vertex positions.
        coords: (N, 3) active coarse cells; code_blocks: (N, C, b, b, b) decoded codes.
        default: (C,) code for vertices outside every active cell (the environment code).

    Returns:
        (V, C) float codes of the fine cell containing each vertex.
    """
    b = fine // coarse
    f = np.clip(np.floor((vertices_norm + 0.5) * fine).astype(np.int64), 0, fine - 1)
    c = f // b
    table = np.full((coarse,) * 3, -1, np.int64)
    table[coords[:, 0], coords[:, 1], coords[:, 2]] = np.arange(len(coords))
    site = table[c[:, 0], c[:, 1], c[:, 2]]
    off = f - c * b
    out = np.tile(np.asarray(default, np.float32), (len(f), 1))
    ok = site >= 0
    out[ok] = code_blocks[site[ok], :, off[ok, 0], off[ok, 1], off[ok, 2]]
    return out


@dataclass
class SceneSplit:
    """Scene mesh split by identity.

    Attributes:
        face_codes: (F,) int codebook index of every triangle (0 = environment).
        environment: the triangles of code 0 as one mesh, world frame.
        objects: one mesh per object code present, in code order, world frame.
        object_codes: the code index of each entry of ``objects``.
        environment_boxes: optional (M, 2, 3) axis-aligned boxes (min, max corners; metres,
            world frame) that together fill the environment solid: its collision geometry.
    """

    face_codes: np.ndarray
    environment: list[trimesh.Trimesh]
    objects: list[trimesh.Trimesh]
    object_codes: list[int]
    environment_boxes: np.ndarray | None = None


def split_by_identity(
    mesh: trimesh.Trimesh, vert_codes: np.ndarray, codebook: np.ndarray, min_faces: int = 8
) -> SceneSplit:
    """Average vertex codes per triangle, take the nearest code, split faces by code.

    Objects with fewer than ``min_faces`` triangles are returned to the environment.
    """
    if len(mesh.faces) == 0:
        return SceneSplit(np.zeros(0, np.int64), [], [], [])
    tri = vert_codes[mesh.faces].mean(axis=1)  # (F, C)
    codes = nearest_code(tri, codebook)
    for j in np.unique(codes):
        if j > 0 and (codes == j).sum() < min_faces:
            codes[codes == j] = 0
    env_faces = np.flatnonzero(codes == 0)
    environment = []
    if len(env_faces):
        environment = [mesh.submesh([env_faces], append=True)]
    objects, obj_codes = [], []
    for j in sorted(set(codes.tolist()) - {0}):
        objects.append(mesh.submesh([np.flatnonzero(codes == j)], append=True))
        obj_codes.append(int(j))
    return SceneSplit(codes, environment, objects, obj_codes)


def label_solids(
    field: np.ndarray,
    coords: np.ndarray,
    code_blocks: np.ndarray,
    codebook: np.ndarray,
    min_cells: int = 150,
    by_component: bool = True,
) -> np.ndarray:
    """Identity of every fine cell inside the scene's solid.

    Args:
        field: (R, R, R) TSDF-like field, < 0 inside (:func:`assemble_field`).
        coords: (N, 3) active coarse cells; code_blocks: (N, C, b, b, b) decoded codes.
        codebook: (Q, C); code 0 is the environment.
        min_cells: object pieces (connected, 26-neighbourhood) smaller than this many fine cells
            become environment (noise in the identity field).
        by_component: objects are the connected pieces of non-environment cells, numbered
            1, 2, ... by size (the identity field decides environment vs object; which object
            a cell belongs to follows from connectivity). False: every object code's pieces are
            objects as predicted. The shipped CPU model's identity codes change from coarse cell
            to coarse cell inside one object (cm-sized fragments with per-code pieces), while
            its environment/object decision is usable; see coda_model/weights/README.md.

    Returns:
        (R, R, R) int16: code index inside the solid (0 environment, j >= 1 objects), -1 outside.
        Cells inside but away from every active site take the nearest labelled cell's code.
    """
    r = field.shape[0]
    lab = np.full((r, r, r), -1, np.int16)
    if len(coords):
        n, c, b = code_blocks.shape[0], code_blocks.shape[1], code_blocks.shape[-1]
        coarse = r // b
        codes = nearest_code(code_blocks.transpose(0, 2, 3, 4, 1).reshape(-1, c), codebook)
        grid = np.full((coarse, coarse, coarse, b, b, b), -1, np.int16)
        grid[coords[:, 0], coords[:, 1], coords[:, 2]] = codes.reshape(n, b, b, b)
        lab = np.ascontiguousarray(grid.transpose(0, 3, 1, 4, 2, 5).reshape(r, r, r))
    inside = field < 0
    known = inside & (lab >= 0)
    if not known.any():
        return np.where(inside, 0, -1).astype(np.int16)
    idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    lab = np.where(inside, lab[idx[0], idx[1], idx[2]], -1).astype(np.int16)
    if by_component:
        pieces, n = ndimage.label(lab > 0, structure=np.ones((3, 3, 3)))
        out = np.where(lab >= 0, 0, -1).astype(np.int16)
        if n == 0:
            return out
        sizes = np.bincount(pieces.ravel(), minlength=n + 1)
        keep = [k for k in range(1, n + 1) if sizes[k] >= min_cells]
        # a fresh code per piece (1, 2, ... by size); the predicted object codes are not used
        for new, k in enumerate(sorted(keep, key=lambda k: -sizes[k]), start=1):
            out[pieces == k] = new
        return out
    return drop_small_pieces(lab, min_cells)


def drop_small_pieces(lab: np.ndarray, min_cells: int) -> np.ndarray:
    """Object pieces (connected, 26-neighbourhood, per code) of fewer than ``min_cells`` fine
    cells become environment (0): noise in an identity field. In place; returns ``lab``.
    Each code is labelled over its own bounding box (the same pieces, a fraction of the
    grid)."""
    for j in np.unique(lab[lab > 0]):
        _, box = bounding_box(lab == j, 1)
        sub = lab[box]  # a view: written in place
        pieces, _n = ndimage.label(sub == j, structure=np.ones((3, 3, 3)))
        sizes = np.bincount(pieces.ravel())
        small = np.flatnonzero(sizes[1:] < min_cells) + 1
        if len(small):
            sub[np.isin(pieces, small)] = 0
    return lab


def _solid_mesh(field: np.ndarray, mine: np.ndarray, known: np.ndarray, workspace):
    """Closed mesh (metres, world frame) of the cells ``mine`` ((R, R, R) bool), 1/3 fine
    voxel clear of the other ``known`` cells (labelled ones: other identities). Computed over
    ``mine``'s bounding box grown by two cells, the part of the field the mesh comes from."""
    if not mine.any() or mine.all():
        return _empty_mesh()
    lo, box = bounding_box(mine, 2)
    m = mine[box]
    others = known[box] & ~m
    f = field[box].copy()
    f[others] = 1.0
    border = m & ndimage.binary_dilation(others, structure=np.ones((3, 3, 3)))
    f[border] = np.maximum(f[border], -0.5)  # the level set stops 1/3 voxel short of others
    f[~m & ~others] = np.maximum(f[~m & ~others], 1e-3)
    f[m] = np.minimum(f[m], -1e-3)
    return _crop_mesh(f, lo, field.shape[0], workspace)


def split_solids(field: np.ndarray, labels: np.ndarray, workspace) -> SceneSplit:
    """Watertight environment and object solids from :func:`label_solids`'s labels.

    Each connected piece of an object code is its own object (two separate solids with one
    code are two bodies); ``face_codes`` is left empty (see :func:`split_by_identity`).
    """
    environment, boxes = [], None
    known = labels >= 0
    if (labels == 0).any():
        env = _solid_mesh(field, labels == 0, known, workspace)
        if len(env.faces):
            environment.append(env)
            boxes = environment_boxes(labels, workspace)
    objects, obj_codes = [], []
    for j in np.unique(labels[labels > 0]).tolist():
        _, box = bounding_box(labels == j, 1)  # the code's pieces, labelled over its own box
        pieces, n = ndimage.label(labels[box] == j, structure=np.ones((3, 3, 3)))
        for k in range(1, n + 1):
            piece = np.zeros(labels.shape, bool)
            piece[box] = pieces == k
            m = _solid_mesh(field, piece, known, workspace)
            if len(m.faces):
                objects.append(m)
                obj_codes.append(int(j))
    return SceneSplit(np.zeros(0, np.int64), environment, objects, obj_codes, boxes)


def environment_boxes(labels: np.ndarray, workspace, pool: int = 2) -> np.ndarray:
    """Collision boxes of the environment solid (labels == 0), metres, world frame.

    The grid is pooled ``pool``^3 (a pooled cell is environment if at least half its cells
    are and none is an object's: a box never reaches into an object resting on the
    environment), so a shelf becomes tens to hundreds of boxes instead of one box per fine
    cell. Returns (M, 2, 3) float64 [min corner, max corner] per box.
    """
    env = labels == 0
    r = env.shape[0] // pool * pool
    blocks = (r // pool, pool, r // pool, pool, r // pool, pool)
    e = env[:r, :r, :r].reshape(blocks)
    obj = (labels[:r, :r, :r] > 0).reshape(blocks)
    pooled = (e.sum(axis=(1, 3, 5)) * 2 >= pool**3) & ~obj.any(axis=(1, 3, 5))
    cells = grid_boxes(pooled)
    if not len(cells):
        return np.zeros((0, 2, 3))
    norm = cells * pool / env.shape[0] - 0.5
    return workspace.denormalize(norm.reshape(-1, 3)).reshape(-1, 2, 3)
