"""Retrieval tasks on synthetic shelves: real2sim.synth shelf layouts, graspable objects, a camera.

Two task families (``FAMILIES``, ``make_family_task(family, rng)``):

* ``open`` (``make_task``): front-row targets, the camera above the objects' tops.
* ``hidden`` (``make_hidden_task``): targets where what the camera did not see decides the
  plan; see its docstring.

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
from real2sim.sim.mjcf import option_xml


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
        f'<mujoco model="bench"><compiler angle="radian"/>{option_xml(0.002)}'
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


def _env_boxes(env) -> list[dict]:
    """A ``make_shelf`` environment's parts as box dicts (name, center, half_extents, rgba;
    metres, world frame), the form ``scene_xml`` and the benchmark take."""
    return [
        {
            "name": p.name,
            "center": list(p.center),
            "half_extents": list(p.half),
            "rgba": list(p.rgba),
        }
        for p in env.parts
    ]


def make_task(rng: np.random.Generator, width: int = 320, height: int = 240, fx: float = 280.0):
    """One shelf scene: dict(env, objects, front (names in the front row), observed, K, T_wc, rgb,
    depth [m], workspace)."""
    from real2sim.synth.layouts import make_shelf

    for _ in range(50):
        env = make_shelf(rng)
        regions = [r for r in env.regions if 0.12 <= r.z <= 0.75 and r.max_height >= 0.14]
        if regions:
            break
    env_boxes = _env_boxes(env)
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


def _reachable_shelf(rng: np.random.Generator, min_height: float):
    """A ``make_shelf`` environment with at least one board in the arm's reach (0.12-0.75 m up,
    ``min_height`` [m] free above): (env, its boards as regions, env boxes as dicts)."""
    from real2sim.synth.layouts import make_shelf

    for _ in range(100):
        env = make_shelf(rng)
        regions = [r for r in env.regions if 0.12 <= r.z <= 0.75 and r.max_height >= min_height]
        if regions:
            break
    else:
        raise ValueError("no shelf with a reachable board in 100 draws")
    return env, regions, _env_boxes(env)


#: kinds of hidden-geometry clusters (``make_hidden_task``)
HIDDEN_KINDS = ("second_row", "gap", "deep_to_wall")


def _object(objects: list, shape: str, size, centre, yaw: float, rng, ylim=None) -> str | None:
    """Append one prism object ((depth x, width y, height z) [m], centre world [m], yaw [rad]);
    its name, or None (nothing appended) when it would come within 5 mm of an object already
    placed or leave the lateral range ``ylim`` (lo, hi) [m]."""
    v = _prism(shape, size, centre, yaw)
    lo, hi = v.min(0) - 0.005, v.max(0) + 0.005
    if ylim is not None and (lo[1] < ylim[0] or hi[1] > ylim[1]):
        return None
    for o in objects:
        if np.all(lo <= o["vertices"].max(0)) and np.all(hi >= o["vertices"].min(0)):
            return None
    name = object_name(len(objects))
    objects.append(
        {
            "name": name,
            "vertices": v,
            "density": 400.0,
            "rgba": list(rng.uniform(0.2, 0.9, 3)) + [1.0],
        }
    )
    return name


def _hidden_cluster(kind: str, r, yc: float, objects: list, rng) -> str | None:
    """Place one cluster of ``kind`` on region ``r`` around lateral position ``yc`` [m]; returns
    the target's name (None when it does not fit the board).

    Every target is a deep box (its depth along the view 1.5-2.6 times its 4-6 cm width, at
    most 13 cm), so most of it is what the camera does not see: the straight pull-out must be
    as long as the unseen depth, and the held target's unseen back swings through the shelf,
    past its neighbours' unseen backs, on the way out. The neighbours are deep boxes too (5-20
    cm), their inner faces 11-13 cm from the target's centre: the open hand (20.4 cm across its
    closing axis) passes between them with 1-5 cm to spare.

    second_row:    the target stands 3-8 cm behind the front row, between two front-row
                   neighbours (the hand reaches in between them).
    gap:           the target stands in the front row between two neighbours.
    deep_to_wall:  the target's unseen back touches the back wall; one front-row neighbour.
    """
    (x0, y0), (x1, y1) = r.lo, r.hi
    ylim = (y0 - 0.03, y1 + 0.03)  # the side walls stand 4 cm outside the region
    z = r.z + 1e-4
    x_front, x_wall = x0 + 0.005, x1 + 0.03  # the back wall stands 3 cm behind the region
    tall = lambda: rng.uniform(0.09, min(0.16, r.max_height - 0.05))
    w, h = rng.uniform(0.04, 0.06), tall()
    d = min(w * rng.uniform(1.5, 2.6), 0.13)
    if kind == "second_row":
        xt = x_front + rng.uniform(0.03, 0.08)
    elif kind == "gap":
        xt = x_front
    else:  # deep_to_wall
        xt = x_wall - 0.004 - d
    if xt < x_front - 1e-9 or xt + d > x_wall - 0.003:
        return None
    c = (xt + d / 2, yc, z + h / 2)
    tgt = _object(objects, "box", (d, w, h), c, rng.uniform(-0.05, 0.05), rng, ylim)
    if tgt is None:
        return None
    sides = [-1, 1] if kind != "deep_to_wall" else [rng.choice([-1, 1])]
    for sgn in sides:
        wf = rng.uniform(0.045, 0.065)
        df = rng.uniform(0.05, min(0.2, x_wall - 0.01 - x_front))
        off = rng.uniform(0.11, 0.13) + wf / 2  # inner face 11-13 cm from the target's centre
        hf = tall()
        c = (x_front + df / 2, yc + sgn * off, z + hf / 2)
        _object(objects, "box", (df, wf, hf), c, rng.uniform(-0.05, 0.05), rng, ylim)
    return tgt


def make_hidden_task(
    rng: np.random.Generator, width: int = 320, height: int = 240, fx: float = 280.0
) -> dict:
    """One shelf scene of the hidden-geometry family: the same dict as ``make_task``, with
    ``front`` the targets (one per cluster) and ``kinds`` {target: cluster kind}.

    The lowest board in reach with at least 20 cm free above it (room for the wrist over a
    pitched hand) holds clusters across its width (``HIDDEN_KINDS``, drawn uniformly; see
    ``_hidden_cluster``), 26 cm apart (an object that would touch one already placed is left
    out). Objects are 9-16 cm tall. The camera stands behind the robot, low: 5.5-7.5 cm above
    the board, below every object's top, so no depth along the view is seen from above; only
    front faces (and the slivers of side faces the perspective shows) are observed. Targets the
    camera sees fewer than 150 pixels of are dropped.
    """
    _, regions, env_boxes = _reachable_shelf(rng, min_height=0.20)
    objects, targets, kinds = [], [], {}
    r0 = min(regions, key=lambda r: r.z)
    (_, y0), (_, y1) = r0.lo, r0.hi
    n = max(1, int((y1 - y0 + 0.04) // 0.26))
    for yc in y0 + (y1 - y0) / 2 + 0.26 * (np.arange(n) - (n - 1) / 2):
        kind = str(rng.choice(HIDDEN_KINDS))
        name = _hidden_cluster(kind, r0, float(yc + rng.uniform(-0.01, 0.01)), objects, rng)
        if name is not None:
            targets.append(name)
            kinds[name] = kind
    zc = r0.z + rng.uniform(0.055, 0.075)
    eye = np.array([-0.95 + rng.uniform(-0.05, 0.05), rng.uniform(-0.12, 0.12), zc])
    T_wc = look_at(eye, np.array([r0.lo[0] + 0.12, 0.0, r0.z + 0.04]))
    K = intrinsics_matrix(fx, fx, width / 2, height / 2)
    observed, rgb, depth = _observe(env_boxes, objects, T_wc, K, width, height)
    targets = [t for t in targets if t in observed and len(observed[t][0]) >= 150]
    return {
        "env": env_boxes,
        "objects": objects,
        "front": targets,
        "kinds": {t: kinds[t] for t in targets},
        "observed": observed,
        "K": K,
        "T_wc": T_wc,
        "rgb": rgb,
        "depth": depth,
        "workspace": {"center": [r0.lo[0] + 0.15, 0.0, r0.z + 0.1], "size": [1.0, 1.0, 1.0]},
    }


#: task families of the planning benchmark: name -> generator(rng) -> task dict
FAMILIES = {"open": make_task, "hidden": make_hidden_task}


def make_family_task(family: str, rng: np.random.Generator) -> dict:
    """A task of ``family`` (one of ``FAMILIES``)."""
    if family not in FAMILIES:
        raise ValueError(f"Unknown task family {family!r}. Families: {sorted(FAMILIES)}")
    return FAMILIES[family](rng)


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
