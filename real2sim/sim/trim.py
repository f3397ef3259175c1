"""Convex parts split where they bridge into a neighbouring body: pure geometry on numpy/scipy.

CoACD approximates each object by at most ``max_convex_hull`` convex parts, each the hull of a
piece of the mesh. Where a piece is concave (a ragged decoded surface, a curved flank), its hull
spans the air in the concavity, and where a neighbour stands in that air the two bodies overlap
though their meshes do not. MuJoCo pushes the overlap apart in the first steps. Measured on a
coda reconstruction of a fixed-set bin (container scene 5, view 1): parts reached 5-24 mm deep
into neighbouring objects and the bin whose meshes they did not touch; 9 of 11 bodies left
their place. CoACD itself gets tight enough only at settings that take about 18 CPU-s per
object (threshold 0.05, 24 hulls, against 3 s at the defaults), so the parts that intrude are
split here instead, and only those.

:func:`split_parts`: a part into which another body's surface reaches deeper than ``tolerance``
is replaced by the hulls of the object's own surface points in it, split in two across their
longest axis at the intruding points, recursively (at most ``max_depth`` times), until no
neighbour reaches in or a piece is too small to split, and kept where that takes the deepest
intrusion at least ``tolerance`` back. The pieces keep every own surface point
of the part (the two halves share a band ``band`` wide at the cut), so they still cover the
object to the sampling of its surface; only the air the neighbour stands in goes.

Arrays are (N, 3) float64, metres, world frame.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError, cKDTree


def surface_points(mesh: trimesh.Trimesh) -> np.ndarray:
    """(N, 3) points on ``mesh``'s surface: its vertices and triangle centroids (deterministic;
    a repaired mesh's triangles are a few millimetres across)."""
    return np.vstack([np.asarray(mesh.vertices), np.asarray(mesh.triangles_center)])


def surface_normals(mesh: trimesh.Trimesh) -> np.ndarray:
    """(N, 3) outward unit normals at :func:`surface_points` (vertex, then face normals)."""
    return np.vstack([np.asarray(mesh.vertex_normals), np.asarray(mesh.face_normals)])


def inside_solid(tree: cKDTree, pts: np.ndarray, normals: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(M,) bool: points ``q`` behind the nearest of a mesh's surface points ``pts`` (indexed by
    ``tree``) along its outward normal, i.e. inside the solid (exact for a point near a smooth
    surface; a cheap stand-in for ray parity)."""
    if not len(q):
        return np.zeros(0, bool)
    _, k = tree.query(q)
    return np.einsum("ij,ij->i", q - pts[k], normals[k]) < 0


def fixed_points(
    fixed: list[trimesh.Trimesh], boxes: np.ndarray, spacing: float, cap: int = 500_000
) -> np.ndarray:
    """(N, 3) points on the surfaces of the environment's convex parts ``fixed`` that meet one of
    ``boxes`` ((B, 2, 3) bounds [m]), about one per ``spacing``^2 of surface, every triangle at
    least one (seeded: the same every call)."""
    fb = np.array([np.asarray(part.bounds) for part in fixed]).reshape(-1, 2, 3)
    bx = np.asarray(boxes, np.float64).reshape(-1, 2, 3)
    meet = np.all(
        (fb[:, None, 0] <= bx[None, :, 1]) & (bx[None, :, 0] <= fb[:, None, 1]), axis=2
    ).any(axis=1)
    tris = [np.asarray(part.triangles) for part, m in zip(fixed, meet) if m]
    if not tris:
        return np.zeros((0, 3))
    t = np.concatenate(tris)
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    n = np.maximum(1, np.ceil(area / spacing**2)).astype(np.int64)
    if n.sum() > cap:
        n = np.maximum(1, (n * cap / n.sum()).astype(np.int64))
    k = np.repeat(np.arange(len(t)), n)
    r = np.random.default_rng(0).random((len(k), 2))
    a, b = np.sqrt(r[:, 0:1]), r[:, 1:2]
    tk = t[k]
    return (1 - a) * tk[:, 0] + a * (1 - b) * tk[:, 1] + a * b * tk[:, 2]


def _depth_inside(eq: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(N,) how far [m] each point lies inside the convex hull with facet equations ``eq``
    ((F, 4): outward unit normal, offset); negative outside."""
    return -np.max(pts @ eq[:, :3].T + eq[:, 3], axis=1)


def _hull(pts: np.ndarray):
    try:
        return ConvexHull(pts)
    except (QhullError, ValueError):
        return None


def _split(own: np.ndarray, near: np.ndarray, tolerance: float, band: float, depth: int):
    """The hulls (scipy ConvexHull) covering ``own`` (M, 3), split until no point of ``near``
    lies deeper than ``tolerance`` inside one (or ``depth`` runs out)."""
    hull = _hull(own)
    if hull is None:
        return []
    dn = _depth_inside(hull.equations, near) if len(near) else np.zeros(0)
    inside = dn > tolerance
    if depth == 0 or not inside.any() or len(own) < 16:
        return [hull]
    centred = own - own.mean(0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    cut = float(np.median(near[inside] @ axis))
    s = own @ axis
    lo, hi = float(s.min()), float(s.max())
    if not lo + band < cut < hi - band:  # the intrusion at an end: cut in the middle
        cut = float(np.median(s))
    a, b = own[s <= cut + band / 2], own[s >= cut - band / 2]
    if len(a) < 4 or len(b) < 4 or len(a) == len(own) or len(b) == len(own):
        return [hull]
    keep = near[dn > -band]
    return _split(a, keep, tolerance, band, depth - 1) + _split(b, keep, tolerance, band, depth - 1)


def split_parts(
    parts: list[list[trimesh.Trimesh]],
    meshes: list[trimesh.Trimesh],
    fixed: list[trimesh.Trimesh] | None = None,
    tolerance: float = 0.002,
    band: float = 0.002,
    max_depth: int = 3,
    max_parts: int = 32,
    spacing: float = 0.003,
) -> tuple[list[list[trimesh.Trimesh]], int]:
    """Split the convex parts of each object that another body reaches into (module docstring).

    Args:
        parts: per object, its convex parts (trimesh, world frame).
        meshes: per object, the watertight mesh the parts approximate (same order).
        fixed: the fixed environment's convex parts, reached into as well (their surfaces
            sampled about every ``spacing`` [m]); None: objects only.
        tolerance: a neighbour's surface point deeper than this inside a part [m] intrudes.
        band: the two halves of a split share the own points this close to the cut [m].
        max_depth: splits per part at most (2**max_depth pieces).
        max_parts: no split that would give an object more parts than this.
        spacing: sampling of the environment's surfaces [m].

    A split is kept only where it takes at least ``tolerance`` off the deepest intrusion (where
    the meshes themselves overlap, no split can part them: the separation step's job).

    Returns:
        (the parts, split where intruded; the number of parts split). The inputs are unchanged.
    """
    pts = [surface_points(m) for m in meshes]
    solid: dict[int, tuple] = {}  # object -> (KD-tree, normals), built where first needed
    bounds = [np.asarray(m.bounds) for m in meshes]
    env = np.zeros((0, 3))
    if fixed and any(parts):
        boxes = np.array(
            [np.asarray(p.bounds) + [[-band] * 3, [band] * 3] for ps in parts for p in ps]
        )
        env = fixed_points(fixed, boxes, spacing)
    out, n_split = [], 0
    for i, own_parts in enumerate(parts):
        new = []
        if not own_parts:
            out.append(new)
            continue
        # what can reach into this object's parts: the points in their bounding box
        pb = np.vstack([np.asarray(p.bounds) for p in own_parts])
        olo, ohi = pb.min(0) - band, pb.max(0) + band
        around = [pts[j] for j in range(len(meshes)) if j != i and _boxes_meet(olo, ohi, bounds[j])]
        around = _within(np.vstack([env, *around]), olo, ohi)
        for p in own_parts:
            lo, hi = np.asarray(p.bounds)
            q = _within(around, lo - band, hi + band)
            eq = _hull(np.asarray(p.vertices)) if len(q) else None
            d = _depth_inside(eq.equations, q) if eq is not None else np.zeros(0)
            deep = d > tolerance
            if deep.any():
                # what lies inside the object's own solid no split can leave out (the meshes
                # overlap: the separation step's job)
                keep = ~deep
                if i not in solid:
                    solid[i] = (cKDTree(pts[i]), surface_normals(meshes[i]))
                tree, nrm = solid[i]
                keep[deep] = ~inside_solid(tree, pts[i], nrm, q[deep])
                q, d = q[keep], d[keep]
            if not (d > tolerance).any():
                new.append(p)
                continue
            d0 = float(d.max())
            own = _within(pts[i], lo - band, hi + band)
            own = own[_depth_inside(eq.equations, own) > -band]
            pieces = _split(own, q, tolerance, band, max_depth) if len(own) >= 4 else []
            d1 = max((float(_depth_inside(h.equations, q).max()) for h in pieces), default=d0)
            left = len(own_parts) - len(new) - 1  # parts of this object still to come
            if len(pieces) <= 1 or d1 > d0 - tolerance or len(new) + len(pieces) + left > max_parts:
                # no split helps (the meshes themselves overlap: splitting cannot part them),
                # or the object has used up its parts
                new.append(p)
                continue
            n_split += 1
            new.extend(_hull_mesh(h) for h in pieces)
        out.append(new)
    return out, n_split


def _within(pts: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The rows of (N, 3) ``pts`` inside the box [lo, hi]."""
    return pts[np.all((pts >= lo) & (pts <= hi), axis=1)]


def _hull_mesh(h) -> trimesh.Trimesh:
    """A scipy ConvexHull as a closed trimesh, triangles wound outward (Qhull's own facets:
    no second hull computation)."""
    tri = h.simplices.copy()
    p = h.points
    n = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    flip = np.einsum("ij,ij->i", n, h.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, ::-1]
    used = np.unique(tri)
    remap = np.full(len(p), -1, np.int64)
    remap[used] = np.arange(len(used))
    return trimesh.Trimesh(p[used], remap[tri], process=False)


def _boxes_meet(lo: np.ndarray, hi: np.ndarray, bounds: np.ndarray) -> bool:
    return bool(np.all(lo <= bounds[1]) and np.all(bounds[0] <= hi))
