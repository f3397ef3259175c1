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

    hv, tri = _hull(np.frombuffer(data, np.float64).reshape(n, 3))
    faces = np.hstack([np.full((len(tri), 1), 3), tri]).ravel().astype(np.int32)
    hv.flags.writeable = False
    return fcl.Convex(np.ascontiguousarray(hv), len(tri), faces), hv


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull of (N, 3) points: its (H, 3) vertices and (F, 3) int triangles wound
    outward. Qhull directly (a fifth of trimesh's time, which repairs and caches a mesh
    around the same call); trimesh for input Qhull rejects as flat."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        h = ConvexHull(points)
    except QhullError:
        import trimesh

        t = trimesh.convex.convex_hull(points)
        return np.array(t.vertices, np.float64), np.array(t.faces, np.int64)
    tri = h.simplices.copy()
    a, b, c = (points[tri[:, i]] for i in range(3))
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), h.equations[:, :3]) < 0
    tri[inward] = tri[inward][:, ::-1]
    keep = np.unique(tri)  # every hull vertex is on a triangle
    remap = np.full(len(points), -1, np.int64)
    remap[keep] = np.arange(len(keep))
    return np.array(points[keep], np.float64), remap[tri]


def padded_vertices(vertices: np.ndarray, pad: float) -> np.ndarray:
    """(H, 3) vertices of the convex hull of (N, 3) ``vertices`` moved out by ``pad`` [m]: each
    along its angle-weighted normal, so far that it leaves every face it is on by at least
    ``pad`` (at most 3 ``pad`` from where it was, at a sharp vertex; a box grows by exactly
    ``pad`` on each side). Unlike pushing vertices out from the centroid, a thin part gains
    ``pad`` across its thin side too. Measured: every surface point of a CoACD part of a
    reconstruction lies ``pad`` (to 0.01 mm) inside the grown hull; of an irregular flat hull
    of random points, at least half of ``pad``. A hull costs ~2 ms (a Minkowski sum with 26
    directions, ~9 ms)."""
    hv, tri = _hull(np.asarray(vertices, np.float64).reshape(-1, 3))
    corners = hv[tri]  # (F, 3, 3)
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-18)
    e1 = np.roll(corners, -1, axis=1) - corners  # each corner's two edges
    e2 = np.roll(corners, 1, axis=1) - corners
    cosang = np.einsum("fij,fij->fi", e1, e2) / np.maximum(
        np.linalg.norm(e1, axis=2) * np.linalg.norm(e2, axis=2), 1e-18
    )
    angle = np.arccos(np.clip(cosang, -1.0, 1.0))  # (F, 3) the triangle's angle at each corner
    vn = np.zeros_like(hv)
    np.add.at(vn, tri.ravel(), (angle[..., None] * n[:, None, :]).reshape(-1, 3))
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-18)
    off = np.ones(len(hv))  # the smallest cosine between a vertex's normal and its faces'
    np.minimum.at(off, tri.ravel(), np.einsum("ij,ij->i", vn[tri.ravel()], np.repeat(n, 3, axis=0)))
    return hv + vn * (pad / np.clip(off, 1.0 / 3.0, 1.0))[:, None]
