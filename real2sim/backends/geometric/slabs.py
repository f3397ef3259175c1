"""Environment slabs (step 1): solid boxes of plausible thickness behind each plane's patch
(away from the camera), clipped to the workspace B; supports grow under the objects resting on
them and continue past B under an object standing across B's edge. Meshes are trimesh boxes
(watertight), metres, world frame.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
import trimesh
from scipy import ndimage

from real2sim.backends.geometric.config import EnvironmentConfig, GeometricConfig
from real2sim.backends.geometric.planes import EnvPlane
from real2sim.backends.geometric.visibility import pixel_mask
from real2sim.geometry.plane import plane_basis
from real2sim.observation import Observation, Workspace
from real2sim.reconstruction import EnvironmentPart, env_name, median_rgba

if TYPE_CHECKING:
    from real2sim.backends.geometric.environment import EnvironmentModel

__all__ = ["build_slabs", "clip_to_workspace", "grow_under", "sheet_slab", "slab_mesh"]


def build_slabs(
    obs: Observation,
    env: EnvironmentModel,
    cfg: GeometricConfig,
    resting: dict[int, list[np.ndarray]] | None = None,
) -> list[EnvironmentPart]:
    """Slabs of the environment planes (watertight, clipped to B), named ``env_00``... in
    plane order; supports grown under the objects ``resting`` on them.

    Args:
        resting: {plane index: [(M, 3) float64 points of an object resting on it, metres,
            world frame]}.
    """
    resting = resting or {}
    ys, xs = np.nonzero(env.usable)
    parts = []
    for i, p in enumerate(env.planes):
        if resting.get(i):
            p = grow_under(p, np.concatenate(resting[i]))
        mesh = slab_mesh(p, obs.workspace, cfg.environment, keep=resting.get(i))
        if mesh is not None and len(mesh.faces):
            seen = pixel_mask(obs.depth.shape, ys, xs, p.point_idx)
            parts.append(
                EnvironmentPart(
                    name=env_name(len(parts)),
                    mesh=mesh,
                    kind=p.kind,
                    rgba=median_rgba(obs.rgb, seen),
                )
            )
    return parts


def grow_under(env: EnvPlane, points: np.ndarray) -> EnvPlane:
    """The patch extended to also cover the xy footprint of (N, 3) points resting on it.

    A table top continues under the objects standing on it even where they hide it.
    """
    if len(points) == 0:
        return env
    R = plane_basis(env.plane.normal)
    c2 = env.corners @ R[:, :2]
    p2 = np.concatenate([c2, points @ R[:, :2]]).astype(np.float32)
    corners2 = cv2.boxPoints(cv2.minAreaRect(p2)).astype(np.float64)
    corners = corners2 @ R[:, :2].T + env.plane.normal * env.plane.offset
    return EnvPlane(env.plane, env.kind, corners, env.point_idx)


def sheet_slab(
    points: np.ndarray, wall: EnvPlane, workspace: Workspace | None, cfg: EnvironmentConfig
) -> trimesh.Trimesh | None:
    """The slab of a piece of ``wall`` seen outside its rectangle (``structure.wall_of_sheet``:
    a side panel's front edge between the boards, a band of a back panel): the ``cfg.cell``
    squares of the wall's plane that hold its (M, 3) points [m, world frame] (a raster upright
    on the plane, ``planes.upright_rect``'s axes, one-cell gaps closed), each row's runs as
    boxes of the wall's thickness behind the plane, united and clipped to B (None if nothing
    of it lies inside B). The squares, not the rectangle around them: the front edges of two
    side panels and a board seen as one segment are a U, and its rectangle would close the
    shelf. Fixed structure, not an object: as a free body it stands on edge and falls;
    dropped, it is an obstacle the planners do not see."""
    from real2sim.geometry.manifold import from_manifold, to_manifold

    n = wall.plane.normal / np.linalg.norm(wall.plane.normal)
    R = plane_basis(n)
    up2 = R[2, :2] / max(float(np.linalg.norm(R[2, :2])), 1e-12)
    up, side = R[:, :2] @ up2, R[:, :2] @ np.array([-up2[1], up2[0]])  # (3,) in-plane axes
    st = np.c_[points @ up, points @ side]
    lo = st.min(axis=0)
    ij = np.floor((st - lo) / cfg.cell).astype(np.int64)
    grid = np.zeros(ij.max(axis=0) + 1, bool)
    grid[ij[:, 0], ij[:, 1]] = True
    grid |= ndimage.binary_closing(np.pad(grid, 1))[1:-1, 1:-1]
    origin = n * wall.plane.offset - n * cfg.wall_thickness / 2  # the slab's mid-plane
    axes = np.stack([up, side, np.cross(up, side)], axis=1)  # a rotation; third axis = +-n
    solid = None
    for i, row in enumerate(grid):
        edges = np.flatnonzero(np.diff(np.r_[0, row.astype(np.int8), 0]))
        for j0, j1 in zip(edges[::2], edges[1::2]):  # the row's runs of cells [j0, j1)
            c = lo + cfg.cell * np.array([i + 0.5, (j0 + j1) / 2])
            T = np.eye(4)
            T[:3, :3] = axes
            T[:3, 3] = origin + c[0] * up + c[1] * side
            box = trimesh.creation.box(
                extents=[cfg.cell, cfg.cell * (j1 - j0), cfg.wall_thickness], transform=T
            )
            solid = to_manifold(box) if solid is None else solid + to_manifold(box)
    if solid is None:
        return None
    mesh = from_manifold(solid)
    return mesh if workspace is None else clip_to_workspace(mesh, workspace)


def slab_mesh(
    env: EnvPlane,
    workspace: Workspace | None,
    cfg: EnvironmentConfig,
    margin: float | None = None,
    keep: list[np.ndarray] | None = None,
) -> trimesh.Trimesh | None:
    """Solid box behind an environment patch (away from the camera), clipped to B.

    Args:
        workspace: B; None leaves the box unclipped.
        margin: how far the box extends beyond the patch [m] (None: ``cfg.slab_margin``).
        keep: (M, 3) float64 point sets (metres, world frame) of objects resting on the patch:
            the slab under each one's xy bounding box (plus ``margin``) is kept where it lies
            outside B, so an object standing at B's edge is not left hanging over a cut.

    Returns None if nothing of it lies inside B.
    """
    thick = cfg.wall_thickness if env.kind == "wall" else cfg.support_thickness
    margin = cfg.slab_margin if margin is None else margin
    c = env.corners
    a, b = c[1] - c[0], c[3] - c[0]
    la, lb = np.linalg.norm(a), np.linalg.norm(b)
    n = env.plane.normal
    T = np.eye(4)
    T[:3, 0] = a / la  # in-plane, along the first rectangle side
    T[:3, 2] = n  # plane normal (towards the camera)
    T[:3, 1] = np.cross(n, T[:3, 0])  # in-plane, along the second side
    T[:3, 3] = c[0] + a / 2 + b / 2 - n * thick / 2
    box = trimesh.creation.box(extents=[la + 2 * margin, lb + 2 * margin, thick], transform=T)
    if workspace is None:
        return box
    clipped = clip_to_workspace(box, workspace)
    b_lo = workspace.center[:2] - workspace.size[:2] / 2
    b_hi = workspace.center[:2] + workspace.size[:2] / 2
    feet = [
        (pts[:, :2].min(axis=0) - margin, pts[:, :2].max(axis=0) + margin) for pts in keep or ()
    ]
    # only the footprints across B's edge
    feet = [(lo, hi) for lo, hi in feet if (lo < b_lo).any() or (hi > b_hi).any()]
    if clipped is None or not feet:
        return clipped
    from real2sim.geometry.manifold import from_manifold, to_manifold

    slab, out = to_manifold(box), to_manifold(clipped)
    zlo, zhi = box.bounds[:, 2]
    for lo, hi in feet:
        under = trimesh.creation.box(
            bounds=[[lo[0], lo[1], zlo - margin], [hi[0], hi[1], zhi + margin]]
        )
        out = out + (slab ^ to_manifold(under))
    return from_manifold(out)


def clip_to_workspace(mesh: trimesh.Trimesh, workspace: Workspace) -> trimesh.Trimesh | None:
    """Intersection of a watertight mesh with the box B (manifold3d); None if empty."""
    from real2sim.geometry.manifold import from_manifold, to_manifold

    bbox = trimesh.creation.box(
        extents=workspace.size,
        transform=trimesh.transformations.translation_matrix(workspace.center),
    )
    res = to_manifold(mesh) ^ to_manifold(bbox)
    return None if res.is_empty() else from_manifold(res)
