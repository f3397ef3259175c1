"""Keep the observed surface: where the camera saw an object, its written surface is the seen one.

Every backend's completion is volumetric (voxels, a latent field) and meshed by marching cubes,
so its surface is blobby at the cell size and sits up to a cell in front of or behind the depth
the camera measured. This pass runs on every backend's output, once (``build_scene`` and the
evaluation harness call :func:`keep_observed_surface`): each mesh vertex that the camera sees on
its object (it projects into the object's pixel mask, faces the camera and lies within
``tolerance`` of the measured depth along its ray) is moved along that ray onto the denoised
measured depth. Only vertex positions change, so a watertight mesh stays watertight; the hidden
side (farther than ``tolerance`` behind the measured surface) is left as the completion made it.

Why by hand: trimesh, Open3D-style TSDF fusion and manifold3d mesh or boolean whole shapes; none
projects a mesh's vertices onto one depth image inside one instance's pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from real2sim.errors import InputError

if TYPE_CHECKING:  # loaded when used: the CLI imports this module's config at start-up
    import numpy as np
    import trimesh

    from real2sim.observation import Observation
    from real2sim.reconstruction import Reconstruction

__all__ = ["ObservedSurfaceConfig", "denoised_depth", "keep_observed_surface", "snap_to_depth"]


@dataclass(frozen=True)
class ObservedSurfaceConfig:
    """Attributes:
    enabled: run the pass (``real2sim scene --no-keep-observed`` turns it off).
    tolerance: a vertex within this of the measured depth along its camera ray is on the seen
        surface and is moved onto it; farther ones are hidden geometry [m]. Per object at most
        half its thinnest (axis-aligned) extent, so a thin object's seen side cannot fold
        through its far side.
    erode_px: the object's pixel mask is eroded by this many pixels first: edge pixels mix the
        object's depth with what lies behind it [px].
    median_px: window of the median filter that denoises the depth inside the mask (3 or 5, or 0
        for none) [px]; it only sees the object's own pixels when ``erode_px >= median_px // 2``.
    smooth: rounds of averaging the displacements over neighbouring moved vertices (the noise
        the median leaves would crinkle the surface at the vertex spacing).
    """

    enabled: bool = True
    tolerance: float = 0.012
    erode_px: int = 2
    median_px: int = 5
    smooth: int = 2

    def __post_init__(self):
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise InputError(
                f"ObservedSurfaceConfig.tolerance must be > 0 m, got {self.tolerance}."
            )
        if self.erode_px < 0:
            raise InputError(f"ObservedSurfaceConfig.erode_px must be >= 0, got {self.erode_px}.")
        if self.smooth < 0:
            raise InputError(f"ObservedSurfaceConfig.smooth must be >= 0, got {self.smooth}.")
        if self.median_px not in (0, 3, 5):
            raise InputError(
                f"ObservedSurfaceConfig.median_px must be 0, 3 or 5 (OpenCV's float median), "
                f"got {self.median_px}."
            )


def denoised_depth(depth: np.ndarray, median_px: int) -> np.ndarray:
    """(H, W) float32 depth [m] median-filtered over ``median_px`` x ``median_px`` (0: a copy).

    Invalid pixels (0) stay 0; a valid pixel whose window holds invalid ones keeps its value.
    """
    import cv2
    import numpy as np

    d = np.asarray(depth, np.float32)
    if median_px == 0:
        return d.copy()
    med = cv2.medianBlur(d, median_px)
    holes = cv2.erode((d > 0).astype(np.uint8), np.ones((median_px, median_px), np.uint8)) == 0
    return np.where(holes, d, med).astype(np.float32)


def snap_to_depth(
    mesh: trimesh.Trimesh,
    depth: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    T_wc: np.ndarray,
    tolerance: float,
    smooth: int = 0,
) -> tuple[trimesh.Trimesh, int]:
    """Move the vertices of ``mesh`` that the camera sees inside ``mask`` onto ``depth``.

    Args:
        mesh: watertight mesh, metres, world frame.
        depth: (H, W) float32 measured (denoised) depth [m], 0 = invalid.
        mask: (H, W) bool, the pixels this object explains (already eroded).
        K: (3, 3) intrinsics [px]; T_wc: (4, 4) camera-to-world.
        tolerance: only vertices within this of the depth along their ray move [m].
        smooth: rounds of averaging each moved vertex's displacement with its moved
            neighbours' (sensor noise the median left would crinkle the surface; 0: none).

    Returns:
        The new mesh (same faces; a copy) and the number of vertices moved.
    """
    import numpy as np
    import trimesh

    from real2sim.camera import invert_rigid, project_points, transform_points

    v = np.asarray(mesh.vertices, np.float64)
    pc = transform_points(invert_rigid(T_wc), v)
    uv, z = project_points(pc, K)
    h, w = depth.shape
    ok = np.isfinite(uv).all(axis=1) & (z > 0)
    ui = np.full(len(v), -1)
    vi = np.full(len(v), -1)
    ui[ok] = np.floor(uv[ok, 0]).astype(int)
    vi[ok] = np.floor(uv[ok, 1]).astype(int)
    ok &= (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    idx = np.nonzero(ok)[0]
    ok[idx] = mask[vi[idx], ui[idx]]
    idx = np.nonzero(ok)[0]
    z_obs = depth[vi[idx], ui[idx]].astype(np.float64)
    cam = T_wc[:3, 3]
    facing = np.einsum("ij,ij->i", mesh.vertex_normals[idx], cam - v[idx]) > 0
    near = (z_obs > 0) & (np.abs(z_obs - z[idx]) < tolerance) & facing
    idx, z_obs = idx[near], z_obs[near]
    if len(idx) == 0:
        return mesh.copy(), 0
    moved = v.copy()  # along each camera ray, onto the measured depth
    moved[idx] = transform_points(T_wc, pc[idx] * (z_obs / z[idx])[:, None])
    if smooth:  # average the displacements over the moved vertices' mesh neighbours
        moved[idx] = v[idx] + _smoothed(moved[idx] - v[idx], idx, mesh.edges_unique, smooth)
    out = trimesh.Trimesh(moved, np.asarray(mesh.faces), process=False)
    return out, len(idx)


def _smoothed(disp: np.ndarray, idx: np.ndarray, edges: np.ndarray, rounds: int) -> np.ndarray:
    """(M, 3) displacements of vertices ``idx`` averaged ``rounds`` times over the mesh edges
    ((E, 2) vertex indices) joining two of them (each vertex with its neighbours, equal weights)."""
    import numpy as np
    from scipy.sparse import coo_matrix, identity

    local = np.full(int(max(idx.max(), edges.max())) + 1, -1)
    local[idx] = np.arange(len(idx))
    e = local[edges]
    e = e[(e >= 0).all(axis=1)]
    n = len(idx)
    a = coo_matrix(
        (np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), (n, n)
    )
    a = (a + identity(n)).tocsr()
    a = a.multiply(1.0 / np.asarray(a.sum(axis=1))).tocsr()
    for _ in range(rounds):
        disp = a @ disp
    return disp


def keep_observed_surface(
    recons: list[Reconstruction], obs: Observation, cfg: ObservedSurfaceConfig | None = None
) -> list[Reconstruction]:
    """Every object of every reconstruction with its seen surface snapped onto the observation.

    Objects without a pixel mask, and meshes whose volume would change sign, are kept as they
    are. ``info["observed_vertices"]`` records how many vertices moved per object.

    Args:
        recons: a backend's samples of ``obs`` (not modified).
        obs: the input (depth, K, T_wc).

    Returns:
        New Reconstruction objects (the same environment parts, new object meshes).
    """
    cfg = cfg or ObservedSurfaceConfig()
    if not cfg.enabled:
        return recons
    import cv2
    import numpy as np

    depth = denoised_depth(obs.depth, cfg.median_px)
    kernel = np.ones((2 * cfg.erode_px + 1,) * 2, np.uint8) if cfg.erode_px else None
    masks: dict[int, np.ndarray] = {}
    out = []
    for r in recons:
        objects, moved = [], {}
        for o in r.objects:
            if o.pixel_mask is None or o.mesh is None or not len(o.mesh.faces):
                objects.append(o)
                continue
            key = id(o.pixel_mask)
            if key not in masks:
                m = (o.pixel_mask & (obs.depth > 0)).astype(np.uint8)
                masks[key] = (cv2.erode(m, kernel) if kernel is not None else m).astype(bool)
            # a move longer than half the object's thinnest extent could fold its seen side
            # through its far side (a pen lying flat is 3-8 mm tall)
            tol = min(cfg.tolerance, 0.5 * float(np.min(o.mesh.extents)))
            mesh, n = snap_to_depth(o.mesh, depth, masks[key], obs.K, obs.T_wc, tol, cfg.smooth)
            if n and np.sign(mesh.volume) != np.sign(o.mesh.volume):
                mesh, n = o.mesh, 0
            moved[o.name] = n
            objects.append(replace(o, mesh=mesh))
        out.append(replace(r, objects=objects, info={**r.info, "observed_vertices": moved}))
    return out
