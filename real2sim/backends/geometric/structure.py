"""Structure rules of step 4: which segment is an object, fixed structure, or nothing.

Before completion a segment is dropped when it is a remnant of its support's surface
(``is_surface_remnant``); a piece of a wall seen outside its rectangle (``wall_of_sheet``) is
not completed either, and becomes a fixed slab on that wall's plane (``slabs.sheet_slab``).
After completion ``classify_segment`` applies, in this order: a piece of structure
(``is_structure_piece``) -> fixed "wall"; a bin seen whole (``is_container``) -> fixed
"container"; larger than ``max_object_size`` and not resting on its support
(``rests_on_support``), or larger than ``max_free_size`` -> fixed "mesh"; thinner than
``min_thickness`` (``is_too_thin``: flat objects lying down may be thinner) -> dropped; else a
free "object". What a segment is, not its size, makes it
fixed: a large box standing on the table beside background structure stays a free object. Points are (M, 3) float64, metres, world frame (+z up).
"""

from __future__ import annotations

import numpy as np
import trimesh

from real2sim.backends.geometric.config import ContainerConfig, GeometricConfig
from real2sim.backends.geometric.planes import EnvPlane

__all__ = [
    "classify_segment",
    "container_shell",
    "is_container",
    "is_structure_piece",
    "is_surface_remnant",
    "is_too_thin",
    "panel_position",
    "plan_width",
    "rests_on_support",
    "wall_of_sheet",
]


def is_surface_remnant(
    points: np.ndarray, support_z: float, supported: bool, cfg: GeometricConfig
) -> bool:
    """Whether a segment's visible points (95th percentile) rise less than
    ``cfg.filters.min_height`` above the support seen under it (sensor noise on the surface, a
    bevelled edge): never true where no support was seen (``supported`` False), nor for a thin
    object lying flat (they rise at least ``cfg.filters.thin_height`` and half of them lie
    within the surface clearance: pixels the environment kept off the surface because they
    are raised and of another colour, ``environment.thin_object_pixels``; sensor noise above
    the surface lies above the clearance).

    Args:
        points: (M, 3) float64 visible points, metres, world frame.
        support_z: the support's top height [m].
    """
    if not supported:
        return False
    h = points[:, 2] - support_z
    top = np.percentile(h, 95)
    if top >= cfg.filters.min_height:
        return False
    f = cfg.filters
    thin = f.thin_height > 0 and top >= f.thin_height
    return not (thin and (h < cfg.environment.surface_clearance).mean() >= 0.5)


def is_too_thin(extents: np.ndarray, cfg: GeometricConfig) -> bool:
    """Whether a completed mesh with (3,) bounding-box ``extents`` [m] (x, y, z) is too thin to
    be an object: its smallest side under ``cfg.filters.min_thickness`` (a sliver), except a
    flat object lying on its support (its height the smallest side, at least
    ``cfg.filters.min_flat_thickness``, and at least 2 cm across in plan: a pen, a phone;
    completed from a support plane fitted a few millimetres above the local surface it can
    come out thinner than it is)."""
    f = cfg.filters
    if extents.min() >= f.min_thickness:
        return False
    flat = extents[2] <= extents[:2].min() and extents[:2].min() >= 0.02
    return not (flat and extents[2] >= f.min_flat_thickness)


def wall_of_sheet(
    points: np.ndarray, walls: list[EnvPlane], cfg: GeometricConfig
) -> EnvPlane | None:
    """The first of the ``walls`` whose plane holds 90 % of a segment's (M, 3) points [m]
    within ``cfg.filters.wall_sheet``: the segment is a part of that wall seen outside its
    rectangle (a side panel's front edge between boards); None if no wall's does."""
    for w in walls:
        if np.percentile(np.abs(w.plane.signed_distance(points)), 90) < cfg.filters.wall_sheet:
            return w
    return None


def rests_on_support(
    points: np.ndarray, mesh: trimesh.Trimesh, support: EnvPlane | None, cfg: GeometricConfig
) -> bool:
    """Whether a completed segment stands on the support seen under it like an object: its
    mesh's base within ``cfg.filters.resting_gap`` of the support's top and 90 % of its
    visible points over the support's patch (within ``cfg.support.patch_margin``). Background
    structure (a cabinet behind the table, a room wall, furniture beyond the workspace) has no
    support under it, or reaches below its top or beyond its patch.

    Args:
        points: (M, 3) float64 visible points, metres, world frame.
        mesh: its completed mesh (world frame).
        support: the support plane under it, or None.
    """
    if support is None:
        return False
    base = float(mesh.bounds[0, 2])
    if abs(base - support.height) > cfg.filters.resting_gap:
        return False
    over = support.contains_xy(points[:, :2], margin=cfg.support.patch_margin)
    return bool(over.mean() >= 0.9)


def classify_segment(
    points: np.ndarray,
    mesh: trimesh.Trimesh | None,
    support: EnvPlane | None,
    camera_xy: np.ndarray,
    cfg: GeometricConfig,
) -> str | None:
    """What a completed segment is: "object" (a free body), the kind of a fixed environment part
    ("wall": a piece of structure; "container": a bin seen whole; or "mesh": larger than
    ``cfg.filters.max_object_size`` without resting on its support like an object, or larger
    than ``cfg.filters.max_free_size``), or None (dropped: nothing was completed, or thinner
    than ``cfg.filters.min_thickness``). The tests run in this order; the structure test comes
    before the thickness test, as a thin panel is still an obstacle.

    Args:
        points: (M, 3) float64 visible points of the segment, metres, world frame.
        mesh: its completed mesh (world frame), or None.
        support: the support plane under it, or None.
        camera_xy: (2,) the camera centre's horizontal position [m], world frame.
    """
    if mesh is None or len(mesh.faces) == 0:
        return None
    ext = mesh.extents
    if is_structure_piece(points, support, camera_xy, cfg):
        return "wall"
    if is_container(points, float(mesh.bounds[0, 2]), cfg):
        return "container"
    f = cfg.filters
    if ext.max() > f.max_free_size or (
        ext.max() > f.max_object_size and not rests_on_support(points, mesh, support, cfg)
    ):
        return "mesh"
    if is_too_thin(ext, cfg):
        return None
    return "object"


def plan_width(xy: np.ndarray, n_dirs: int = 90, q: float = 5.0) -> float:
    """Smallest width of (N, 2) points over ``n_dirs`` horizontal directions, each measured
    between the ``q`` and ``100 - q`` percentiles (robust to stray points) [m]."""
    c = xy - xy.mean(axis=0)
    a = np.linspace(0.0, np.pi, n_dirs, endpoint=False)
    t = c @ np.stack([np.cos(a), np.sin(a)])
    lo, hi = np.percentile(t, [q, 100 - q], axis=0)
    return float((hi - lo).min())


def _edges(support: EnvPlane) -> list[tuple[np.ndarray, np.ndarray]]:
    c = support.corners[:, :2]
    return [(c[i], c[(i + 1) % 4]) for i in range(4)]


def _edge_distance(p: np.ndarray, edge) -> float:
    a, b = edge
    t = np.clip((p - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def panel_position(
    support: EnvPlane,
    xy: np.ndarray,
    normal_xy: np.ndarray,
    camera_xy: np.ndarray,
    within: float,
    max_angle: float = np.deg2rad(25),
) -> bool:
    """Whether a vertical piece centred at (2,) ``xy`` [m] with horizontal plane normal
    ``normal_xy`` stands where a panel of ``support``'s structure does: along a side or the back
    edge (within ``within`` [m] of it or beyond it, its plane parallel to it, up to
    ``max_angle`` [rad]), or at a front corner (within ``within`` of the front edge and of a side
    edge: a side panel's front face). The front edge is the one nearest the camera."""
    edges = _edges(support)
    front = min(range(4), key=lambda i: _edge_distance(camera_xy, edges[i]))
    nrm = normal_xy / max(np.linalg.norm(normal_xy), 1e-12)
    dist = [_edge_distance(xy, e) for e in edges]
    outside = not support.contains_xy(xy[None])[0]
    nearest = int(np.argmin(dist))
    for i in range(4):
        # near the edge, or beyond it (the board was seen only in part: the panel stands
        # behind or beside the patch)
        if i == front or (dist[i] > within and not (outside and i == nearest)):
            continue
        a, b = edges[i]
        along = (b - a) / max(np.linalg.norm(b - a), 1e-12)
        if abs(nrm @ np.array([-along[1], along[0]])) >= np.cos(max_angle):
            return True  # parallel to a side or the back edge
    sides = ((front + 1) % 4, (front + 3) % 4)
    return dist[front] <= within and any(dist[i] <= within for i in sides)


def is_structure_piece(
    points: np.ndarray, support: EnvPlane | None, camera_xy: np.ndarray, cfg: GeometricConfig
) -> bool:
    """Whether a segment is a piece of fixed structure rather than a free object.

    Shelf side and back panels and bin walls are often seen in pieces between the objects, too
    small to be detected as walls, and each piece becomes a segment. As free bodies they are
    slabs a few millimetres to 3 cm thick standing on edge, which fall over; kept as fixed
    environment they are what they are. A segment is such a piece when its visible points rise
    at least ``sheet_min_height`` and form a thin vertical piece (their best-fit plane within
    ``sheet_max_tilt`` (|n_z|) of vertical, and either 90 % of them within ``sheet_flatness`` of
    it or at most ``sheet_thickness`` wide in plan (``plan_width``): a sheet, or a panel's edge
    and inner face seen together), and either (thresholds of ``cfg.structure``)

    * it stands where a panel of the support under it stands (``panel_position``): along a
      side or the back edge and parallel to it, or at a front corner. An object standing at a
      side shows the camera its front, not a plane parallel to the side, and objects in the
      middle of a board are never panels; or
    * (a bin's wall on a table) it is a sheet spanning at least ``sheet_min_span`` along its
      plane and ``sheet_span_ratio`` times its height: a long, low wall, not the front of a box
      (a cereal box seen head-on is taller than wide).

    Args:
        points: (M, 3) float64 visible points, metres, world frame.
        support: the support plane under them, or None.
        camera_xy: (2,) the camera centre's horizontal position [m], world frame.
    """
    s = cfg.structure
    if len(points) < s.sheet_min_points:
        return False
    z = points[:, 2]
    height = np.percentile(z, 98) - np.percentile(z, 2)
    if height < s.sheet_min_height:
        return False
    c = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    n = vt[2]
    if abs(n[2]) > s.sheet_max_tilt:
        return False
    flat = np.percentile(np.abs(c @ n), 90) <= s.sheet_flatness
    if not flat and plan_width(points[:, :2]) > s.sheet_thickness:
        return False
    if support is not None and panel_position(
        support,
        points[:, :2].mean(axis=0),
        n[:2],
        camera_xy,
        s.sheet_edge,
        np.deg2rad(s.panel_max_angle),
    ):
        return True
    along = np.cross(n, [0.0, 0.0, 1.0])
    along /= max(np.linalg.norm(along), 1e-12)
    span = np.ptp(c @ along)
    return bool(flat and span >= s.sheet_min_span and span >= s.sheet_span_ratio * height)


def container_shell(points: np.ndarray, base_z: float, k: ContainerConfig) -> np.ndarray | None:
    """(M,) bool: which of a segment's (M, 3) points [m, world frame] lie on the walls or the
    floor of a bin or tray, where the segment is one (``is_container``); else None.

    Args:
        base_z: height of the segment's bottom [m].
        k: the container thresholds.
    """
    import cv2

    if len(points) < k.min_points:
        return None
    (cx, cy), (w, h), angle = cv2.minAreaRect(points[:, :2].astype(np.float32))
    if min(w, h) < k.min_side:
        return None
    a = np.deg2rad(angle)
    local = (points[:, :2] - [cx, cy]) @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    to_edge = np.minimum(w / 2 - np.abs(local[:, 0]), h / 2 - np.abs(local[:, 1]))
    on_shell = (to_edge < k.wall) | (points[:, 2] < base_z + k.floor)
    return on_shell if on_shell.mean() >= k.fraction else None


def is_container(points: np.ndarray, base_z: float, cfg: GeometricConfig) -> bool:
    """Whether a segment is a bin or tray (fixed environment) rather than one free object.

    A bin standing on a table is often segmented as one piece, walls and floor together; as a
    free body it is a 3-5 kg box of convex hulls that holds the other objects and falls apart
    with them (the container scenes of the soak). Seen from above, a bin's points lie on its
    walls, along the boundary of its footprint, and on its floor, while a heap of objects merged
    into one segment shows tops and faces all over its footprint. A segment is a container when
    the minimum-area rectangle of its points is at least ``min_side`` on both sides and at least
    ``fraction`` of its points lie within ``wall`` of the rectangle's boundary or within
    ``floor`` above ``base_z`` (``cfg.container``).

    Args:
        points: (M, 3) float64 visible points, metres, world frame.
        base_z: height of the completed segment's bottom [m].
    """
    return container_shell(points, base_z, cfg.container) is not None
