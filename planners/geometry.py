"""FCL collision geometry built from vertices (robot links, scene meshes, padded targets)."""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np

#: the 26 unit directions to the faces, edges and corners of a cube; every unit vector is within
#: ``_COVER`` (its cosine) of one of them
_DIRS = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], np.float64)
_DIRS /= np.linalg.norm(_DIRS, axis=1, keepdims=True)
_COVER = 0.886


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


def padded_vertices(vertices: np.ndarray, pad: float) -> np.ndarray:
    """(26 N, 3) points whose convex hull holds the (N, 3) vertices' hull grown by ``pad`` [m]
    in every direction (each face pushed out by at least ``pad``, no vertex by more than 1.13
    ``pad``): the Minkowski sum with 26 directions scaled to cover the sphere. Unlike pushing
    vertices out from the centroid, a thin part gains ``pad`` across its thin side too."""
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    return (v[:, None, :] + (pad / _COVER) * _DIRS[None]).reshape(-1, 3)
