"""The geometric backend: the README's steps, each a call into its rule module.

1. environment   environment.environment_model (planes.py, edge_boards.py, visibility.py)
2. instances     segmentation.segment_instances, or the user's masks (masks.py)
3. completion    completion.complete_objects
4. structure     structure.classify_segment; slabs.build_slabs under what rests on them;
   and support   fragments.join_fragments; support.add_inferred_supports; fixed parts;
                 unseen_top.unseen_top above the image; clearance.clear_of_environment
5. samples       posterior.sample_levels, hidden_scales, resample_objects
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from real2sim.backends.geometric.clearance import clear_of_environment
from real2sim.backends.geometric.completion import ObjectEvidence, complete_objects
from real2sim.backends.geometric.config import GeometricConfig
from real2sim.backends.geometric.environment import EnvironmentModel, environment_model
from real2sim.backends.geometric.fragments import join_fragments
from real2sim.backends.geometric.masks import read_instance_masks
from real2sim.backends.geometric.planes import EnvPlane
from real2sim.backends.geometric.posterior import faceon_scales, hidden_scales, sample_levels
from real2sim.backends.geometric.segmentation import segment_instances
from real2sim.backends.geometric.slabs import build_slabs, sheet_slab
from real2sim.backends.geometric.structure import (
    classify_segment,
    is_surface_remnant,
    wall_of_sheet,
)
from real2sim.backends.geometric.support import add_inferred_supports
from real2sim.backends.geometric.unseen_top import unseen_top
from real2sim.backends.registry import register_backend
from real2sim.errors import ReconstructionError
from real2sim.geometry.boxes import mesh_boxes
from real2sim.observation import Observation
from real2sim.reconstruction import (
    EnvironmentPart,
    ReconstructedObject,
    Reconstruction,
    env_name,
    median_rgba,
    object_name,
)

__all__ = ["GeometricBackend", "objects_from_masks", "resample_objects"]

_DEFAULT = GeometricConfig()


@register_backend("geometric")
class GeometricBackend:
    """Scene-first geometric reconstruction (see the package docstring)."""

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

    def reconstruct(
        self, obs: Observation, seed: int = 0, samples: int = 1, hidden_seed: int | None = None
    ) -> list[Reconstruction]:
        """``samples`` reconstructions of ``obs``: sample 0 the point estimate (``seed`` only
        drives RANSAC), samples 1.. with redrawn hidden extents, the same names and environment.
        ``hidden_seed`` (default ``seed``) draws the hidden extents alone: the coda backend
        takes the segmentation of seed 0 and the extents of its own seed."""
        hidden_seed = seed if hidden_seed is None else hidden_seed
        cfg = replace(self.config, environment=replace(self.config.environment, seed=seed))
        env = environment_model(obs, cfg)  # 1. environment
        candidate = env.usable & ~env.env_pixels  # 2. instances
        if self.masks_path is not None:
            labels = read_instance_masks(self.masks_path, obs.depth.shape)
        else:
            labels = segment_instances(
                candidate,
                obs.depth,
                obs.rgb,
                env.points_world,
                cfg.segmentation,
                camera=obs.T_wc[:3, 3],
            )
        masks = [labels == k for k in range(1, labels.max() + 1)]
        objects = objects_from_masks(obs, env, masks, cfg)  # 3. and 4.
        if not env.parts and not objects:
            raise ReconstructionError(
                f"{obs.source}: found neither environment surfaces nor "
                "objects inside the workspace B. Check B and T_wc."
            )
        info = {
            "planes": [
                {
                    "kind": p.kind,
                    "normal": p.plane.normal.round(4).tolist(),
                    "offset": round(p.plane.offset, 4),
                }
                for p in env.planes
            ],
            "segments": int(labels.max()),
        }
        out = [
            Reconstruction(
                environment=env.parts, objects=objects, backend=self.name, seed=seed, info=info
            )
        ]
        for k in range(1, samples):  # 5. posterior samples of the hidden geometry
            scales = hidden_scales(sample_levels(hidden_seed, k, len(objects)))
            faceon = faceon_scales(sample_levels(hidden_seed, k, len(objects), stream=1))
            out.append(
                Reconstruction(
                    env.parts,
                    resample_objects(obs, env, objects, scales, cfg, faceon),
                    self.name,
                    hidden_seed + k,
                    {
                        **info,
                        "hidden_scales": np.round(scales, 3).tolist(),
                        "faceon_scales": np.round(faceon, 3).tolist(),
                    },
                )
            )
        return out


@dataclass
class _Segment:
    """One mask kept for completion: (H, W) bool pixels, its evidence, its support's index."""

    mask: np.ndarray
    evidence: ObjectEvidence
    support_idx: int | None


def objects_from_masks(
    obs: Observation,
    env: EnvironmentModel,
    masks: list[np.ndarray],
    cfg: GeometricConfig = _DEFAULT,
) -> list[ReconstructedObject]:
    """Complete one object per 2D mask with the geometric rule (shared by the scene-first
    backend and the object-first baseline, which passes ground-truth masks). Also (re)builds
    ``env.parts``: the environment slabs, supports grown under the objects resting on them,
    inferred supports, and the segments kept as fixed environment.

    Args:
        masks: (H, W) bool each; pixels outside ``env.usable`` or on the environment are ignored.

    Returns:
        Objects named ``object_00``... in the order of ``masks``; empty masks are skipped.
    """
    segments, sheets = _visible_segments(env, masks, cfg)
    meshes = complete_objects(
        [s.evidence for s in segments], obs.depth, obs.K, obs.T_wc, cfg.completion
    )  # 3. completion
    out, fixed = [], []  # 4. structure
    for mask, points, wall in sheets:  # pieces of a wall outside its rectangle: fixed slabs
        mesh = sheet_slab(points, wall, obs.workspace, cfg.environment)
        if mesh is not None and len(mesh.faces):
            fixed.append((mesh, median_rgba(obs.rgb, mask), "wall"))
    unsupported: set[str] = set()
    resting: dict[int, list[np.ndarray]] = {}
    support_z: dict[str, float] = {}
    for s, mesh in zip(segments, meshes):
        support = env.planes[s.support_idx] if s.support_idx is not None else None
        kind = classify_segment(s.evidence.points, mesh, support, obs.T_wc[:2, 3], cfg)
        if kind is None:
            continue
        rgba = median_rgba(obs.rgb, s.mask)
        if kind != "object":
            fixed.append((mesh, rgba, kind))
            continue
        out.append(
            ReconstructedObject(name=object_name(len(out)), mesh=mesh, rgba=rgba, pixel_mask=s.mask)
        )
        support_z[out[-1].name] = s.evidence.support_z
        if s.support_idx is not None:
            resting.setdefault(s.support_idx, []).append(np.asarray(mesh.vertices))
        else:
            unsupported.add(out[-1].name)
    env.parts[:] = build_slabs(obs, env, cfg, resting)  # and support
    out = join_fragments(out, cfg.fragments, support_z)
    add_inferred_supports(out, env.parts, unsupported, support_z, cfg)
    for mesh, rgba, kind in fixed:  # concave: boxes, not convex hulls that would bulge
        env.parts.append(
            EnvironmentPart(
                name=env_name(len(env.parts)),
                mesh=mesh,
                kind=kind,
                rgba=rgba,
                collision=mesh_boxes(mesh, cfg.structure.box_pitch, cfg.structure.max_boxes),
            )
        )
    top = unseen_top(obs, env, out, cfg, env_name(len(env.parts)))  # above the image
    if top is not None:
        env.parts.append(top)
    clear_of_environment(out, env.parts, cfg.clearance)
    for i, o in enumerate(out):
        o.name = object_name(i)
    return out


def _visible_segments(
    env: EnvironmentModel, masks: list[np.ndarray], cfg: GeometricConfig
) -> tuple[list[_Segment], list[tuple[np.ndarray, np.ndarray, EnvPlane]]]:
    """The masks worth completing, in their order: their usable, non-environment pixels (at
    least ``cfg.filters.min_pixels``), neither a remnant of their support's surface nor a
    piece of a wall (``structure.py``); and the pieces of walls, as ((H, W) bool pixels,
    (M, 3) float64 points [m, world frame], the wall whose plane holds them)."""
    out, sheets = [], []
    walls = [p for p in env.planes if p.kind == "wall"]
    for m in masks:
        m = m & env.usable & ~env.env_pixels
        if m.sum() < cfg.filters.min_pixels:
            continue
        pts = env.points_world[m]
        z, idx = env.support_below(pts, cfg.environment.surface_clearance, cfg.support)
        if is_surface_remnant(pts, z, idx is not None, cfg):
            continue
        wall = wall_of_sheet(pts, walls, cfg)
        if wall is not None:
            sheets.append((m, pts, wall))
            continue
        out.append(_Segment(m, ObjectEvidence(pts, z), idx))
    return out, sheets


def resample_objects(
    obs: Observation,
    env: EnvironmentModel,
    objects: list[ReconstructedObject],
    scales: np.ndarray,
    cfg: GeometricConfig = _DEFAULT,
    faceon_scales: np.ndarray | None = None,
) -> list[ReconstructedObject]:
    """The objects of a reconstruction completed again with their hidden parts scaled.

    Args:
        env: the environment model ``objects`` were reconstructed with (its parts included).
        objects: the point-estimate objects (their ``pixel_mask`` is their evidence).
        scales: (len(objects),) scale of each object's reflected hidden part (rule 1).
        faceon_scales: (len(objects),) factor on the prior depth of those seen face-on
            (``completion.faceon_extension``); default 1 (the point estimate's).

    Returns:
        New objects with the same names, colours and masks; an object whose completion comes
        out empty keeps its point-estimate mesh.
    """
    if faceon_scales is None:
        faceon_scales = np.ones(len(objects))
    evidence = []
    for o, s, f in zip(objects, scales, faceon_scales):
        pts = env.points_world[o.pixel_mask]
        z = env.support_below(pts, cfg.environment.surface_clearance, cfg.support)[0]
        evidence.append(ObjectEvidence(pts, z, float(s), float(f)))
    meshes = complete_objects(evidence, obs.depth, obs.K, obs.T_wc, cfg.completion)
    out = [
        ReconstructedObject(
            o.name, m if m is not None and len(m.faces) else o.mesh.copy(), o.rgba, o.pixel_mask
        )
        for o, m in zip(objects, meshes)
    ]
    clear_of_environment(out, env.parts, cfg.clearance)
    return out
