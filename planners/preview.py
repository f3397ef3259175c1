"""Preview PNG of a plan: the robot in the scene at a few moments (start, grasp, pulled out, end).

Kinematic rendering (no physics): the arm is set to the plan's positions, and once grasped the
target is carried rigidly with the tool frame. Headless rendering needs ``MUJOCO_GL=egl``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from planners.errors import PlanningError


def _quat(R):
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def render_plan(
    plan: dict,
    scene_xml: str,
    out_png: str,
    robot: str = "panda",
    base_pose=None,
    size: tuple[int, int] = (480, 360),
    moments: tuple[str, ...] = ("start", "grasp", "retreat", "end"),
    composed_xml: str | None = None,
) -> Path:
    """Render ``moments`` of ``plan`` side by side into ``out_png`` (written atomically)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import cv2
    import mujoco

    from planners.compose import compose_robot_scene

    with tempfile.TemporaryDirectory() as tmp:
        xml = composed_xml or compose_robot_scene(
            scene_xml, Path(tmp) / "preview_scene.xml", robot, base_pose
        )
        model = mujoco.MjModel.from_xml_path(str(xml))
    data = mujoco.MjData(model)
    w, h = size
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, w)
    model.vis.global_.offheight = max(model.vis.global_.offheight, h)
    names = plan["joint_names"]
    qadr = [model.jnt_qposadr[model.joint(n).id] for n in names]
    fadr = [
        model.jnt_qposadr[model.joint(n).id]
        for n in (plan["gripper_joint"], plan["gripper_joint"][:-1] + "2")
        if n in [model.joint(i).name for i in range(model.njnt)]
    ]
    times, Q, G = (
        np.asarray(plan["times"]),
        np.asarray(plan["positions"]),
        np.asarray(plan["gripper"]),
    )
    ph = {p["name"]: p for p in plan["phases"]}
    at = {
        "start": 0.0,
        "grasp": ph["grasp"]["t_start"],
        "lift": ph["lift"]["t_end"],
        "retreat": ph["retreat"]["t_end"],
        "end": float(times[-1]),
    }
    tb = model.body(plan["target"]).id
    tj = model.body_jntadr[tb]
    tcp = model.body("panda_hand_tcp").id
    renderer = mujoco.Renderer(model, h, w)
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = [1, 1, 1, 1, 0, 0]
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [-0.25, 0.0, 0.3]
    cam.distance, cam.azimuth, cam.elevation = 1.9, -40.0, -22.0
    model.vis.headlight.ambient[:] = [0.45, 0.45, 0.45]
    model.vis.headlight.diffuse[:] = [0.6, 0.6, 0.6]
    panels = []
    key = model.key("home").id if model.nkey else None
    T_rel = None
    for m in moments:
        if m not in at:
            raise PlanningError(f"Unknown preview moment {m!r}. Moments: {sorted(at)}")
        t = at[m]
        if key is not None:
            mujoco.mj_resetDataKeyframe(model, data, key)
        k = int(np.clip(np.searchsorted(times, t), 0, len(times) - 1))
        q = Q[k]
        if T_rel is None:  # target pose relative to the tool at the grasp
            data.qpos[qadr] = Q[int(np.searchsorted(times, at["grasp"]))]
            mujoco.mj_kinematics(model, data)
            Tt = np.eye(4)
            Tt[:3, :3], Tt[:3, 3] = data.xmat[tb].reshape(3, 3), data.xpos[tb]
            Th = np.eye(4)
            Th[:3, :3], Th[:3, 3] = data.xmat[tcp].reshape(3, 3), data.xpos[tcp]
            T_rel = np.linalg.inv(Th) @ Tt
            mujoco.mj_resetDataKeyframe(model, data, key) if key is not None else None
        data.qpos[qadr] = q
        for a in fadr:
            data.qpos[a] = G[k] if t < at["grasp"] + 1e-9 else max(G[k], plan["grasp"]["width"] / 2)
        mujoco.mj_kinematics(model, data)
        if t > at["grasp"] + 1e-9:
            Th = np.eye(4)
            Th[:3, :3], Th[:3, 3] = data.xmat[tcp].reshape(3, 3), data.xpos[tcp]
            Tt = Th @ T_rel
            a = model.jnt_qposadr[tj]
            data.qpos[a : a + 3], data.qpos[a + 3 : a + 7] = Tt[:3, 3], _quat(Tt[:3, :3])
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, cam, opt)
        img = renderer.render().copy()
        cv2.putText(img, f"{m} t={t:.1f}s", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 2)
        panels.append(img)
    renderer.close()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_png = out.with_suffix(".tmp.png")
    cv2.imwrite(str(tmp_png), cv2.cvtColor(np.hstack(panels), cv2.COLOR_RGB2BGR))
    os.replace(tmp_png, out)
    return out
