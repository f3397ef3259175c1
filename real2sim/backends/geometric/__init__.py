"""The geometric backend: scene-first and mask-free, with no learning.

    points in B -> environment planes -> slabs        (environment.py)
                -> remaining points -> instances       (segmentation.py)
                -> free-space carving to the support   (completion.py)
                -> hidden-depth samples, K > 1          (posterior.py)

It is the baseline every learned backend must beat. Sample 0 is deterministic (``seed`` only
drives RANSAC); samples 1..K-1 redraw each object's hidden extent from the prior's measured
error (``posterior.py``), keeping names, environment and visible surfaces.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


from real2sim.backends.registry import register_backend
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, Reconstruction, median_rgba
from real2sim.backends.geometric.completion import (
    CompletionConfig,
    ObjectEvidence,
    complete_objects,
    observed_depth,
)
from real2sim.backends.geometric.environment import (
    EnvironmentConfig,
    EnvPlane,
    detect_planes,
    grow_under,
    slab_mesh,
    surface_residual,
)
from real2sim.backends.geometric.posterior import draw_hidden_scales
from real2sim.backends.geometric.segmentation import (
    SegmentationConfig,
    flying_pixels,
    segment_instances,
)
from real2sim.errors import ReconstructionError
from real2sim.geometry.boxes import mesh_boxes
from real2sim.observation import Observation
from real2sim.reconstruction import env_name, object_name

__all__ = ["GeometricBackend", "GeometricConfig", "environment_model", "objects_from_masks",
           "resample_objects"]


@dataclass(frozen=True)
class GeometricConfig:
    """Attributes:
        environment, segmentation, completion: the three stages' settings.
        surface_clearance: points within this height above a support (or in front of a wall)
            belong to that surface, not to an object [m].
        min_height: a segment whose points (95th percentile) rise less than this above its
            support is a remnant of the surface (sensor noise, a bevelled edge), not an object [m].
        wall_sheet: a segment whose points (90 %) lie within this distance of a wall's plane is
            a part of that wall seen outside its rectangle (a side panel between boards) [m].
        min_thickness: completed meshes thinner than this are dropped [m].
        container_min_side, container_wall, container_floor, container_fraction: a segment
            whose points lie on the walls and floor of a box at least this large is a bin,
            fixed environment; see ``is_container`` [m, m, m, share of points].
        fragment_volume, fragment_gap: a completed object smaller than ``fragment_volume``
            [m^3] within ``fragment_gap`` [m] of a larger one is a piece of it split off by the
            segmentation (a handle, a rim seen apart) and joins its body: a free body of a few
            grams wedged against a neighbour is thrown out of the scene by the contact solver.
        max_object_size: completed segments larger than this are fixed environment [m].
        float_gap: a completed object whose base is this much above its support, and not on
            another object, rests on something the camera did not see (a board seen edge-on,
            merged into the object's segment): a support is inferred under it [m].
        sheet_min_height, sheet_flatness, sheet_thickness, sheet_edge, sheet_min_span: pieces
            of structure (a shelf's side or back panel seen between objects, a bin's wall)
            kept as fixed environment; see ``is_structure_piece`` [m].
    """

    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    completion: CompletionConfig = field(default_factory=CompletionConfig)
    surface_clearance: float = 0.008
    min_height: float = 0.012
    wall_sheet: float = 0.03
    min_thickness: float = 0.01
    container_min_side: float = 0.2
    container_wall: float = 0.03
    container_floor: float = 0.025
    container_fraction: float = 0.8
    fragment_volume: float = 5e-6
    fragment_gap: float = 0.01
    max_object_size: float = 0.45
    float_gap: float = 0.05
    sheet_min_height: float = 0.04
    sheet_flatness: float = 0.008
    sheet_thickness: float = 0.03
    sheet_edge: float = 0.04
    sheet_min_span: float = 0.15


@dataclass
class EnvironmentModel:
    """Environment planes and slabs of one observation, plus per-pixel bookkeeping.

    Attributes:
        planes: detected planes (world frame).
        parts: their slabs as EnvironmentPart (watertight, clipped to B).
        points_world: (H, W, 3) float64 point map, world frame.
        usable: (H, W) bool, valid, non-flying, inside B.
        env_pixels: (H, W) bool, pixels explained by the environment (or below / behind it).
    """

    planes: list[EnvPlane]
    parts: list[EnvironmentPart]
    points_world: np.ndarray
    usable: np.ndarray
    env_pixels: np.ndarray

    def support_below(self, points: np.ndarray, clearance: float) -> tuple[float, int | None]:
        """The support under (N, 3) points: (top height [m], plane index or None).

        The highest support plane below the points whose patch contains their centroid; else
        the highest support plane below them at all (the object overhangs its patch, which is
        then grown under it); else the points' lowest z (no support was seen).
        """
        zmin = float(np.percentile(points[:, 2], 1))
        cxy = points[:, :2].mean(axis=0)[None]
        below = [(p.height, i) for i, p in enumerate(self.planes)
                 if p.kind == "support" and p.height <= zmin + 2 * clearance + 0.01]
        inside = [(h, i) for h, i in below if self.planes[i].contains_xy(cxy, margin=0.03)[0]]
        if inside:
            return max(inside)
        if below:
            return max(below)
        return zmin, None


def environment_model(obs: Observation, cfg: GeometricConfig = GeometricConfig()) -> EnvironmentModel:
    """Detect the environment planes of ``obs`` and mark the pixels they explain."""
    pw = obs.points_world()
    usable = obs.valid & ~flying_pixels(obs.depth, cfg.segmentation)
    usable &= obs.workspace.contains(pw)
    ys, xs = np.nonzero(usable)
    pts = pw[ys, xs]
    cam = obs.T_wc[:3, 3]
    planes = detect_planes(pts, cam, cfg.environment, seen_through=_free_space_test(obs),
                           image_pixels=obs.depth.size)
    env = np.zeros(obs.depth.shape, bool)
    c = cfg.surface_clearance
    supports = [p for p in planes if p.kind == "support"]
    lowest = min(supports, key=lambda p: p.height) if supports else None
    for p in planes:
        env[ys[p.point_idx], xs[p.point_idx]] = True
        sd = p.plane.signed_distance(pts)  # > 0 on the camera side
        if p.kind == "support" and not p.edge_only:
            near_plane = np.abs(sd) < 0.05
            sd = np.where(near_plane, np.inf, sd)
            sd[near_plane] = surface_residual(p, pts[p.point_idx], pts[near_plane])
            # the table continues beyond its seen patch (behind the clutter, to its edge)
            inside = p.contains_xy(pts[:, :2], margin=0.1 if p is lowest else 0.02)
        elif p.kind == "support":  # a board seen edge-on: its edge and slab only
            inside = p.contains_xy(pts[:, :2], margin=0.02)
        else:
            inside = _in_rectangle(p, pts, margin=0.02)
        # on the surface or inside its slab; below the lowest support (table legs, floor
        # under a table, a cabinet base) everything in its footprint is environment too
        thick = cfg.environment.wall_thickness if p.kind == "wall" else cfg.environment.support_thickness
        near = (sd < c) & ((sd > -thick - c) | (p is lowest))
        env[ys[near & inside], xs[near & inside]] = True
    return EnvironmentModel(planes, [], pw, usable, env)


def build_slabs(obs: Observation, env: EnvironmentModel, cfg: GeometricConfig,
                resting: dict[int, list[np.ndarray]] | None = None) -> list[EnvironmentPart]:
    """Slabs of the environment planes; supports grown under the objects ``resting`` on them
    ({plane index: [(M, 3) object points]})."""
    resting = resting or {}
    ys, xs = np.nonzero(env.usable)
    parts = []
    for i, p in enumerate(env.planes):
        if resting.get(i):
            p = grow_under(p, np.concatenate(resting[i]))
        mesh = slab_mesh(p, obs.workspace, cfg.environment, keep=resting.get(i))
        if mesh is not None and len(mesh.faces):
            parts.append(EnvironmentPart(name=env_name(len(parts)), mesh=mesh, kind=p.kind,
                                         rgba=median_rgba(obs.rgb, _plane_mask(obs, ys, xs, p))))
    return parts


def _free_space_test(obs: Observation, margin: float = 0.02):
    """``(M, 3) world points -> (M,) bool``: the camera observed a surface beyond the point."""

    def seen_through(points):
        d_obs, z = observed_depth(points, obs.depth, obs.K, obs.T_wc)
        return (d_obs > 0) & (d_obs > z + margin)

    return seen_through


def _in_rectangle(p: EnvPlane, pts: np.ndarray, margin: float) -> np.ndarray:
    c = p.corners
    a, b = c[1] - c[0], c[3] - c[0]
    la, lb = np.linalg.norm(a), np.linalg.norm(b)
    d = pts - c[0]
    s, t = d @ (a / la), d @ (b / lb)
    return (s >= -margin) & (s <= la + margin) & (t >= -margin) & (t <= lb + margin)


def _plane_mask(obs, ys, xs, p):
    m = np.zeros(obs.depth.shape, bool)
    m[ys[p.point_idx], xs[p.point_idx]] = True
    return m


def _inferred_support(mesh, parts: list[EnvironmentPart], cfg: GeometricConfig,
                      others: list[ReconstructedObject] = (),
                      max_occupied: float = 0.05) -> EnvironmentPart | None:
    """A support slab under an object whose support was not seen (e.g. a shelf board hidden by
    its own clutter): its footprint plus 1 cm, top at the object's base, 2 cm thick. Completion
    already put the object's base on this height, so it rests instead of falling through.

    None where the ``others`` (the other free objects) fill more than ``max_occupied`` of that
    slab (a 1 cm bin wall under a 12 cm box fills 8%): the object leans on them, and a fixed
    slab inside them would throw them off (the conversion's anchors hold it if it slides).
    """
    import trimesh

    lo, hi = mesh.bounds
    t = cfg.environment.wall_thickness
    ext = [hi[0] - lo[0] + 0.02, hi[1] - lo[1] + 0.02, t]
    centre = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] - t / 2]
    box = trimesh.creation.box(extents=ext, transform=trimesh.transformations.translation_matrix(centre))
    if others and _occupied_fraction(box, others) > max_occupied:
        return None
    return EnvironmentPart(name=env_name(len(parts)), mesh=box, kind="support",
                           rgba=np.array([0.6, 0.6, 0.6, 1.0]))


def _occupied_fraction(mesh, objects: list[ReconstructedObject]) -> float:
    """Fraction of the volume of watertight ``mesh`` that ``objects`` occupy (manifold3d);
    objects whose mesh is not a manifold are left out."""
    from real2sim.errors import ConversionError
    from real2sim.geometry.manifold import to_manifold

    box = to_manifold(mesh)
    lo, hi = mesh.bounds
    taken = 0.0
    for o in objects:
        olo, ohi = o.mesh.bounds
        if (olo > hi).any() or (ohi < lo).any():
            continue
        try:
            taken += (box ^ to_manifold(o.mesh)).volume()
        except ConversionError:
            continue
    return taken / max(box.volume(), 1e-12)


def _stacked(obj: ReconstructedObject, objects: list[ReconstructedObject], gap: float,
             min_fraction: float = 0.1) -> bool:
    """Whether ``obj`` rests on another object: of the vertices of its base (within 5 mm of its
    lowest point), at least ``min_fraction`` have another object's surface within ``gap`` [m] of
    their height straight below them (a downward ray from ``gap`` above each).

    A ray, not the other object's bounding box: an object inside a bin that was segmented as one
    free object stands on the bin's floor, far below the bin's top, and an inferred support
    there would sit inside the bin (the soak's container scenes threw bins off the table).
    """
    v = np.asarray(obj.mesh.vertices)
    lo, hi = obj.mesh.bounds
    base = v[v[:, 2] < lo[2] + 0.005]
    if len(base) == 0:
        return False
    origins = base + [0.0, 0.0, gap]
    down = np.tile([0.0, 0.0, -1.0], (len(origins), 1))
    for o in objects:
        if o is obj:
            continue
        olo, ohi = o.mesh.bounds
        if not ((olo[:2] < hi[:2]).all() and (ohi[:2] > lo[:2]).all() and olo[2] < lo[2] + gap):
            continue
        locs, ray_idx, _ = o.mesh.ray.intersects_location(origins, down, multiple_hits=False)
        if len(ray_idx) == 0:
            continue
        near = np.abs(locs[:, 2] - base[ray_idx, 2]) < gap
        if near.sum() >= max(1, min_fraction * len(base)):
            return True
    return False


def _clear_of_environment(objects: list[ReconstructedObject],
                          parts: list[EnvironmentPart]) -> None:
    """Remove from each object the volume environment parts occupy, so no object starts
    interpenetrating a board or wall (MuJoCo would eject it). In place; objects that lose more
    than 80% of their volume are dropped, of an object cut in pieces the largest piece is kept,
    and the objects are renumbered."""
    from real2sim.errors import ConversionError
    from real2sim.geometry.manifold import from_manifold, to_manifold

    if not parts or not objects:
        return
    try:
        env = to_manifold(parts[0].mesh)
        for p in parts[1:]:
            env = env + to_manifold(p.mesh)
    except ConversionError:
        return
    keep = []
    for o in objects:
        try:
            om = to_manifold(o.mesh)
        except ConversionError:
            keep.append(o)
            continue
        overlap = (om ^ env).volume()
        if overlap < 1e-9:
            keep.append(o)
            continue
        if overlap > 0.8 * om.volume():
            continue
        # an environment part can cut an object in two (a board through a segment that
        # straddles it): keep the largest piece, as two pieces would share convex parts
        # spanning the cut (through the board)
        pieces = sorted((m for m in (om - env).decompose()), key=lambda m: -m.volume())
        if not pieces or pieces[0].volume() < 0.2 * om.volume():
            continue
        o.mesh = from_manifold(pieces[0])
        keep.append(o)
    for k, o in enumerate(keep):
        o.name = object_name(k)
    objects[:] = keep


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


def _panel_position(support: EnvPlane, xy: np.ndarray, normal_xy: np.ndarray,
                    camera_xy: np.ndarray, within: float, max_angle: float = np.deg2rad(25)) -> bool:
    """Whether a vertical piece centred at (2,) ``xy`` [m] with horizontal plane normal
    ``normal_xy`` stands where a panel of ``support``'s structure does: along a side or the back
    edge (within ``within`` [m] of it or beyond it, its plane parallel to it, up to
    ``max_angle``), or at a front corner (within ``within`` of the front edge and of a side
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


def is_structure_piece(points: np.ndarray, support: EnvPlane | None, camera_xy: np.ndarray,
                       cfg: GeometricConfig) -> bool:
    """Whether a segment is a piece of fixed structure rather than a free object.

    Shelf side and back panels and bin walls are often seen in pieces between the objects, too
    small to be detected as walls, and each piece becomes a segment. As free bodies they are
    slabs a few millimetres to 3 cm thick standing on edge, which fall over; kept as fixed
    environment they are what they are. A segment is such a piece when its visible points rise
    at least ``cfg.sheet_min_height`` and form a thin vertical piece (their best-fit plane within
    0.2 (|n_z|) of vertical, and either 90 % of them within ``cfg.sheet_flatness`` of it or at
    most ``cfg.sheet_thickness`` wide in plan (``plan_width``): a sheet, or a panel's edge and
    inner face seen together), and either

    * it stands where a panel of the support under it stands (``_panel_position``): along a
      side or the back edge and parallel to it, or at a front corner. An object standing at a
      side shows the camera its front, not a plane parallel to the side, and objects in the
      middle of a board are never panels; or
    * (a bin's wall on a table) it is a sheet spanning at least ``cfg.sheet_min_span`` along
      its plane and 1.5 times its height: a long, low wall, not the front of a box (a cereal
      box seen head-on is taller than wide).

    Args:
        points: (M, 3) float64 visible points, metres, world frame.
        support: the support plane under them, or None.
        camera_xy: (2,) the camera centre's horizontal position [m], world frame.
    """
    if len(points) < 20:
        return False
    z = points[:, 2]
    height = np.percentile(z, 98) - np.percentile(z, 2)
    if height < cfg.sheet_min_height:
        return False
    c = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    n = vt[2]
    if abs(n[2]) > 0.2:
        return False
    flat = np.percentile(np.abs(c @ n), 90) <= cfg.sheet_flatness
    if not flat and plan_width(points[:, :2]) > cfg.sheet_thickness:
        return False
    if support is not None and _panel_position(support, points[:, :2].mean(axis=0), n[:2],
                                               camera_xy, cfg.sheet_edge):
        return True
    along = np.cross(n, [0.0, 0.0, 1.0])
    along /= max(np.linalg.norm(along), 1e-12)
    span = np.ptp(c @ along)
    return bool(flat and span >= cfg.sheet_min_span and span >= 1.5 * height)


def is_container(points: np.ndarray, base_z: float, cfg: GeometricConfig) -> bool:
    """Whether a segment is a bin or tray (fixed environment) rather than one free object.

    A bin standing on a table is often segmented as one piece, walls and floor together; as a
    free body it is a 3-5 kg box of convex hulls that holds the other objects and falls apart
    with them (the container scenes of the soak). Seen from above, a bin's points lie on its
    walls, along the boundary of its footprint, and on its floor, while a heap of objects merged
    into one segment shows tops and faces all over its footprint. A segment is a container when
    the minimum-area rectangle of its points is at least ``cfg.container_min_side`` on both sides
    and at least ``cfg.container_fraction`` of its points lie within ``cfg.container_wall`` of
    the rectangle's boundary or within ``cfg.container_floor`` above ``base_z``.

    Args:
        points: (M, 3) float64 visible points, metres, world frame.
        base_z: height of the completed segment's bottom [m].
    """
    import cv2

    if len(points) < 50:
        return False
    (cx, cy), (w, h), angle = cv2.minAreaRect(points[:, :2].astype(np.float32))
    if min(w, h) < cfg.container_min_side:
        return False
    a = np.deg2rad(angle)
    local = (points[:, :2] - [cx, cy]) @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    to_edge = np.minimum(w / 2 - np.abs(local[:, 0]), h / 2 - np.abs(local[:, 1]))
    on_shell = (to_edge < cfg.container_wall) | (points[:, 2] < base_z + cfg.container_floor)
    return bool(on_shell.mean() >= cfg.container_fraction)


def objects_from_masks(obs: Observation, env: EnvironmentModel, masks: list[np.ndarray],
                       cfg: GeometricConfig = GeometricConfig()) -> list[ReconstructedObject]:
    """Complete one object per 2D mask with the geometric rule (shared by the scene-first
    backend and the object-first baseline, which passes ground-truth masks). Also (re)builds
    ``env.parts``: the environment slabs, supports grown under the objects resting on them.

    Args:
        masks: (H, W) bool each; pixels outside ``env.usable`` or on the environment are ignored.

    Returns:
        Objects named ``object_00``... in the order of ``masks``; empty masks are skipped.
    """
    evidence, kept, support_idx = [], [], []
    walls = [p for p in env.planes if p.kind == "wall"]
    for m in masks:
        m = m & env.usable & ~env.env_pixels
        if m.sum() < 10:
            continue
        pts = env.points_world[m]
        z, idx = env.support_below(pts, cfg.surface_clearance)
        if idx is not None and np.percentile(pts[:, 2], 95) - z < cfg.min_height:
            continue
        if any(np.percentile(np.abs(w.plane.signed_distance(pts)), 90) < cfg.wall_sheet
               for w in walls):
            continue
        evidence.append(ObjectEvidence(pts, z))
        kept.append(m)
        support_idx.append(idx)
    meshes = complete_objects(evidence, obs.depth, obs.K, obs.T_wc, cfg.completion)
    out, fixed = [], []
    unsupported: set[str] = set()
    resting: dict[int, list[np.ndarray]] = {}
    support_z: list[float] = []
    for m, mesh, idx, ev_z in zip(kept, meshes, support_idx, [e.support_z for e in evidence]):
        if mesh is None or len(mesh.faces) == 0:
            continue
        ext = mesh.extents
        rgba = median_rgba(obs.rgb, m)
        if ext.max() > cfg.max_object_size:
            fixed.append((mesh, rgba, "mesh"))
            continue
        support = env.planes[idx] if idx is not None else None
        if is_structure_piece(env.points_world[m], support, obs.T_wc[:2, 3], cfg):
            fixed.append((mesh, rgba, "wall"))  # before the thickness test: an obstacle
            continue
        if is_container(env.points_world[m], float(mesh.bounds[0, 2]), cfg):
            fixed.append((mesh, rgba, "container"))
            continue
        if ext.min() < cfg.min_thickness:
            continue
        out.append(ReconstructedObject(name=object_name(len(out)), mesh=mesh, rgba=rgba,
                                       pixel_mask=m))
        support_z.append(ev_z)
        if idx is not None:
            resting.setdefault(idx, []).append(np.asarray(mesh.vertices))
        else:
            unsupported.add(out[-1].name)
    env.parts[:] = build_slabs(obs, env, cfg, resting)
    base_of = {o.name: z for o, z in zip(out, support_z)}
    out = _join_fragments(out, cfg.fragment_volume, cfg.fragment_gap)
    # no support was seen under it, or its base floats over the support it was given (a board
    # seen edge-on merged into its segment), and it does not stand on another object: infer
    # one, so that it rests on something
    for o in out:
        floats = o.name in unsupported or o.mesh.bounds[0, 2] > base_of[o.name] + cfg.float_gap
        if floats and not _stacked(o, out, 0.015):
            support = _inferred_support(o.mesh, env.parts, cfg, [q for q in out if q is not o])
            if support is not None:
                env.parts.append(support)
    for mesh, rgba, kind in fixed:  # concave: boxes, not convex hulls that would bulge
        env.parts.append(EnvironmentPart(name=env_name(len(env.parts)), mesh=mesh,
                                         kind=kind, rgba=rgba, collision=mesh_boxes(mesh)))
    _clear_of_environment(out, env.parts)
    for i, o in enumerate(out):
        o.name = object_name(i)
    return out


def _join_fragments(objects: list[ReconstructedObject], volume: float,
                    gap: float) -> list[ReconstructedObject]:
    """Join each object smaller than ``volume`` [m^3] to the nearest larger object within
    ``gap`` [m] (its mesh added as a second component, its pixels to the mask); returns the
    objects left, in their order (names unchanged)."""
    import trimesh

    def vol(o):
        return abs(o.mesh.volume) if o.mesh.is_watertight else float(np.prod(o.mesh.extents))

    big = [o for o in objects if vol(o) >= volume]
    if len(big) == len(objects) or not big:
        return objects
    keep = list(big)
    for o in objects:
        if vol(o) >= volume:
            continue
        lo, hi = o.mesh.bounds
        d = [np.inf] * len(big)
        for k, b in enumerate(big):  # surface distance, for the hosts whose box is near
            blo, bhi = b.mesh.bounds
            if (blo - gap <= hi).all() and (lo <= bhi + gap).all():
                d[k] = float(trimesh.proximity.closest_point(b.mesh, o.mesh.vertices)[1].min())
        k = int(np.argmin(d))
        if d[k] > gap:
            keep.append(o)  # on its own: a small object, not a piece
            continue
        host = big[k]
        host.mesh = trimesh.util.concatenate([host.mesh, o.mesh])
        if host.pixel_mask is not None and o.pixel_mask is not None:
            host.pixel_mask = host.pixel_mask | o.pixel_mask
    keep.sort(key=lambda o: objects.index(o))
    return keep


def resample_objects(obs: Observation, env: EnvironmentModel,
                     objects: list[ReconstructedObject], scales: np.ndarray,
                     cfg: GeometricConfig = GeometricConfig()) -> list[ReconstructedObject]:
    """The objects of a reconstruction completed again with their hidden parts scaled.

    Args:
        env: the environment model ``objects`` were reconstructed with (its parts included).
        objects: the point-estimate objects (their ``pixel_mask`` is their evidence).
        scales: (len(objects),) scale of each object's reflected hidden part (rule 1).

    Returns:
        New objects with the same names, colours and masks; an object whose completion comes
        out empty keeps its point-estimate mesh.
    """
    evidence = []
    for o, s in zip(objects, scales):
        pts = env.points_world[o.pixel_mask]
        evidence.append(ObjectEvidence(pts, env.support_below(pts, cfg.surface_clearance)[0],
                                       float(s)))
    meshes = complete_objects(evidence, obs.depth, obs.K, obs.T_wc, cfg.completion)
    out = [ReconstructedObject(o.name, m if m is not None and len(m.faces) else o.mesh.copy(),
                               o.rgba, o.pixel_mask) for o, m in zip(objects, meshes)]
    _clear_of_environment(out, env.parts)
    return out


def read_instance_masks(path, shape: tuple[int, int]) -> np.ndarray:
    """Instance-label image -> (H, W) int32 labels (0 = none). Raises InputError if unusable."""
    import cv2

    from real2sim.errors import InputError

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH)
    if img is None:
        raise InputError(f"Cannot read instance masks {path}: expected a single-channel PNG "
                         "with 0 for background and 1..N for instances.")
    if img.ndim != 2:
        raise InputError(f"Instance masks {path} have {img.shape[2]} channels; expected one "
                         "channel of instance ids (0 = background).")
    if img.shape != tuple(shape):
        raise InputError(f"Instance masks {path} are {img.shape[1]}x{img.shape[0]} but the "
                         f"capture is {shape[1]}x{shape[0]}; give masks of the image's size.")
    labels = img.astype(np.int32)
    if labels.max() == 0:
        raise InputError(f"Instance masks {path} hold no instance (all 0).")
    # renumber to 1..M in order of first appearance of the ids
    ids = np.unique(labels[labels > 0])
    lut = np.zeros(labels.max() + 1, np.int32)
    lut[ids] = np.arange(1, len(ids) + 1)
    return lut[labels]


@register_backend("geometric")
class GeometricBackend:
    """Scene-first geometric reconstruction (see module docstring)."""

    name = "geometric"

    def __init__(self, config: GeometricConfig | None = None, masks_path=None, **overrides):
        """Args:
            config: settings; ``overrides`` replace top-level fields.
            masks_path: optional instance-label PNG (0 = none, k = instance k; 8 or 16 bit, the
                input image's size): skip mask-free segmentation and complete these instances
                (the object-first variant with user masks, ``real2sim scene --masks``).
        """
        self.config = replace(config or GeometricConfig(), **overrides)
        self.masks_path = masks_path

    def reconstruct(self, obs: Observation, seed: int = 0, samples: int = 1) -> list[Reconstruction]:
        cfg = replace(self.config, environment=replace(self.config.environment, seed=seed))
        env = environment_model(obs, cfg)
        candidate = env.usable & ~env.env_pixels
        if self.masks_path is not None:
            labels = read_instance_masks(self.masks_path, obs.depth.shape)
        else:
            labels = segment_instances(candidate, obs.depth, obs.rgb, env.points_world,
                                       cfg.segmentation, camera=obs.T_wc[:3, 3])
        masks = [labels == k for k in range(1, labels.max() + 1)]
        objects = objects_from_masks(obs, env, masks, cfg)
        if not env.parts and not objects:
            raise ReconstructionError(f"{obs.source}: found neither environment surfaces nor "
                                      "objects inside the workspace B. Check B and T_wc.")
        info = {"planes": [{"kind": p.kind, "normal": p.plane.normal.round(4).tolist(),
                            "offset": round(p.plane.offset, 4)} for p in env.planes],
                "segments": int(labels.max())}
        rec = Reconstruction(environment=env.parts, objects=objects, backend=self.name,
                             seed=seed, info=info)
        out = [rec]
        for k in range(1, samples):  # posterior samples of the hidden geometry (posterior.py)
            scales = draw_hidden_scales(np.random.default_rng([seed, k]), len(objects))
            out.append(Reconstruction(env.parts, resample_objects(obs, env, objects, scales, cfg),
                                      self.name, seed + k, {**info, "hidden_scales": np.round(
                                          scales, 3).tolist()}))
        return out

