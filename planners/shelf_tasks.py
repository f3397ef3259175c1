"""Retrieval tasks on synthetic shelves: real2sim.synth shelf layouts, graspable objects, a camera.

``make_task(rng)`` draws a shelf with ``real2sim.synth.layouts.make_shelf`` (the generator's own
boards, walls and placement regions, Panda at ``PANDA_BASE_POSE``), puts a front row and a back
row of boxes and cylinders on the boards the arm reaches (widths 3.5-6.5 cm across the jaws,
depths 3-12 cm along the view: the part the camera cannot see), and renders depth and
segmentation from a camera behind the robot (MuJoCo, 320 x 240). Returns the environment boxes,
the objects (world vertices) and each object's observed points with their viewing rays.
"""

from __future__ import annotations

import numpy as np

from real2sim.camera import backproject_pixels, intrinsics_matrix, look_at, transform_points
from real2sim.reconstruction import object_name


def _mesh_xml(name: str, v: np.ndarray) -> str:
    return f'<mesh name="{name}" vertex="{" ".join(f"{x:.5f}" for x in np.asarray(v).ravel())}"/>'


def scene_xml(env: list[dict], objects: list[tuple[str, np.ndarray, float, list]]) -> str:
    """MJCF (scene contract): env boxes as ``env_NN``, each object one convex hull part.

    objects: (name, (N, 3) world vertices, density [kg/m^3], rgba).
    """
    assets, bodies = [], []
    for name, v, dens, rgba in objects:
        c = v.mean(0)
        assets.append(_mesh_xml(f"{name}_c00", v - c))
        col = " ".join(f"{x:.3f}" for x in rgba)
        bodies.append(
            f'<body name="{name}" pos="{c[0]:.5f} {c[1]:.5f} {c[2]:.5f}"><freejoint name="{name}_joint"/>'
            f'<geom name="{name}_c00" type="mesh" mesh="{name}_c00" group="3" density="{dens:.1f}"/>'
            f'<geom name="{name}_visual" type="mesh" mesh="{name}_c00" group="2" contype="0" conaffinity="0" '
            f'density="0" rgba="{col}"/></body>'
        )
    envs = "".join(
        f'<body name="{e["name"]}"><geom name="{e["name"]}_c00" type="box" '
        f'pos="{" ".join(f"{x:.5f}" for x in e["center"])}" size="{" ".join(f"{x:.5f}" for x in e["half_extents"])}" '
        f'rgba="{" ".join(f"{x:.3f}" for x in e["rgba"])}"/></body>'
        for e in env
    )
    return (
        f'<mujoco model="bench"><compiler angle="radian"/><option timestep="0.002"/>'
        f'<visual><global offwidth="1280" offheight="960"/></visual>'
        f'<asset>{"".join(assets)}</asset><worldbody><light pos="-1 0 2.5" dir="1 0 -1"/>'
        f"{envs}{''.join(bodies)}</worldbody></mujoco>"
    )


def _prism(shape: str, size, center, yaw: float) -> np.ndarray:
    sx, sy, sz = size
    if shape == "cylinder":
        a = np.linspace(0, 2 * np.pi, 20, endpoint=False)
        ring = np.stack([sx / 2 * np.cos(a), sy / 2 * np.sin(a)], 1)
    else:
        ring = np.array(
            [[-sx / 2, -sy / 2], [sx / 2, -sy / 2], [sx / 2, sy / 2], [-sx / 2, sy / 2]]
        )
    c, s = np.cos(yaw), np.sin(yaw)
    ring = ring @ np.array([[c, s], [-s, c]])
    v = np.vstack(
        [np.c_[ring, np.full(len(ring), -sz / 2)], np.c_[ring, np.full(len(ring), sz / 2)]]
    )
    return v + np.asarray(center)


def make_task(rng: np.random.Generator, width: int = 320, height: int = 240, fx: float = 280.0):
    """One shelf scene: dict(env, objects, front (names in the front row), observed, K, T_wc, rgb,
    depth [m], workspace)."""
    from real2sim.synth.layouts import make_shelf

    for _ in range(50):
        env = make_shelf(rng)
        regions = [r for r in env.regions if 0.12 <= r.z <= 0.75 and r.max_height >= 0.14]
        if regions:
            break
    env_boxes = [
        {
            "name": p.name,
            "center": list(p.center),
            "half_extents": list(p.half),
            "rgba": list(p.rgba),
        }
        for p in env.parts
    ]
    objects, front = [], []
    for r in regions:
        (x0, y0), (x1, y1) = r.lo, r.hi
        ys = np.arange(y0 + 0.06, y1 - 0.05, rng.uniform(0.13, 0.17))
        for y in ys:
            for row in ("front", "back"):
                if row == "back" and rng.random() < 0.4:
                    continue
                shape = "cylinder" if rng.random() < 0.4 else "box"
                w = rng.uniform(0.035, 0.065)
                d = rng.uniform(0.03, 0.12) if shape == "box" else w
                h = rng.uniform(0.08, min(0.20, r.max_height - 0.06))
                xc = x0 + 0.005 + d / 2 + (0.0 if row == "front" else rng.uniform(0.12, 0.16))
                if xc + d / 2 > x1:
                    continue
                yc = (
                    y
                    + rng.uniform(-0.02, 0.02)
                    + (rng.uniform(-0.04, 0.04) if row == "back" else 0)
                )
                name = object_name(len(objects))
                v = _prism(shape, (d, w, h), (xc, yc, r.z + h / 2 + 1e-4), rng.uniform(-0.15, 0.15))
                objects.append(
                    {
                        "name": name,
                        "vertices": v,
                        "density": 400.0,
                        "rgba": list(rng.uniform(0.2, 0.9, 3)) + [1.0],
                    }
                )
                if row == "front":
                    front.append(name)
    cz = float(np.mean([r.z for r in regions])) + 0.1
    eye = np.array(
        [-0.95 + rng.uniform(-0.05, 0.05), rng.uniform(-0.15, 0.15), cz + rng.uniform(0.25, 0.4)]
    )
    T_wc = look_at(eye, np.array([regions[0].lo[0] + 0.1, 0.0, cz]))
    K = intrinsics_matrix(fx, fx, width / 2, height / 2)
    observed, rgb, depth = _observe(env_boxes, objects, T_wc, K, width, height)
    center = [regions[0].lo[0] + 0.15, 0.0, cz]
    return {
        "env": env_boxes,
        "objects": objects,
        "front": front,
        "observed": observed,
        "K": K,
        "T_wc": T_wc,
        "rgb": rgb,
        "depth": depth,
        "workspace": {"center": center, "size": [1.0, 1.0, 1.0]},
    }


def write_capture(task: dict, out_dir) -> None:
    """Write the task's view as an RGB-D folder (docs/CONTRACTS.md) and its GT scene (gt.xml)."""
    import json
    from pathlib import Path

    import cv2

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    h, w = task["depth"].shape
    cv2.imwrite(str(d / "color.png"), cv2.cvtColor(task["rgb"], cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(d / "depth.png"), np.round(task["depth"] * 1000).astype(np.uint16))
    K = task["K"]
    (d / "camera.json").write_text(
        json.dumps(
            {
                "fx": K[0, 0],
                "fy": K[1, 1],
                "cx": K[0, 2],
                "cy": K[1, 2],
                "width": w,
                "height": h,
                "depth_scale": 0.001,
                "T_wc": task["T_wc"].tolist(),
                "B": task["workspace"],
            }
        )
    )
    (d / "gt.xml").write_text(
        scene_xml(
            task["env"],
            [(o["name"], o["vertices"], o["density"], o["rgba"]) for o in task["objects"]],
        )
    )


def _observe(env_boxes, objects, T_wc, K, width, height) -> dict:
    """What the camera sees: ({name: ((N, 3) world points, (N, 3) unit rays)}, rgb (H, W, 3) uint8,
    depth (H, W) float32 [m], 0 = background)."""
    import mujoco

    R = T_wc[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # OpenCV -> MuJoCo camera axes
    fovy = np.degrees(2 * np.arctan(height / 2 / K[1, 1]))
    cam = (
        f'<camera name="view" pos="{T_wc[0, 3]} {T_wc[1, 3]} {T_wc[2, 3]}" '
        f'xyaxes="{" ".join(map(str, R[:, 0]))} {" ".join(map(str, R[:, 1]))}" fovy="{fovy}"/>'
    )
    xml = scene_xml(
        env_boxes, [(o["name"], o["vertices"], o["density"], o["rgba"]) for o in objects]
    )
    xml = xml.replace("<worldbody>", "<worldbody>" + cam, 1)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    r = mujoco.Renderer(model, height, width)
    opt = mujoco.MjvOption()
    opt.geomgroup[:4] = 1
    r.update_scene(data, "view", opt)
    rgb = r.render().copy()
    r.enable_depth_rendering()
    r.update_scene(data, "view", opt)
    depth = r.render().copy()
    r.disable_depth_rendering()
    r.enable_segmentation_rendering()
    r.update_scene(data, "view", opt)
    seg = r.render()[..., 0].copy()
    r.close()
    out = {}
    for o in objects:
        gid = model.geom(f"{o['name']}_visual").id
        cid = model.geom(f"{o['name']}_c00").id
        v, u = np.nonzero(((seg == gid) | (seg == cid)) & (depth > 0))
        if len(u) < 30:
            continue
        pc = backproject_pixels(u.astype(float), v.astype(float), depth[v, u].astype(np.float64), K)
        pw = transform_points(T_wc, pc)
        rays = pw - T_wc[:3, 3]
        out[o["name"]] = (pw, rays / np.linalg.norm(rays, axis=1, keepdims=True))
    depth[depth > 5.0] = 0.0  # background
    return out, rgb, depth.astype(np.float32)
