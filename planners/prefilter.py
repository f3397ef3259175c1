"""Bounding-volume prefilter of collision queries: spheres against axis-aligned boxes.

``bounding_sphere`` bounds a robot geometry; ``Obstacles`` holds a set of scene geoms as world
AABB arrays and returns, for many spheres at once, the (sphere, obstacle) pairs that may touch:
the only pairs FCL's narrow phase needs to see (``planners.collision``).
"""

from __future__ import annotations

import numpy as np


def bounding_sphere(kind: str, size: np.ndarray, radius: float) -> tuple[np.ndarray, float]:
    """(centre (3,) in the geometry frame, radius [m]) of a sphere around a robot geometry:
    about the centre of a mesh's bounding box (tighter than about its origin), else about the
    origin."""
    if kind == "mesh" and len(size):
        v = np.asarray(size, np.float64)
        c = (v.min(0) + v.max(0)) / 2
        return c, float(np.linalg.norm(v - c, axis=1).max()) + 1e-6
    return np.zeros(3), float(radius) + 1e-6


class Obstacles:
    """A set of scene geoms as arrays for a sphere prefilter: world AABBs ``lo``, ``hi``
    (M, 3) [m] of the bounded geoms with their FCL objects ``objs``, and the half-spaces
    (normals (H, 3), offsets (H,), objects) apart (they have no AABB)."""

    def __init__(self, pairs):
        boxed = [(g, o) for g, o in pairs if g.kind != "plane"]
        planes = [(g, o) for g, o in pairs if g.kind == "plane"]
        self.objs = [o for _, o in boxed]
        v = [g.world_vertices() for g, _ in boxed]
        self.lo = np.array([x.min(0) for x in v]).reshape(-1, 3)
        self.hi = np.array([x.max(0) for x in v]).reshape(-1, 3)
        self.plane_objs = [o for _, o in planes]
        self.normals = np.array([g.geometry.n for g, _ in planes], np.float64).reshape(-1, 3)
        self.offsets = np.array([g.geometry.d for g, _ in planes], np.float64).reshape(-1)

    def near(
        self, centres: np.ndarray, radii: np.ndarray, mask: np.ndarray | None = None
    ) -> list[tuple[int, object]]:
        """(sphere index, obstacle object) pairs whose sphere ((S, 3) centres, (S,) radii [m])
        reaches the obstacle's AABB (or its half-space): the only pairs that can collide.
        ``mask``: optional (S, M) bool, which boxed obstacles each sphere is tested against
        (half-spaces: all)."""
        out = []
        if len(self.objs):
            d = np.clip(centres[:, None, :], self.lo[None], self.hi[None]) - centres[:, None, :]
            near = np.einsum("smk,smk->sm", d, d) <= (radii * radii)[:, None]
            i, j = np.nonzero(near & mask if mask is not None else near)
            out = [(a, self.objs[b]) for a, b in zip(i.tolist(), j.tolist())]
        if len(self.plane_objs):
            i, j = np.nonzero(centres @ self.normals.T - radii[:, None] <= self.offsets[None])
            out += [(a, self.plane_objs[b]) for a, b in zip(i.tolist(), j.tolist())]
        return out
