"""trimesh <-> manifold3d conversion: the exact booleans (union, difference, intersection) the
backends and the conversion use on watertight meshes (metres, any frame)."""

from __future__ import annotations

import numpy as np
import trimesh

from real2sim.errors import ConversionError


def to_manifold(mesh: trimesh.Trimesh):
    """trimesh -> manifold3d.Manifold (raises ConversionError if it is not a closed 2-manifold)."""
    import manifold3d as m3d

    try:
        man = m3d.Manifold(
            m3d.Mesh(
                vert_properties=np.asarray(mesh.vertices, np.float32),
                tri_verts=np.asarray(mesh.faces, np.uint32),
            )
        )
    except Exception as e:  # noqa: BLE001 - manifold3d >= 4 raises ManifoldError, older returns a status
        raise ConversionError(f"mesh is not a closed manifold ({e})") from None
    if man.status() != m3d.Error.NoError or man.is_empty():
        raise ConversionError(f"mesh is not a closed manifold ({man.status()})")
    return man


def from_manifold(man) -> trimesh.Trimesh:
    m = man.to_mesh()
    return trimesh.Trimesh(
        np.asarray(m.vert_properties[:, :3], np.float64),
        np.asarray(m.tri_verts, np.int64),
        process=True,
    )
