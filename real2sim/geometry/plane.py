"""Robust plane fitting (RANSAC + least-squares refit). Pure functions on numpy arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Plane:
    """Plane ``n . x = d`` with unit normal ``n``.

    Attributes:
        normal: (3,) float64 unit normal (same frame as the fitted points).
        offset: d [m].
        inliers: (N,) bool mask over the fitted points.
    """

    normal: np.ndarray
    offset: float
    inliers: np.ndarray

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) points -> (N,) signed distance [m], positive on the normal's side."""
        return np.asarray(points, np.float64) @ self.normal - self.offset

    def flipped(self) -> Plane:
        return Plane(-self.normal, -self.offset, self.inliers)


def refit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through (N, 3) points: returns (unit normal, offset). N >= 3."""
    c = points.mean(axis=0)
    d = points - c
    _, vecs = np.linalg.eigh(d.T @ d)  # the scatter matrix's smallest eigenvector (3 x 3)
    n = vecs[:, 0]
    return n, float(n @ c)


def canonical_sample(points: np.ndarray, m: int) -> np.ndarray:
    """At most ``m`` of (N, 3) ``points`` in an order that depends only on their values: the
    sorted cloud where N <= m, else the ``m`` points of smallest coordinate hash, sorted.

    A pseudo-random subset (the hash mixes the coordinates at 0.1 um) chosen in O(N), so
    results built on it do not depend on the points' order. Returns (min(N, m), 3) float64.
    """
    if len(points) <= m:
        return points[np.lexsort(points.T[::-1])]
    q = np.round(points * 1e7).astype(np.int64).view(np.uint64)
    mix = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9], np.uint64)
    h = q[:, 0] * mix[0] ^ q[:, 1] * mix[1] ^ q[:, 2] * mix[2]
    h ^= h >> np.uint64(31)
    pick = np.argpartition(h, m - 1)[:m]
    sub = points[pick]
    return sub[np.lexsort((*sub.T[::-1], h[pick]))]


def fit_plane_ransac(
    points: np.ndarray,
    threshold: float = 0.01,
    iterations: int = 300,
    seed: int = 0,
    normal_filter=None,
    min_inliers: int = 3,
) -> Plane | None:
    """Fit the dominant plane in a point cloud with RANSAC, then refit on the inliers.

    The result does not depend on the order of the points (candidates are drawn from a
    canonically sorted copy) and moves with the points under rigid motions.

    Args:
        points: (N, 3) float, metres, any frame.
        threshold: inlier distance [m].
        iterations: RANSAC hypotheses.
        seed: RNG seed (same seed, same plane).
        normal_filter: optional callable ``(normal (3,)) -> bool`` that rejects hypotheses
            (e.g. "roughly horizontal"); applied to both sign choices of the normal.
        min_inliers: return None if the best plane has fewer inliers.

    Returns:
        The plane with the most inliers, or None if no hypothesis passes.
    """
    pts = np.asarray(points, np.float64)
    n_pts = len(pts)
    if n_pts < 3:
        return None
    rng = np.random.default_rng(seed)
    best_count, best = -1, None
    # hypotheses are drawn from, and scored on, a canonical sample of at most 20000 points
    # (order invariance without sorting the whole cloud: an HD frame has ~1e6 points)
    sp = canonical_sample(pts, 20000)
    for _ in range(iterations):
        i = rng.choice(len(sp), 3, replace=False)
        a, b, c = sp[i]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n /= norm
        if normal_filter is not None and not (normal_filter(n) or normal_filter(-n)):
            continue
        d = n @ a
        count = int(np.count_nonzero(np.abs(sp @ n - d) < threshold))
        if count > best_count:
            best_count, best = count, (n, d)
    if best is None:
        return None
    n, d = best
    for _ in range(2):  # refit on inliers, twice to settle
        inl = np.abs(pts @ n - d) < threshold
        if inl.sum() < 3:
            return None
        n_new, d_new = refit_plane(pts[inl])
        if n_new @ n < 0:
            n_new, d_new = -n_new, -d_new
        n, d = n_new, d_new
    inl = np.abs(pts @ n - d) < threshold
    if inl.sum() < max(min_inliers, 3):
        return None
    return Plane(n, float(d), inl)


def orient_towards(plane: Plane, viewpoint: np.ndarray) -> Plane:
    """Flip the plane's normal so that ``viewpoint`` (3,) lies on its positive side."""
    return plane if plane.signed_distance(viewpoint[None])[0] >= 0 else plane.flipped()


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose third column is ``normal``; columns 1-2 span the plane."""
    n = normal / np.linalg.norm(normal)
    ref = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(ref, n)
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    return np.stack([x, y, n], axis=1)
