"""Static stability of a body on a flat support, and the foot that gives it a base where it has
none.

An object in a photographed scene is at rest, so its centre of mass lies over its base. Two
steps of the pipeline can break this:

* completion only guesses the hidden part: a rounded object whose front was carved by free
  space but whose back is a full prism, or an object whose bottom was cut by an undetected shelf
  board, meets the support at a point or a sliver away from under its centre of mass;
* convex decomposition: CoACD cuts an object into vertical slices whose bottoms can be slivers,
  so a body whose mesh stands on a full base touches its support at two points in simulation.

Either way the body rolls or topples off its board (most of the shelf scenes that failed the
reliability soak). ``foot_part`` returns the extra convex collision part that gives the body the
smallest flat base that carries it: the prism from the lowest point up to height ``h`` under the
convex hull of the mesh's cross-section at ``h`` (and of its lowest vertices), for the smallest
``h`` at which that polygon holds the centre of mass's projection with a margin. The visual mesh
and the mass properties are left as they are; the foot stays within the mesh's footprint at
height ``h`` (at most 5 cm and half the body's height) and fills only what lies under it (a
rounded or slanted bottom). A body at rest in the photograph stands on a base that carries it, so
the only limit on ``h`` is that the foot must not replace the body's top. ``parts_supported`` says whether a body needs one.

Pure functions on numpy arrays and trimesh meshes; world frame, metres, z up. Convex hulls with
scipy (qhull).
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

FOOT_HEIGHTS = (0.0, 0.0025, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.025, 0.03, 0.04, 0.05)  # [m] h


def section_points(mesh: trimesh.Trimesh, z: float) -> np.ndarray:
    """(P, 2) float64 xy [m] where the mesh's edges cross the plane at height ``z``."""
    v = np.asarray(mesh.vertices, np.float64)
    e = mesh.edges_unique
    za, zb = v[e[:, 0], 2], v[e[:, 1], 2]
    cross = (za - z) * (zb - z) < 0
    if not cross.any():
        return np.zeros((0, 2))
    a, b = v[e[cross, 0]], v[e[cross, 1]]
    t = ((z - a[:, 2]) / (b[:, 2] - a[:, 2]))[:, None]
    return (a + t * (b - a))[:, :2]


def _hull(xy: np.ndarray) -> ConvexHull | None:
    if len(xy) < 3:
        return None
    try:
        return ConvexHull(xy)
    except QhullError:  # collinear: a line contact carries nothing
        return None


def inside(hull: ConvexHull | None, xy: np.ndarray, margin: float) -> bool:
    """Whether ``xy`` (2,) lies in the convex polygon ``hull`` at least ``margin`` [m] from its
    edges (False for no polygon)."""
    if hull is None:
        return False
    # qhull's equations: a . x + b <= 0 inside, with unit normals a
    return bool((hull.equations[:, :2] @ xy + hull.equations[:, 2] <= -margin).all())


def base_xy(vertices: np.ndarray, band: float = 0.002) -> np.ndarray:
    """(P, 2) xy [m] of the vertices ((N, 3) [m]) within ``band`` [m] of the lowest one: where
    the body touches a flat support under it."""
    v = np.asarray(vertices)
    return v[v[:, 2] <= v[:, 2].min() + band, :2]


def parts_supported(
    parts: list[trimesh.Trimesh], com: np.ndarray, margin: float = 0.004, band: float = 0.002
) -> bool:
    """Whether convex parts, resting on a flat support at their lowest vertex, carry the centre
    of mass ``com`` (3,) [m]: it lies ``margin`` [m] inside the hull of their lowest vertices."""
    if not parts:
        return False
    v = np.vstack([np.asarray(p.vertices) for p in parts])
    return inside(_hull(base_xy(v, band)), np.asarray(com)[:2], margin)


def foot_part(
    mesh: trimesh.Trimesh,
    com: np.ndarray,
    margin: float = 0.004,
    band: float = 0.002,
    thickness: float = 0.005,
    max_fraction: float = 0.5,
) -> tuple[trimesh.Trimesh, float] | None:
    """The convex foot that carries the centre of mass (see the module docstring).

    Args:
        mesh: the body's mesh, world frame, metres (resting on its lowest point).
        com: (3,) centre of mass [m], world frame.
        margin: the centre of mass must lie this far inside the foot's polygon [m].
        band: vertices this close above the lowest point are the mesh's own base [m].
        thickness: height of a foot under a base that already carries the body (h = 0) [m].
        max_fraction: ``h`` is at most this share of the body's height (and at most 5 cm): the
            foot may replace the lower half of a body, never its top.

    Returns:
        (foot, h): a convex prism from the lowest point to ``max(h, thickness)`` above it, and
        ``h`` [m]; None when no ``h`` gives a polygon that carries the centre of mass.
    """
    v = np.asarray(mesh.vertices, np.float64)
    z0, height = float(v[:, 2].min()), float(np.ptp(v[:, 2]))
    base = base_xy(v, band)
    xy = np.asarray(com, np.float64)[:2]
    for h in FOOT_HEIGHTS:
        if h > max_fraction * height:
            break
        hull = _hull(np.vstack([base, section_points(mesh, z0 + h)]) if h > 0 else base)
        if not inside(hull, xy, margin):
            continue
        ring = hull.points[hull.vertices]
        top = z0 + max(h, thickness)
        prism = trimesh.Trimesh(
            np.vstack([np.c_[ring, np.full(len(ring), z0)], np.c_[ring, np.full(len(ring), top)]])
        )
        return prism.convex_hull, h
    return None
