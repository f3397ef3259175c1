"""From decoded latents to meshes (pure numpy functions on the fine grid over B).

- :func:`assemble_field`: decoded TSDF blocks at the active coarse cells -> full (R_f^3) field;
  each connected region of inactive cells is +1 (free space) or -1 (inside a solid) after the
  sign of the decoded values that border it, so thick solids close.
- :func:`extract_mesh`: marching cubes at level 0 -> a triangle mesh in the world frame; it is
  watertight wherever the surface closes inside B (the field is padded with +1 at the border).
- :func:`split_by_identity`: per-vertex identity codes, averaged per triangle, nearest codebook
  entry per triangle -> environment and object meshes, geometry unchanged (the pieces are open
  along the boundaries where identities meet).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage
from skimage.measure import marching_cubes

from coda_model.representation import nearest_code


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
    lab, n = ndimage.label(~active)
    for comp, sl in enumerate(ndimage.find_objects(lab), start=1):
        lo = [max(s.start - 1, 0) for s in sl]
        hi = [min(s.stop + 1, coarse) for s in sl]
        region = (lab[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] == comp)
        region_f = np.repeat(np.repeat(np.repeat(region, b, 0), b, 1), b, 2)
        fs = tuple(slice(a * b, c * b) for a, c in zip(lo, hi))
        ring = ndimage.binary_dilation(region_f) & active_f[fs]
        sign = -1.0 if ring.any() and field[fs][ring].mean() < 0 else 1.0
        sub = field[fs]
        sub[region_f] = sign
    return field


def extract_mesh(field: np.ndarray, workspace) -> trimesh.Trimesh:
    """Zero level set of a (R, R, R) field over B -> mesh, metres, world frame."""
    r = field.shape[0]
    inside = field < 0
    if not inside.any() or inside.all():
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    idx = np.argwhere(inside)
    lo = np.maximum(idx.min(0) - 2, 0)
    hi = np.minimum(idx.max(0) + 3, r)
    crop = np.pad(field[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]], 1, constant_values=1.0)
    verts, faces, _, _ = marching_cubes(crop, level=0.0)
    cell = verts - 1 + lo  # fine-cell index coordinates (centres at integers)
    norm = (cell + 0.5) / r - 0.5
    mesh = trimesh.Trimesh(workspace.denormalize(norm), faces, process=True)
    if mesh.volume < 0:  # outward normals (skimage's winding depends on the gradient sign)
        mesh.invert()
    return mesh


def vertex_codes(vertices_norm: np.ndarray, coords: np.ndarray, code_blocks: np.ndarray,
                 coarse: int, fine: int, default: np.ndarray) -> np.ndarray:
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
    """

    face_codes: np.ndarray
    environment: list[trimesh.Trimesh]
    objects: list[trimesh.Trimesh]
    object_codes: list[int]


def split_by_identity(mesh: trimesh.Trimesh, vert_codes: np.ndarray, codebook: np.ndarray,
                      min_faces: int = 8) -> SceneSplit:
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
