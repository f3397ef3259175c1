"""User mesh folders (``--objects DIR``): OBJ/STL/PLY/GLB files made watertight and scaled.

Each readable file becomes one "family" named ``mesh:<relative path>``. A file that cannot be
read or repaired is skipped and reported (:attr:`MeshLibrary.skipped`), never fatal.
Repair: merge vertices, fill holes; if still not watertight, a voxel remesh (marching cubes of
the filled voxelisation at 1/64 of the largest extent) gives a watertight surface. Large meshes
are decimated to ~4000 faces first. Every kept mesh is compiled once by MuJoCo (flat or
degenerate meshes it would refuse are skipped here, not in the middle of a run). Scaling to realistic size happens per placement
(:func:`scale_to_size`): the largest extent is drawn from [0.06, 0.22] m.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from real2sim.errors import InputError

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
MAX_FACES = 4000


def _load_one(path: Path) -> trimesh.Trimesh:
    # process=False first: processing silently drops NaN vertices (and their faces), which
    # would hide a broken file behind a mesh with holes
    loaded = trimesh.load(str(path), force="mesh", process=False)
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError("no triangles")
    if not np.isfinite(loaded.vertices).all():
        raise ValueError("non-finite vertex coordinates (NaN or inf)")
    loaded.process()
    m = loaded
    if m.extents.max() <= 0 or m.extents.min() < 0.01 * m.extents.max():
        raise ValueError(f"flat or degenerate (extents {np.round(m.extents, 6).tolist()})")
    m.merge_vertices()
    if len(m.faces) > MAX_FACES:
        m = m.simplify_quadric_decimation(face_count=MAX_FACES)
        m.merge_vertices()
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
        trimesh.repair.fix_normals(m)
    if not m.is_watertight:
        pitch = float(m.extents.max()) / 64.0
        vox = m.voxelized(pitch).fill()
        m = vox.marching_cubes
        m.apply_transform(vox.transform)
        if len(m.faces) > MAX_FACES:
            m = m.simplify_quadric_decimation(face_count=MAX_FACES)
            m.merge_vertices()
    if not m.is_watertight:
        m = m.convex_hull
    if m.volume < 0:
        m.invert()
    if m.volume <= 0 or m.extents.min() < 1e-3 * m.extents.max():
        raise ValueError("zero volume or flat after repair")
    m.apply_translation(-m.center_mass)
    _check_mujoco(m)
    return m


def _check_mujoco(mesh: trimesh.Trimesh) -> None:
    """Compile the mesh (scaled to 0.1 m) as MuJoCo will use it; raises ValueError if refused."""
    import mujoco

    s = 0.1 / float(mesh.extents.max())
    spec = mujoco.MjSpec()
    spec.add_mesh(
        name="m",
        uservert=(np.asarray(mesh.vertices) * s).astype(np.float32).reshape(-1).tolist(),
        userface=np.asarray(mesh.faces, np.int32).reshape(-1).tolist(),
    )
    body = spec.worldbody.add_body(name="b")
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="m", density=500)
    try:
        spec.compile()
    except Exception as e:
        raise ValueError(f"MuJoCo refuses the mesh: {e}") from e


@dataclass
class MeshLibrary:
    """Meshes from a folder, canonicalised (origin at the centre of mass, unit-free scale).

    Attributes:
        root: the folder.
        meshes: family name ``mesh:<relpath>`` -> watertight trimesh (original units).
        skipped: list of (relpath, reason) for files that could not be used.
    """

    root: Path
    meshes: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)

    @classmethod
    def from_folder(cls, root: str | Path) -> MeshLibrary:
        """Load every mesh under ``root`` (recursively).

        Raises:
            InputError: ``root`` is not a folder, or it holds no usable mesh.
        """
        root = Path(root)
        if not root.is_dir():
            raise InputError(
                f"--objects {root}: not a folder. Pass a folder of "
                f"{'/'.join(s[1:].upper() for s in MESH_SUFFIXES)} meshes."
            )
        lib = cls(root)
        files = sorted(p for p in root.rglob("*") if p.suffix.lower() in MESH_SUFFIXES)
        for p in files:
            rel = p.relative_to(root).as_posix()
            try:
                lib.meshes[f"mesh:{rel}"] = _load_one(p)
            except Exception as e:  # noqa: BLE001  (any reader/repair failure skips the file)
                lib.skipped.append((rel, f"{type(e).__name__}: {e}"))
                log.warning("skipping unreadable mesh %s: %s", p, e)
        if not lib.meshes:
            found = (
                f"{len(files)} mesh file(s), none usable: {lib.skipped[:5]}"
                if files
                else "no mesh files"
            )
            raise InputError(
                f"--objects {root}: {found}. Expected watertight-able "
                f"meshes with suffixes {list(MESH_SUFFIXES)}."
            )
        return lib


def scale_to_size(
    mesh: trimesh.Trimesh, rng: np.random.Generator, size_range: tuple = (0.06, 0.22)
) -> trimesh.Trimesh:
    """Copy of ``mesh`` uniformly scaled so its largest extent is drawn from ``size_range`` [m]."""
    m = mesh.copy()
    m.apply_scale(rng.uniform(*size_range) / float(m.extents.max()))
    m.apply_translation(-m.center_mass)
    return m
