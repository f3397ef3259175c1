"""The geometric backend: scene-first and mask-free, with no learning.

    points in B -> environment planes -> slabs        (environment.py)
                -> remaining points -> instances       (segmentation.py)
                -> free-space carving to the support   (completion.py)

It is the baseline every learned backend must beat. Deterministic: ``seed`` only drives RANSAC,
and ``samples > 1`` returns identical copies (there is no posterior to sample).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from real2sim.backends.base import (
    EnvironmentPart,
    ReconstructedObject,
    Reconstruction,
    register_backend,
)
from real2sim.backends.geometric.completion import (
    CompletionConfig,
    ObjectEvidence,
    complete_objects,
)
from real2sim.backends.geometric.environment import (
    EnvironmentConfig,
    EnvPlane,
    detect_planes,
    slab_mesh,
)
from real2sim.backends.geometric.segmentation import (
    SegmentationConfig,
    flying_pixels,
    segment_instances,
)
from real2sim.errors import ReconstructionError
from real2sim.observation import Observation

__all__ = ["GeometricBackend", "GeometricConfig", "environment_model", "objects_from_masks"]


@dataclass(frozen=True)
class GeometricConfig:
    """Attributes:
        environment, segmentation, completion: the three stages' settings.
        surface_clearance: points within this height above a support (or in front of a wall)
            belong to that surface, not to an object [m].
    """

    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    completion: CompletionConfig = field(default_factory=CompletionConfig)
    surface_clearance: float = 0.008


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

    def support_below(self, points: np.ndarray, clearance: float) -> float:
        """Top height [m] of the highest support under (N, 3) points; falls back to the lowest
        support, or to the points' lowest z when there is no support at all."""
        zmin = float(np.percentile(points[:, 2], 1))
        cxy = points[:, :2].mean(axis=0)[None]
        best = None
        for p in self.planes:
            if p.kind != "support":
                continue
            if p.height <= zmin + 2 * clearance + 0.01 and p.contains_xy(cxy, margin=0.03)[0]:
                best = p.height if best is None else max(best, p.height)
        if best is None:
            sups = [p.height for p in self.planes if p.kind == "support" and p.height <= zmin + 0.02]
            best = max(sups) if sups else zmin
        return float(best)


def environment_model(obs: Observation, cfg: GeometricConfig = GeometricConfig()) -> EnvironmentModel:
    """Detect the environment planes of ``obs`` and mark the pixels they explain."""
    pw = obs.points_world()
    usable = obs.valid & ~flying_pixels(obs.depth, cfg.segmentation)
    usable &= obs.workspace.contains(pw)
    ys, xs = np.nonzero(usable)
    pts = pw[ys, xs]
    cam = obs.T_wc[:3, 3]
    planes = detect_planes(pts, cam, cfg.environment)
    env = np.zeros(obs.depth.shape, bool)
    c = cfg.surface_clearance
    for p in planes:
        env[ys[p.point_idx], xs[p.point_idx]] = True
        sd = p.plane.signed_distance(pts)  # > 0 on the camera side
        if p.kind == "support":
            near = sd < c
            inside = p.contains_xy(pts[:, :2], margin=0.02)
        else:  # walls and ceilings: points on or behind the surface, within its rectangle
            near = sd < c
            inside = _in_rectangle(p, pts, margin=0.02)
        env[ys[near & inside], xs[near & inside]] = True
    parts = []
    for p in planes:
        mesh = slab_mesh(p, obs.workspace, cfg.environment)
        if mesh is not None and len(mesh.faces):
            parts.append(EnvironmentPart(name=f"env_{len(parts):02d}", mesh=mesh, kind=p.kind,
                                         rgba=_median_rgba(obs.rgb, _plane_mask(obs, ys, xs, p))))
    return EnvironmentModel(planes, parts, pw, usable, env)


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


def _median_rgba(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    if not mask.any():
        return np.array([0.6, 0.6, 0.6, 1.0])
    return np.append(np.median(rgb[mask], axis=0) / 255.0, 1.0)


def objects_from_masks(obs: Observation, env: EnvironmentModel, masks: list[np.ndarray],
                       cfg: GeometricConfig = GeometricConfig()) -> list[ReconstructedObject]:
    """Complete one object per 2D mask with the geometric rule (shared by the scene-first
    backend and the object-first baseline, which passes ground-truth masks).

    Args:
        masks: (H, W) bool each; pixels outside ``env.usable`` or on the environment are ignored.

    Returns:
        Objects named ``object_00``... in the order of ``masks``; empty masks are skipped.
    """
    evidence, kept = [], []
    for m in masks:
        m = m & env.usable & ~env.env_pixels
        if m.sum() < 10:
            continue
        pts = env.points_world[m]
        evidence.append(ObjectEvidence(pts, env.support_below(pts, cfg.surface_clearance)))
        kept.append(m)
    meshes = complete_objects(evidence, obs.depth, obs.K, obs.T_wc, cfg.completion)
    out = []
    for m, mesh in zip(kept, meshes):
        if mesh is None or len(mesh.faces) == 0:
            continue
        out.append(ReconstructedObject(name=f"object_{len(out):02d}", mesh=mesh,
                                       rgba=_median_rgba(obs.rgb, m), pixel_mask=m))
    return out


@register_backend("geometric")
class GeometricBackend:
    """Scene-first geometric reconstruction (see module docstring)."""

    name = "geometric"

    def __init__(self, config: GeometricConfig | None = None, **overrides):
        self.config = replace(config or GeometricConfig(), **overrides)

    def reconstruct(self, obs: Observation, seed: int = 0, samples: int = 1) -> list[Reconstruction]:
        cfg = replace(self.config, environment=replace(self.config.environment, seed=seed))
        env = environment_model(obs, cfg)
        candidate = env.usable & ~env.env_pixels
        labels = segment_instances(candidate, obs.depth, obs.rgb, env.points_world,
                                   cfg.segmentation)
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
        return [rec] + [Reconstruction(rec.environment, rec.objects, rec.backend, seed + k,
                                       rec.info) for k in range(1, samples)]
