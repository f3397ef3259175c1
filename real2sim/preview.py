"""``--preview`` pictures: the input RGB beside the reconstruction rendered from the input
camera (images (H, W, 3) uint8, RGB)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from real2sim.observation import Observation

PALETTE = (
    np.array(
        [
            [230, 25, 75],
            [60, 180, 75],
            [255, 225, 25],
            [0, 130, 200],
            [245, 130, 48],
            [145, 30, 180],
            [70, 240, 240],
            [240, 50, 230],
            [210, 245, 60],
            [250, 190, 212],
            [0, 128, 128],
            [220, 190, 255],
            [170, 110, 40],
            [255, 250, 200],
            [128, 0, 0],
            [170, 255, 195],
            [128, 128, 0],
            [255, 215, 180],
            [0, 0, 128],
            [128, 128, 128],
        ],
        np.float64,
    )
    / 255.0
)


def instance_color(k: int) -> np.ndarray:
    """(4,) RGBA in [0, 1] for object index k."""
    return np.append(PALETTE[k % len(PALETTE)], 1.0)


def render_instances(model, obs: Observation) -> np.ndarray:
    """Render a compiled scene from the observation's camera, objects coloured by instance.

    Returns:
        (H, W, 3) uint8.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from real2sim.render import render_model

    m = model.__copy__() if hasattr(model, "__copy__") else model
    for g in range(m.ngeom):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if name.startswith("object_") and name.endswith("_visual"):
            k = int(name.split("_")[1])
            m.geom_rgba[g] = instance_color(k)
        elif name.startswith("env_") and name.endswith("_visual"):
            m.geom_rgba[g] = [0.75, 0.75, 0.75, 1.0]
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    res = render_model(m, d, obs.K, obs.T_wc, obs.width, obs.height)
    return res.rgb


def preview_image(model, obs: Observation) -> np.ndarray:
    """Input RGB | rendered reconstruction | overlay, side by side: (H, 3W, 3) uint8."""
    rend = render_instances(model, obs)
    overlay = (0.5 * obs.rgb.astype(np.float32) + 0.5 * rend.astype(np.float32)).astype(np.uint8)
    return np.concatenate([obs.rgb, rend, overlay], axis=1)


def write_png(path: Path, image: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG (atomically)."""
    import cv2

    from real2sim.output import atomic_write_bytes

    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"PNG encoding failed for {path}")
    atomic_write_bytes(Path(path), buf.tobytes())
