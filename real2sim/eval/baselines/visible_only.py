"""The ``visible-only`` baseline: the observed surface of each object, thinly thickened.

No completion at all: the floor every completing backend must beat. Per object, the depth pixels
of its mask are triangulated on the (strided) image grid, 2x2 pixel cells with a depth jump
above ``jump_abs + jump_rel * z`` left open, and the sheet is extruded ``thickness`` metres away
from the camera along the viewing rays into a closed, watertight shell (front sheet, back sheet,
side walls along the boundary).

Instances: by default the geometric backend's mask-free segmentation and its depth-derived
environment, so that ``visible-only`` and ``geometric`` differ only in completion. With
``use_gt_masks=True`` the reference visible masks from ``obs.extras["ground_truth"]`` are used.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import trimesh

from real2sim.backends.registry import register_backend
from real2sim.camera import backproject_pixels, transform_points
from real2sim.errors import InputError, ReconstructionError
from real2sim.eval.reference import reference_from_extras
from real2sim.observation import Observation
from real2sim.reconstruction import ReconstructedObject, Reconstruction, median_rgba, object_name


@dataclass(frozen=True)
class VisibleOnlyConfig:
    """Attributes:
    thickness: extrusion along the viewing rays [m] (4 mm: below the 5 mm F threshold, so the
        back sheet does not count against the shell's own precision).
    stride: pixel stride of the triangulation (1 = every pixel).
    jump_abs, jump_rel: a grid cell is left open when its depth range exceeds
        ``jump_abs + jump_rel * z`` [m].
    min_pixels: masks with fewer usable pixels are skipped.
    use_gt_masks: take the instance masks from the ground truth instead of segmenting.
    """

    thickness: float = 0.004
    stride: int = 2
    jump_abs: float = 0.006
    jump_rel: float = 0.015
    min_pixels: int = 20
    use_gt_masks: bool = False

    def __post_init__(self):
        if not self.thickness > 0 or self.stride < 1:
            raise InputError(
                f"VisibleOnlyConfig: thickness must be > 0 m and stride >= 1, got "
                f"{self.thickness}, {self.stride}."
            )


def thickened_surface(
    depth: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    T_wc: np.ndarray,
    cfg: VisibleOnlyConfig = VisibleOnlyConfig(),
) -> trimesh.Trimesh | None:
    """Watertight shell of the observed surface under ``mask``.

    Args:
        depth: (H, W) float metres, 0 = invalid. mask: (H, W) bool.
        K: (3, 3) intrinsics. T_wc: (4, 4) camera-to-world.
        cfg: thickness, stride, depth-jump thresholds.

    Returns:
        World-frame watertight mesh [m], or None if no grid cell survives.
    """
    s = cfg.stride
    d = np.asarray(depth, np.float64)[::s, ::s]
    m = np.asarray(mask, bool)[::s, ::s] & (d > 0)
    h, w = d.shape
    a, b = m[:-1, :-1], m[:-1, 1:]
    c, e = m[1:, :-1], m[1:, 1:]
    np.stack([d[:-1, :-1], d[:-1, 1:], d[1:, :-1], d[1:, 1:]])
    # cells with all four corners: two triangles; the depth range test per triangle
    lim = cfg.jump_abs + cfg.jump_rel * d[:-1, :-1]
    idx = np.arange(h * w).reshape(h, w)
    i00, i01, i10, i11 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    tris = []
    for corners, ok in (((i00, i10, i01), a & c & b), ((i01, i10, i11), b & c & e)):
        zs = [d.ravel()[k] for k in corners]
        ok = ok & ((np.max(zs, axis=0) - np.min(zs, axis=0)) <= lim)
        # (a, c, b) order: normal towards the camera (image u right, v down, z forward)
        tris.append(np.stack([k[ok] for k in corners], axis=-1))
    faces = np.concatenate(tris)
    if len(faces) == 0:
        return None
    used, inv = np.unique(faces, return_inverse=True)
    faces = inv.reshape(-1, 3)
    vv, uu = np.divmod(used, w)
    z = d.ravel()[used]
    front = backproject_pixels(uu * s, vv * s, z, K)
    back = front * ((z + cfg.thickness) / z)[:, None]
    n = len(used)
    # boundary edges of the front sheet (directed as in the front faces)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    bnd = edges[first[counts == 1]]
    p, q = bnd[:, 0], bnd[:, 1]
    sides = np.concatenate([np.stack([q, p, p + n], 1), np.stack([q, p + n, q + n], 1)])
    all_faces = np.concatenate([faces, faces[:, ::-1] + n, sides])
    verts = transform_points(T_wc, np.concatenate([front, back]))
    mesh = trimesh.Trimesh(verts, all_faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


@register_backend("visible-only")
class VisibleOnlyBackend:
    """Observed surfaces only (see module docstring). Deterministic; ``samples`` copies."""

    name = "visible-only"

    def __init__(self, config: VisibleOnlyConfig | None = None, **overrides):
        self.config = replace(config or VisibleOnlyConfig(), **overrides)
        self.needs_ground_truth = self.config.use_gt_masks

    def reconstruct(
        self, obs: Observation, seed: int = 0, samples: int = 1
    ) -> list[Reconstruction]:
        from real2sim.backends.geometric import (
            GeometricConfig,
            build_slabs,
            environment_model,
            segment_instances,
        )

        gcfg = GeometricConfig()
        gcfg = replace(gcfg, environment=replace(gcfg.environment, seed=seed))
        t0 = time.perf_counter()
        env = environment_model(obs, gcfg)
        env.parts[:] = build_slabs(obs, env, gcfg)  # the environment slabs (no completion here)
        t1 = time.perf_counter()
        if self.config.use_gt_masks:
            masks = [o.visible_mask for o in reference_from_extras(obs, self.name).objects]
        else:
            labels = segment_instances(
                env.usable & ~env.env_pixels,
                obs.depth,
                obs.rgb,
                env.points_world,
                gcfg.segmentation,
            )
            masks = [labels == k for k in range(1, int(labels.max()) + 1)]
        t2 = time.perf_counter()
        objects = []
        for mk in masks:
            mk = mk & env.usable & ~env.env_pixels
            if mk.sum() < self.config.min_pixels:
                continue
            mesh = thickened_surface(obs.depth, mk, obs.K, obs.T_wc, self.config)
            if mesh is None or len(mesh.faces) == 0:
                continue
            objects.append(
                ReconstructedObject(
                    name=object_name(len(objects)),
                    mesh=mesh,
                    rgba=median_rgba(obs.rgb, mk),
                    pixel_mask=mk,
                )
            )
        t3 = time.perf_counter()
        if not env.parts and not objects:
            raise ReconstructionError(
                f"{obs.source}: found neither environment surfaces nor "
                "objects inside the workspace B. Check B and T_wc."
            )
        info = {"timings": {"environment": t1 - t0, "segmentation": t2 - t1, "surfaces": t3 - t2}}
        rec = Reconstruction(
            environment=env.parts, objects=objects, backend=self.name, seed=seed, info=info
        )
        return [rec] + [
            Reconstruction(rec.environment, rec.objects, rec.backend, seed + k, info)
            for k in range(1, samples)
        ]
