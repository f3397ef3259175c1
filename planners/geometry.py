"""FCL collision geometry built from vertices (robot links, scene meshes, padded targets)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def convex_from_vertices(vertices: np.ndarray):
    """FCL convex hull of (N, 3) vertices (geometry frame). Returns (fcl.Convex, hull vertices
    (H, 3), read-only).

    Hulls are cached by the vertices' bytes (the K samples of a scene share most of their
    meshes: 85 distinct of 496 in a hidden-family scene), and one FCL geometry serves every
    object built on it (FCL geometries are immutable)."""
    v = np.ascontiguousarray(vertices, np.float64).reshape(-1, 3)
    return _cached_hull(v.tobytes(), len(v))


@lru_cache(maxsize=4096)
def _cached_hull(data: bytes, n: int):
    import fcl
    import trimesh

    hull = trimesh.convex.convex_hull(np.frombuffer(data, np.float64).reshape(n, 3))
    faces = np.hstack([np.full((len(hull.faces), 1), 3), hull.faces]).ravel().astype(np.int32)
    hv = np.array(hull.vertices, np.float64)
    hv.flags.writeable = False
    return fcl.Convex(np.ascontiguousarray(hv), len(hull.faces), faces), hv
