"""FCL collision geometry built from vertices (robot links, scene meshes, padded targets)."""

from __future__ import annotations

import numpy as np


def convex_from_vertices(vertices: np.ndarray):
    """FCL convex hull of (N, 3) vertices (geometry frame). Returns (fcl.Convex, hull vertices)."""
    import fcl
    import trimesh

    hull = trimesh.convex.convex_hull(np.asarray(vertices, np.float64))
    faces = np.hstack([np.full((len(hull.faces), 1), 3), hull.faces]).ravel().astype(np.int32)
    return fcl.Convex(
        np.ascontiguousarray(hull.vertices, np.float64), len(hull.faces), faces
    ), np.asarray(hull.vertices)
