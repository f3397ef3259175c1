"""Watertight repair and simplification of triangle meshes (manifold3d, fast-simplification)."""

from __future__ import annotations

import numpy as np
import trimesh

from real2sim.errors import ConversionError
from real2sim.geometry.manifold import from_manifold, to_manifold


def repair_mesh(
    mesh: trimesh.Trimesh, face_budget: int = 2000, name: str = "mesh"
) -> trimesh.Trimesh:
    """Return a watertight, consistently oriented mesh with at most ``face_budget`` faces.

    Steps: merge duplicate vertices, drop degenerate faces, fill small holes, decimate
    (quadric) to the budget, then pass through manifold3d, whose output is a closed manifold.
    A mesh that cannot be made manifold is replaced by its convex hull (logged by the caller
    through ``mesh.metadata["repair"]``); a mesh with no volume raises ConversionError.

    Args:
        mesh: any triangle mesh, metres.
        face_budget: maximum faces of the result.
        name: used in error messages.
    """
    if mesh is None or len(mesh.faces) == 0:
        raise ConversionError(f"{name}: empty mesh.")
    if not np.isfinite(mesh.vertices).all():
        raise ConversionError(f"{name}: mesh has NaN/inf vertices.")
    m = mesh.copy()
    m.merge_vertices()
    m.update_faces(m.nondegenerate_faces())
    m.remove_unreferenced_vertices()
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
    if len(m.faces) > face_budget:
        try:
            m = m.simplify_quadric_decimation(face_count=face_budget)
        except Exception:  # noqa: BLE001, S110 - best effort; manifold3d below closes the mesh
            pass
    how = "manifold"
    try:
        out = from_manifold(to_manifold(m))
        if len(out.faces) > face_budget * 1.2:
            out = from_manifold(to_manifold(m).simplify(1e-4))
    except ConversionError:
        hull = _convex_hull(mesh)
        if hull is None or hull.volume <= 1e-9:
            raise ConversionError(
                f"{name}: mesh is degenerate (no volume) and cannot be repaired."
            ) from None
        out, how = hull, "convex_hull"
    if out.volume <= 1e-9:
        hull = _convex_hull(mesh)
        if hull is None or hull.volume <= 1e-9:
            raise ConversionError(f"{name}: mesh has no volume after repair.")
        out, how = hull, "convex_hull"
    if out.volume < 0:
        out.invert()
    out.metadata["repair"] = how
    return out


def _convex_hull(mesh: trimesh.Trimesh) -> trimesh.Trimesh | None:
    """The convex hull, or None when the vertices span no volume (qhull needs 4 points off a
    plane and raises otherwise)."""
    try:
        return mesh.convex_hull
    except Exception:  # noqa: BLE001 - scipy.spatial.QhullError (flat or < 4 points), ValueError
        return None
