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


def box_half_extents(kind: str, size: np.ndarray, radius: float) -> np.ndarray:
    """(3,) half extents [m] of a box about the ``bounding_sphere`` centre of a robot geometry
    that holds it, in its own frame, 1 um larger on every side (as the sphere): about a
    mesh's vertices, a box's own extents (``size``: full extents), else the sphere's cube."""
    c, r = bounding_sphere(kind, size, radius)
    if kind == "mesh" and len(size):
        v = np.asarray(size, np.float64).reshape(-1, 3)
        return np.abs(v - c).max(axis=0) + 1e-6
    if kind == "box":
        return np.asarray(size, np.float64).reshape(3) / 2 + 1e-6
    return np.full(3, r)


def world_half_extents(P: np.ndarray, e: np.ndarray) -> np.ndarray:
    """(..., G, 3) half extents [m] of the world axis-aligned boxes around oriented boxes of
    half extents ``e`` (G, 3) at poses ``P`` (..., G, 4, 4): |R| e (each holds its box, about
    the same centre)."""
    return (np.abs(P[..., :3, :3]) @ e[:, :, None])[..., 0]


def boxes_apart(ca: np.ndarray, ea: np.ndarray, cb: np.ndarray, eb: np.ndarray) -> np.ndarray:
    """(P,) bool: the axis-aligned boxes a and b ((P, 3) centres and half extents [m]) of each
    pair are apart along some axis (what they hold cannot touch)."""
    return (np.abs(ca - cb) > ea + eb).any(axis=1)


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
        self._loT, self._hiT = np.ascontiguousarray(self.lo.T), np.ascontiguousarray(self.hi.T)
        self.mid, self.half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2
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
        _, s, j = self.near_many(centres[None], radii, mask)
        return [(a, self.all_objs[b]) for a, b in zip(s.tolist(), j.tolist())]

    @property
    def all_objs(self) -> list:
        """The boxed obstacles' objects, then the half-spaces' (the indices of ``near_many``)."""
        return self.objs + self.plane_objs

    def near_many(
        self, centres: np.ndarray, radii: np.ndarray, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``near`` for N states at once: spheres (N, S, 3) centres, (S,) radii [m], ``mask``
        (S, M) or None. Returns int arrays (state, sphere, obstacle) of the pairs, sorted by
        state; obstacle indexes ``all_objs`` (boxed first, half-spaces after).

        Each sphere's box swept over the N states is tested against the obstacles' boxes
        first; only the pairs that overlap are tested state by state."""
        out = []
        if len(self.objs):
            lo = centres.min(axis=0) - radii[:, None]  # (S, 3) swept boxes
            hi = centres.max(axis=0) + radii[:, None]
            cand = np.ones((len(radii), len(self.objs)), dtype=bool)  # (S, M) boxes overlap
            loT, hiT = self._loT, self._hiT
            for a in range(3):  # per axis (``all`` over a trailing axis of 3 is slow)
                cand &= (lo[:, a, None] <= hiT[a]) & (hi[:, a, None] >= loT[a])
            if mask is not None:
                cand &= mask
            si, mi = np.nonzero(cand)
            c = centres[:, si]  # (N, P, 3)
            d = np.maximum(self.lo[mi] - c, 0.0) + np.maximum(c - self.hi[mi], 0.0)
            n, p = np.nonzero(np.einsum("npk,npk->np", d, d) <= radii[si] ** 2)
            out.append((n, si[p], mi[p]))
        if len(self.plane_objs):
            n, s, h = np.nonzero(centres @ self.normals.T - radii[None, :, None] <= self.offsets)
            out.append((n, s, h + len(self.objs)))
        if not out:
            e = np.zeros(0, dtype=np.int64)
            return e, e, e
        if len(out) == 1:
            return out[0]
        n, s, j = (np.concatenate(x) for x in zip(*out))
        order = np.argsort(n, kind="stable")
        return n[order], s[order], j[order]

    def boxes_apart(self, c: np.ndarray, e: np.ndarray, j: np.ndarray) -> np.ndarray:
        """(P,) bool: the axis-aligned boxes ((P, 3) centres ``c``, half extents ``e`` [m])
        are apart from obstacles ``j`` (P,) (indices of ``all_objs``: a half-space is never
        apart)."""
        if not len(self.objs):
            return np.zeros(len(j), dtype=bool)
        box = j < len(self.objs)
        jb = np.where(box, j, 0)
        return boxes_apart(c, e, self.mid[jb], self.half[jb]) & box

    def gaps(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """(N,) the smallest gap [m] (0 where they overlap) between N states' spheres ((N, S, 3)
        centres, (S,) radii) and these obstacles' AABBs and half-spaces: a lower bound of the
        distance between what the spheres hold and the obstacles; inf when there is nothing."""
        out = np.full(len(centres), np.inf)
        if centres.shape[1] == 0:
            return out
        if len(self.objs):
            d2 = np.zeros((*centres.shape[:2], len(self.objs)))
            for a in range(3):  # per axis: (N, S, M) arrays
                c = centres[:, :, a, None]
                d = np.maximum(self.lo[:, a] - c, 0.0) + np.maximum(c - self.hi[:, a], 0.0)
                d2 += d * d
            out = np.minimum(out, (np.sqrt(d2) - radii[None, :, None]).min(axis=(1, 2)))
        if len(self.plane_objs):
            g = centres @ self.normals.T - radii[None, :, None] - self.offsets
            out = np.minimum(out, g.min(axis=(1, 2)))
        return np.maximum(out, 0.0)
