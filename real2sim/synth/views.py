"""Rendering the views of a settled scene: RGB, depth, instance and amodal masks.

Instance ids: ``object_k`` has id ``k + 1``; 0 = environment and background. The amodal mask of
an object is its silhouette rendered with nothing else in the scene; its visible fraction is
``visible pixels / amodal pixels`` (0 when it is outside the image). Both are counted inside the
image, so truncation by the image border is not occlusion.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from real2sim.camera import invert_rigid, project_points, transform_points
from real2sim.reconstruction import object_name
from real2sim.render import PinholeCamera, Renderer
from real2sim.synth.cameras import ViewSpec, sample_view
from real2sim.synth.config import SynthConfig
from real2sim.synth.scene import SettledScene
from real2sim.synth.sensor import apply_sensor_model

MIN_PIXELS = 20


@dataclass(frozen=True)
class RenderedView:
    """One rendered view.

    Attributes:
        view: camera.
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 [m], sensor model applied (== depth_clean when disabled).
        depth_clean: (H, W) float32 [m], exact renderer depth, 0 = no hit.
        instance: (H, W) int32, 0 = environment/background, k + 1 = object_k.
        amodal: (n, H, W) bool.
        visible_fraction: (n,) float64 in [0, 1].
    """

    view: ViewSpec
    rgb: np.ndarray
    depth: np.ndarray
    depth_clean: np.ndarray
    instance: np.ndarray
    amodal: np.ndarray
    visible_fraction: np.ndarray


def _instance_from_bodies(model: mujoco.MjModel, body_id: np.ndarray, n: int) -> np.ndarray:
    lut = np.zeros(model.nbody + 1, np.int32)
    for k in range(n):
        lut[model.body(object_name(k)).id] = k + 1
    return lut[np.where(body_id >= 0, body_id, model.nbody)]


def _albedo_lut(model: mujoco.MjModel) -> np.ndarray:
    """(ngeom + 1,) albedo luminance 0-255 of each geom's colour (material if any); last = 255."""
    rgba = model.geom_rgba.copy()
    has = model.geom_matid >= 0
    rgba[has] = model.mat_rgba[model.geom_matid[has]]
    lum = 255.0 * rgba[:, :3] @ np.array([0.299, 0.587, 0.114])
    return np.append(lum, 255.0).astype(np.float32)


def _pixel_box(points_world: np.ndarray, view: ViewSpec, pad: int = 2):
    """(u0, v0, u1, v1) pixel box around projected points, or None (points behind the camera)."""
    pc = transform_points(invert_rigid(view.T_wc), points_world)
    if (pc[:, 2] <= 1e-3).any():
        return None
    uv, _ = project_points(pc, view.K)
    lo = np.floor(uv.min(0)).astype(int) - pad
    hi = np.ceil(uv.max(0)).astype(int) + pad + 1
    return (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))


def render_views(
    scene: SettledScene, config: SynthConfig, rng: np.random.Generator, tries_per_view: int = 10
) -> list[RenderedView]:
    """Render ``config.views`` views of ``scene``.

    A sampled view is redrawn (up to ``tries_per_view``) when fewer than half of the objects
    show at least ``MIN_PIXELS`` visible pixels.
    """
    W, H = config.width, config.height
    model = scene.spec(W, H).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n = len(scene.objects)
    obj_geoms = [[model.geom(f"{object_name(k)}_geom").id] for k in range(n)]
    # Look at the objects: halfway between the layout's target and the objects' centroid.
    centroid = np.mean([T[:3, 3] for T in scene.poses], axis=0)
    target = 0.5 * (np.asarray(scene.env.view_target) + centroid)
    world_verts = [np.asarray(m.vertices) for m in scene.world_meshes()]
    albedo_lut = _albedo_lut(model)
    out = []
    with Renderer(model, W, H) as r:
        for _ in range(config.views):
            for attempt in range(tries_per_view):
                view = sample_view(scene.env, rng, W, H, target=target)
                cam = PinholeCamera(view.K, view.T_wc)
                res = r.render(data, cam)
                inst = _instance_from_bodies(model, res.body_id, n)
                counts = np.bincount(inst.ravel(), minlength=n + 1)[1:]
                if (counts >= MIN_PIXELS).sum() >= max(1, (n + 1) // 2):
                    break
            boxes = [_pixel_box(v, view) for v in world_verts]
            amodal = r.render_silhouettes(data, cam, obj_geoms, boxes)
            # A silhouette contains the object's visible pixels by definition; rasterising a
            # crop can differ from the full frame in a rare edge pixel, so make it exact.
            amodal |= inst[None] == np.arange(1, n + 1)[:, None, None]
            area = amodal.reshape(n, -1).sum(1)
            vis = np.where(area > 0, counts / np.maximum(area, 1), 0.0).clip(0, 1)
            if config.sensor.enabled:
                albedo = albedo_lut[np.where(res.geom_id >= 0, res.geom_id, model.ngeom)]
                depth = apply_sensor_model(res.depth, res.rgb, view.K, config.sensor, rng, albedo)
            else:
                depth = res.depth.copy()
            out.append(RenderedView(view, res.rgb, depth, res.depth, inst, amodal, vis))
    return out
