"""Tiny primitive scenes with exact ground truth, for tests and benchmarks.

``primitive_scene(seed)`` builds a table top (environment) with a few boxes, cylinders and spheres
on it, ray-casts an RGB-D view, and returns an object with the fields of
``real2sim.synth.ground_truth.GroundTruth`` that the dataset builder reads (observation, objects
with name/family/mesh/pose/visible_fraction/amodal_mask/instance_id, environment,
instance_mask, occupancy, scene_seed, layout). It is not the scene generator; it needs no
rendering engine.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from real2sim.camera import intrinsics_matrix, look_at
from real2sim.observation import Observation, Workspace


@dataclass
class PrimitiveObject:
    name: str
    family: str
    mesh: trimesh.Trimesh
    pose: np.ndarray
    instance_id: int
    visible_fraction: float = 1.0
    amodal_mask: np.ndarray | None = None


@dataclass
class PrimitiveGroundTruth:
    observation: Observation
    objects: list[PrimitiveObject]
    environment: list[trimesh.Trimesh]
    instance_mask: np.ndarray
    scene_seed: int
    layout: str = "table"
    occupancy: np.ndarray | None = None
    extras: dict = field(default_factory=dict)


def _render(
    meshes: list[trimesh.Trimesh], K: np.ndarray, T_wc: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast depth (H, W) [m], mesh index (H, W) int (-1 = none) and shading (H, W)."""
    scene = trimesh.util.concatenate(meshes)
    owner = np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(meshes)])
    v, u = np.mgrid[0:height, 0:width]
    d_cam = np.stack(
        [(u.ravel() - K[0, 2]) / K[0, 0], (v.ravel() - K[1, 2]) / K[1, 1], np.ones(u.size)], axis=1
    )
    dirs = d_cam @ T_wc[:3, :3].T
    origins = np.repeat(T_wc[:3, 3][None], len(dirs), axis=0)
    locs, ray_idx, tri_idx = scene.ray.intersects_location(origins, dirs, multiple_hits=False)
    depth = np.zeros(u.size)
    index = np.full(u.size, -1)
    shade = np.zeros(u.size)
    z = (locs - T_wc[:3, 3]) @ T_wc[:3, 2]
    depth[ray_idx] = z
    index[ray_idx] = owner[tri_idx]
    n = scene.face_normals[tri_idx]
    shade[ray_idx] = 0.4 + 0.6 * np.abs(n @ np.array([0.3, 0.2, 0.93]))
    return (
        depth.reshape(height, width).astype(np.float32),
        index.reshape(height, width),
        shade.reshape(height, width),
    )


def primitive_scene(
    seed: int = 0,
    n_objects: int = 3,
    width: int = 64,
    height: int = 48,
    workspace_size: float = 1.0,
) -> PrimitiveGroundTruth:
    """A table top with ``n_objects`` primitives and one ray-cast view (deterministic per seed).

    World frame: +z up, table top surface at z = 0.05 s (s = ``workspace_size`` [m]), the
    table extending beyond B (a cube of edge s centred at (0, 0, 0.25 s)) on every side.
    """
    rng = np.random.default_rng(seed)
    s = workspace_size
    ws = Workspace(center=[0.0, 0.0, 0.25 * s], size=[s, s, s])
    top = 0.05 * s
    # a table top larger than B: only its upper face lies inside the workspace
    table = trimesh.creation.box([1.4 * s, 1.4 * s, 0.6 * s])
    table.apply_translation([0, 0, top - 0.3 * s])
    objects = []
    placed: list[np.ndarray] = []
    for i in range(n_objects):
        kind = ["box", "cylinder", "sphere"][int(rng.integers(3))]
        size = rng.uniform(0.08, 0.18) * s
        for _ in range(50):
            xy = rng.uniform(-0.25 * s, 0.25 * s, 2)
            if all(np.linalg.norm(xy - p) > 0.2 * s for p in placed):
                break
        placed.append(xy)
        if kind == "box":
            m = trimesh.creation.box([size, size * rng.uniform(0.6, 1.0), size * 0.8])
            m.apply_transform(
                trimesh.transformations.rotation_matrix(rng.uniform(0, np.pi), [0, 0, 1])
            )
        elif kind == "cylinder":
            m = trimesh.creation.cylinder(radius=size / 2, height=size, sections=24)
        else:
            m = trimesh.creation.icosphere(subdivisions=2, radius=size / 2)
        m.apply_translation([xy[0], xy[1], top - m.bounds[0, 2]])
        pose = np.eye(4)
        pose[:3, 3] = m.centroid
        objects.append(PrimitiveObject(f"obj_{i:02d}", kind, m, pose, instance_id=i + 1))
    az = rng.uniform(-0.6, 0.6)
    eye = np.array([0.9 * s * np.sin(az), -0.9 * s * np.cos(az), 0.7 * s])
    T_wc = look_at(eye, np.array([0.0, 0.0, top]), roll=rng.uniform(-0.1, 0.1))
    K = intrinsics_matrix(0.9 * width, 0.9 * width, width / 2 - 0.5, height / 2 - 0.5)
    meshes = [table] + [o.mesh for o in objects]
    depth, index, shade = _render(meshes, K, T_wc, width, height)
    colours = np.vstack([[0.55, 0.45, 0.35], rng.uniform(0.2, 1.0, (n_objects, 3))])
    rgb = np.where(index[..., None] >= 0, colours[np.maximum(index, 0)] * shade[..., None], 0.1)
    instance = np.where(index >= 1, index, 0).astype(np.int32)
    for j, o in enumerate(objects, start=1):
        o.visible_fraction = float((instance == j).sum())
    obs = Observation(
        rgb=(rgb * 255).astype(np.uint8),
        depth=depth,
        K=K,
        T_wc=T_wc,
        T_wc_source="given",
        workspace=ws,
        source=f"primitive_scene({seed})",
    )
    return PrimitiveGroundTruth(
        observation=obs,
        objects=objects,
        environment=[table],
        instance_mask=instance,
        scene_seed=seed,
    )


def random_pipeline(cfg, steps: int | None = None, std: float = 0.05, seed: int = 0):
    """A CodaPipeline whose six networks are randomly initialised, heads included (so the
    velocities are non-zero): for tests of the sampling machinery and for timing benchmarks."""
    import torch

    from coda_model.configs import STAGES
    from coda_model.models import build_model
    from coda_model.pipeline import CodaPipeline

    torch.manual_seed(seed)
    models = {}
    for stage in STAGES:
        m = build_model(stage, cfg)
        for name, p in m.named_parameters():
            if "final" in name or "adaLN" in name:
                torch.nn.init.normal_(p, std=std)
        models[stage] = m.eval().requires_grad_(False)
    return CodaPipeline(cfg, models, steps=steps)
