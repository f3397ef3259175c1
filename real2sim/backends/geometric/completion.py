"""Completion of hidden object geometry by free-space carving, down to the support.

The completion rule (explicit, tested):

    An object occupies a voxel v iff
      (1) v lies in the vertical prism over the object's footprint: the convex hull of its
          visible points projected onto its support plane, grown by the hull of their
          reflection through the footprint's estimated centre (below) wherever the camera
          does not see the support there (the base of the reflected part must be hidden);
      (2) v lies between the support's top surface and the object's highest visible point;
      (3) the camera did not see through v: v's pixel has no valid depth farther than v
          (free-space carving along camera rays; pixels outside the image or without depth
          carve nothing); and
      (4) among all objects, v is nearest to this object's visible points, by more than a gap
          (Voronoi split of contested hidden space, with a margin so that neighbours' convex
          decompositions do not start interpenetrating).

The reflection in (1) is the symmetry prior for the hidden back. Boxes, cylinders, cones,
bowls and most containers have centrally symmetric footprints, and the two points where the
camera's viewing rays graze the object (the visible points at the smallest and the largest
bearing) lie on opposite sides of the centre: the tangent points of a disc, the diagonal corners
of a box seen corner-on. Their midpoint is taken as the centre and the visible footprint is
reflected through it; a cylinder or a corner-on box gets its back. A box seen face-on has its two
front corners as grazing points, so the reflection gains nothing: where the footprint is that
shallow, the visible footprint is repeated behind itself as deep as the smaller of the face's
width and height (``faceon_extension``), so a face seen head-on by a low camera is a box, not a
sheet that would be dropped as too thin. Without the reflection an
object seen from the front is completed as its front half, whose centre of mass sits ahead of the
hidden half of its base, and it topples in simulation. Reflected cells whose foot the camera
sees (the support in front of or beside the object) stay empty; above that, rule (3) carves
what the camera saw through and rule (4) gives contested space to the nearer neighbour.

The largest 6-connected part of the voxels, with its internal holes filled, is meshed by
marching cubes (watertight); vertices are clamped to the support so objects rest on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree

from real2sim.backends.geometric.config import CompletionConfig
from real2sim.backends.geometric.visibility import observed_depth

__all__ = [
    "CompletionConfig",
    "ObjectEvidence",
    "candidate_voxels",
    "complete_objects",
    "faceon_extension",
    "mesh_occupancy",
    "observed_depth",
    "reflected_footprint",
    "thin_points",
]

_DEFAULT = CompletionConfig()


@dataclass(frozen=True)
class ObjectEvidence:
    """What completion needs to know about one object.

    Attributes:
        points: (M, 3) float64 visible points, metres, world frame.
        support_z: top surface height of the support under it [m], world frame.
        hidden_scale: the reflected (hidden) part of the footprint is scaled by this about the
            centre (rule 1); 1 is the point estimate, others are posterior samples.
        faceon_scale: factor on the prior depth of a face seen head-on (``faceon_extension``);
            1 is the point estimate.
    """

    points: np.ndarray
    support_z: float
    hidden_scale: float = 1.0
    faceon_scale: float = 1.0


def _view_axes(points_xy: np.ndarray, camera_xy: np.ndarray):
    """(d, perp): the horizontal unit direction from the camera to the points' mean, and the
    direction across the view; None when the camera stands straight above them."""
    d = (points_xy - camera_xy).mean(axis=0)
    n = np.linalg.norm(d)
    if n < 1e-9:
        return None
    d = d / n
    return d, np.array([-d[1], d[0]])


def reflected_footprint(
    points_xy: np.ndarray, camera_xy: np.ndarray, grazing_fraction: float = 0.02, scale: float = 1.0
) -> np.ndarray:
    """The visible footprint reflected through its estimated centre (the prior of rule 1).

    Args:
        points_xy: (M, 2) float64 visible points projected on the support [m], world frame.
        camera_xy: (2,) the camera centre's horizontal position [m], world frame.
        grazing_fraction: share of the points at each bearing extreme that locate the centre.
        scale: the reflection is scaled by this about the centre (1: a point reflection).

    Returns:
        (M, 2) float64: ``c + scale (c - points_xy)``, with ``c`` the midpoint of the points
        seen at the smallest and at the largest bearing from the camera (the two grazing points
        of the silhouette; each located by its group's mean lateral offset and far depth).
    """
    axes = _view_axes(points_xy, camera_xy) if len(points_xy) >= 3 else None
    if axes is None:  # too few points, or the camera straight above sees the footprint
        return points_xy.copy()
    d, perp = axes
    rel = points_xy - camera_xy
    depth, lateral = rel @ d, rel @ perp
    bearing = np.arctan2(lateral, depth)
    k = max(3, round(grazing_fraction * len(points_xy)))
    order = np.argsort(bearing)
    # near a grazing point the visible surface only runs towards the camera, so a group mean
    # would sit in front of it: take the group's far depth (90th percentile, robust to noise)
    g_depth = [np.percentile(depth[g], 90) for g in (order[:k], order[-k:])]
    g_lat = [lateral[g].mean() for g in (order[:k], order[-k:])]
    centre = camera_xy + 0.5 * sum(g_depth) * d + 0.5 * sum(g_lat) * perp
    return centre + scale * (centre - points_xy)


def faceon_extension(
    points: np.ndarray,
    support_z: float,
    ref_xy: np.ndarray,
    camera_xy: np.ndarray,
    ratio: float,
    depth: float,
    scale: float = 1.0,
) -> np.ndarray:
    """The hidden back of a face seen head-on (the prior of rule 1 where reflection adds none).

    A box seen face-on from a low camera shows its front face only: both grazing points are
    front corners, the reflection lands on the face itself and the completion would be a sheet
    (which is then dropped as too thin, so the object vanishes). When the footprint's depth
    along the view is below ``ratio`` times the object's smaller visible dimension ``s``
    (its width across the view, its height above the support), the visible footprint is
    repeated ``depth * scale * s`` behind itself: a box as deep as the smaller of its visible
    width and height. A pen lying flat is low, so its ``s`` and its extension stay small.

    Args:
        points: (M, 3) float64 visible points, metres, world frame.
        support_z: top of the support under them [m].
        ref_xy: (R, 2) the reflected footprint (``reflected_footprint``), possibly empty.
        camera_xy: (2,) the camera centre's horizontal position [m], world frame.
        ratio, depth: ``CompletionConfig.faceon_ratio`` / ``faceon_depth``.
        scale: the sample's factor on that depth (1: the point estimate).

    Returns:
        (M, 2) float64 footprint points behind the face, or (0, 2) where the footprint is not
        face-on (or ``ratio`` is 0).
    """
    vis_xy = points[:, :2]
    axes = _view_axes(vis_xy, camera_xy) if len(points) >= 3 else None
    if ratio <= 0 or axes is None:
        return vis_xy[:0]
    d, perp = axes
    xy = np.concatenate([vis_xy, ref_xy]) - camera_xy
    lo, hi = np.percentile(xy @ np.column_stack([d, perp]), [2, 98], axis=0)
    along, width = hi - lo
    height = float(np.percentile(points[:, 2], 98)) - support_z
    s = min(width, height)
    if along >= ratio * s:
        return vis_xy[:0]
    return vis_xy + (depth * scale * s) * d


def _voxel_grid(points: np.ndarray, support_z: float, voxel: float, max_voxels: int):
    lo_xy = points[:, :2].min(axis=0) - 2 * voxel
    hi_xy = points[:, :2].max(axis=0) + 2 * voxel
    top = max(points[:, 2].max(), support_z + voxel)
    while True:
        nx, ny = np.ceil((hi_xy - lo_xy) / voxel).astype(int) + 1
        nz = int(np.ceil((top - support_z) / voxel)) + 1
        if nx * ny * nz <= max_voxels:
            break
        voxel *= 1.25
    # voxel centres: z starts half a voxel above the support so the surface lands on it
    xs = lo_xy[0] + voxel * np.arange(nx)
    ys = lo_xy[1] + voxel * np.arange(ny)
    zs = support_z + voxel * (np.arange(nz) + 0.5)
    return xs, ys, zs, voxel


def _hull_raster(xy: np.ndarray, xs: np.ndarray, ys: np.ndarray, vox: float) -> np.ndarray:
    """(nx, ny) bool: grid cells inside the convex hull of (M, 2) points ``xy`` [m]."""
    ij = (xy - [xs[0], ys[0]]) / vox
    hull = cv2.convexHull(np.round(ij * 16).astype(np.int32))
    foot = np.zeros((len(ys), len(xs)), np.uint8)  # OpenCV images are (rows=y, cols=x)
    cv2.fillConvexPoly(foot, hull, 1, lineType=cv2.LINE_8, shift=4)
    return foot.T.astype(bool)


def candidate_voxels(
    ev: ObjectEvidence, depth: np.ndarray, K: np.ndarray, T_wc: np.ndarray, cfg: CompletionConfig
):
    """Rules (1)-(3) for one object.

    Returns:
        occ: (nx, ny, nz) bool; origin (3,) of voxel (0, 0, 0)'s centre [m]; voxel [m].
    """
    vis_xy = ev.points[:, :2]
    ref_xy = (
        reflected_footprint(vis_xy, T_wc[:2, 3], cfg.grazing_fraction, ev.hidden_scale)
        if cfg.reflect
        else vis_xy[:0]
    )
    if cfg.reflect:
        f = (cfg.faceon_ratio, cfg.faceon_depth, ev.faceon_scale)
        back = faceon_extension(ev.points, ev.support_z, ref_xy, T_wc[:2, 3], *f)
        ref_xy = np.concatenate([ref_xy, back])
    xy = np.concatenate([vis_xy, ref_xy])
    grid_pts = np.column_stack([xy, np.full(len(xy), ev.points[:, 2].max())])
    xs, ys, zs, vox = _voxel_grid(grid_pts, ev.support_z, cfg.voxel, cfg.max_voxels)
    # (1) footprint prism: the convex hull of the visible xy; with its reflection where the
    # base there is hidden from the camera (a column whose foot the camera sees is empty)
    foot = _hull_raster(vis_xy, xs, ys, vox)
    if len(ref_xy):
        extra = _hull_raster(xy, xs, ys, vox) & ~foot
        ei, ej = np.nonzero(extra)
        base = np.stack([xs[ei], ys[ej], np.full(len(ei), zs[0])], axis=-1)
        d_obs, d_vox = observed_depth(base, depth, K, T_wc)
        hidden = (d_obs > 0) & (d_obs < d_vox - cfg.carve_margin)
        foot[ei[hidden], ej[hidden]] = True
    # (2) between support and top
    top = ev.points[:, 2].max()
    zmask = zs <= top - vox / 4  # the surface lands within a quarter voxel of the top
    occ = foot[:, :, None] & zmask[None, None, :]
    # (3) carve voxels the camera saw through
    gi, gj, gk = np.nonzero(occ)
    centres = np.stack([xs[gi], ys[gj], zs[gk]], axis=-1)
    d_obs, d_vox = observed_depth(centres, depth, K, T_wc)
    seen_through = (d_obs > 0) & (d_obs > d_vox + cfg.carve_margin)
    occ[gi[seen_through], gj[seen_through], gk[seen_through]] = False
    return occ, np.array([xs[0], ys[0], zs[0]]), vox


def complete_objects(
    evidence: list[ObjectEvidence],
    depth: np.ndarray,
    K: np.ndarray,
    T_wc: np.ndarray,
    cfg: CompletionConfig = _DEFAULT,
) -> list[trimesh.Trimesh | None]:
    """Complete every object (rules 1-4) and mesh it.

    Args:
        evidence: one entry per object.
        depth: (H, W) float32 metres, 0 = invalid (the carving evidence).
        K: (3, 3); T_wc: (4, 4) camera-to-world.

    Returns:
        One watertight world-frame mesh per object, or None where nothing remained.
    """
    # rule (4) compares distances at voxel scale: a point every ``voronoi_cell`` is as good as
    # every pixel's point and keeps HD frames (1e5-1e6 points per object) fast
    thinned = [thin_points(e.points, cfg.voronoi_cell) for e in evidence]
    trees = [cKDTree(p) for p in thinned]
    meshes = []
    for i, ev in enumerate(evidence):
        occ, origin, vox = candidate_voxels(ev, depth, K, T_wc, cfg)
        if occ.any() and len(evidence) > 1:
            # (4) Voronoi split of contested space, leaving a gap between neighbours so that
            # their convex decompositions (which bulge) do not start interpenetrating
            occ &= ~_voronoi_losers(occ, origin, vox, thinned[i], trees, i, cfg.gap)
        meshes.append(mesh_occupancy(occ, origin, vox, cfg.smooth_sigma, ev.support_z))
    return meshes


def _voronoi_losers(
    occ: np.ndarray,
    origin: np.ndarray,
    vox: float,
    own: np.ndarray,
    trees: list[cKDTree],
    i: int,
    gap: float,
) -> np.ndarray:
    """Rule (4): the voxels of ``occ`` nearer another object's points than ``gap`` + their
    distance to their own object's points ``own`` ((M, 3) [m]).

    Exact, but cheap: the own distance of every voxel is bracketed by a Euclidean distance
    transform from the voxels that hold own points (+- the farthest point from its voxel's
    centre), and the k-d tree query runs only where the bracket does not decide.

    Returns:
        (nx, ny, nz) bool, True where the voxel goes to a neighbour.
    """
    idx = np.round((own - origin) / vox).astype(np.int64)
    idx = np.clip(idx, 0, np.array(occ.shape) - 1)
    slack = float(np.linalg.norm(own - (origin + vox * idx), axis=1).max())
    seeds = np.ones(occ.shape, bool)
    seeds[tuple(idx.T)] = False
    g = np.argwhere(occ)
    centres = origin + vox * g
    edt = ndimage.distance_transform_edt(seeds)[tuple(g.T)] * vox
    lo, hi = edt - slack, edt + slack
    d_other = np.full(len(g), np.inf)
    bound = hi.max() + gap + 1e-9
    for j, tree in enumerate(trees):
        if j != i:
            d_other = np.minimum(
                d_other, tree.query(centres, distance_upper_bound=bound, workers=-1)[0]
            )
    lose = d_other < lo + gap
    open_ = ~lose & (d_other < hi + gap)
    if open_.any():
        d_own, _ = trees[i].query(centres[open_], workers=-1)
        lose[open_] = d_own + gap > d_other[open_]
    out = np.zeros(occ.shape, bool)
    out[tuple(g[lose].T)] = True
    return out


def thin_points(points: np.ndarray, cell: float) -> np.ndarray:
    """One point per occupied cell of a ``cell``-sized grid (the first in input order).

    Args:
        points: (M, 3) float64 [m]; cell: grid edge [m] (<= 0: no thinning).

    Returns:
        (M', 3) float64, a subset of ``points`` in their order, M' <= M.
    """
    if cell <= 0 or len(points) < 2:
        return points
    key = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    dims = key.max(axis=0) + 1
    flat = np.ravel_multi_index(key.T, dims)
    _, idx = np.unique(flat, return_index=True)
    return points[np.sort(idx)]


def mesh_occupancy(
    occ: np.ndarray, origin: np.ndarray, voxel: float, sigma: float, floor_z: float | None = None
) -> trimesh.Trimesh | None:
    """Watertight mesh of the largest 6-connected component of a voxel set.

    Args:
        occ: (nx, ny, nz) bool; origin: (3,) centre of voxel (0, 0, 0) [m]; voxel: edge [m].
        sigma: Gaussian smoothing [voxels] before marching cubes at level 0.5.
        floor_z: if given, vertices below it are lifted onto it [m].
    """
    from skimage.measure import marching_cubes

    lab, n = ndimage.label(occ)
    if n == 0:
        return None
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    solid = ndimage.binary_fill_holes(lab == sizes.argmax())
    if solid.sum() < 8:
        return None
    field = np.pad(solid.astype(np.float32), 2)
    if sigma > 0:
        field = ndimage.gaussian_filter(field, sigma)
    verts, faces, _, _ = marching_cubes(field, level=0.5)
    verts = origin + (verts - 2) * voxel
    if floor_z is not None:
        verts[:, 2] = np.maximum(verts[:, 2], floor_z)
    mesh = trimesh.Trimesh(verts, faces[:, ::-1], process=True)  # outward normals
    if mesh.volume < 0:
        mesh.invert()
    return mesh
