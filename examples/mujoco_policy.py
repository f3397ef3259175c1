"""Load a reconstructed scene with the robot and run a policy loop (bring your own policy).

    MUJOCO_GL=egl python examples/mujoco_policy.py OUT/scene.xml    # composes the Panda in
    MUJOCO_GL=egl python examples/mujoco_policy.py OUT/scene_panda.xml --plan plan.json \\
        --frames out.png

A policy is any callable ``policy(obs: dict) -> dict`` with

* ``obs``: ``t`` [s], ``q`` (7,) arm joint positions [rad], ``qd`` (7,) [rad/s], ``gripper`` [m per
  finger], ``objects`` {name: (7,) position [m] + quaternion (w, x, y, z), world frame};
* action: ``q_target`` (7,) arm position targets [rad] for the position actuators,
  ``gripper`` target [m per finger] (0 closed, 0.04 open) and, optionally, ``release``: names of
  objects whose anchor weld to switch off (objects the conversion held in place because they did
  not stay by themselves, ``scene.json`` "anchored"; a policy releases one once it holds it).

Two policies ship here: ``HoldPolicy`` (keep the start pose: a smoke test of the scene's
stability) and ``PlanPolicy`` (replay a ``real2sim plan`` trajectory).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")
log = logging.getLogger("mujoco_policy")

ARM = tuple(f"panda_joint{i}" for i in range(1, 8))


class HoldPolicy:
    """Hold the first observed arm pose with the gripper open."""

    def __init__(self):
        self.q0 = None

    def __call__(self, obs: dict) -> dict:
        if self.q0 is None:
            self.q0 = obs["q"].copy()
        return {"q_target": self.q0, "gripper": 0.04}


class PlanPolicy:
    """Replay a plan.json (times, positions, gripper) by interpolation; closes on the grasp."""

    def __init__(self, plan: dict):
        self.t = np.asarray(plan["times"])
        self.Q = np.asarray(plan["positions"])
        self.t_grasp = next(p["t_start"] for p in plan["phases"] if p["name"] == "grasp")
        self.t_held = next(p["t_end"] for p in plan["phases"] if p["name"] == "grasp")
        self.target = plan["target"]

    def __call__(self, obs: dict) -> dict:
        q = np.array([np.interp(obs["t"], self.t, self.Q[:, j]) for j in range(self.Q.shape[1])])
        return {
            "q_target": q,
            "gripper": 0.04 if obs["t"] < self.t_grasp else 0.0,
            "release": [self.target] if obs["t"] >= self.t_held else [],
        }


def load_with_robot(xml: Path):
    """Compiled model of ``xml``; composes the Panda in if the scene has no robot."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(xml))
    if all(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) >= 0 for j in ARM):
        return model
    from planners.compose import compose_robot_scene

    out = compose_robot_scene(xml, xml.with_name(xml.stem + "_panda.xml"))
    log.info("composed the Panda into %s", out)
    return mujoco.MjModel.from_xml_path(str(out))


def run_policy(model, policy, duration: float, frame_every: float = 0.0):
    """Run ``policy`` for ``duration`` [s] of simulated time; returns (final obs, frames)."""
    import mujoco

    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in ARM])
    dadr = np.array([model.jnt_dofadr[model.joint(j).id] for j in ARM])
    act = np.array([model.actuator(j).id for j in ARM])
    grip = model.actuator("gripper").id
    fq = model.jnt_qposadr[model.joint("panda_finger_joint1").id]
    free = {}
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            free[model.body(model.jnt_bodyid[j]).name] = model.jnt_qposadr[j]
    from real2sim.sim.mjcf import anchor_name

    anchors = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, i): i for i in range(model.neq)
    }
    renderer = mujoco.Renderer(model, 240, 320) if frame_every > 0 else None
    cam = mujoco.MjvCamera()
    cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = [-0.25, 0, 0.3], 1.9, -40.0, -22.0
    opt = mujoco.MjvOption()
    opt.geomgroup[:4] = 1  # group 3 holds the scene's collision geoms (the shelf)
    frames, next_frame = [], 0.0

    def observe():
        return {
            "t": data.time,
            "q": data.qpos[qadr].copy(),
            "qd": data.qvel[dadr].copy(),
            "gripper": float(data.qpos[fq]),
            "objects": {n: data.qpos[a : a + 7].copy() for n, a in free.items()},
        }

    while data.time < duration:
        action = policy(observe())
        data.ctrl[act] = action["q_target"]
        data.ctrl[grip] = action["gripper"]
        for name in action.get("release", ()):
            if anchor_name(name) in anchors:
                data.eq_active[anchors[anchor_name(name)]] = 0
        mujoco.mj_step(model, data)
        if renderer is not None and data.time >= next_frame:
            renderer.update_scene(data, cam, opt)
            frames.append(renderer.render().copy())
            next_frame += frame_every
    return observe(), frames


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("scene", type=Path, help="scene.xml or scene_panda.xml")
    p.add_argument("--plan", type=Path, help="replay this plan.json (else hold the start pose)")
    p.add_argument(
        "--duration", type=float, default=None, help="simulated seconds (default: plan length + 1)"
    )
    p.add_argument("--frames", type=Path, help="PNG strip of frames every second")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    model = load_with_robot(args.scene)
    plan = json.loads(args.plan.read_text()) if args.plan else None
    policy = PlanPolicy(plan) if plan else HoldPolicy()
    duration = args.duration or ((plan["times"][-1] + 1.0) if plan else 3.0)
    start_obs, _ = run_policy(model, HoldPolicy(), 0.0)
    obs, frames = run_policy(model, policy, duration, 1.0 if args.frames else 0.0)
    for name, pose in obs["objects"].items():
        moved = np.linalg.norm(pose[:3] - start_obs["objects"][name][:3])
        log.info("%s moved %.1f mm", name, 1000 * moved)
    if args.frames and frames:
        import cv2

        cv2.imwrite(str(args.frames), cv2.cvtColor(np.hstack(frames[:8]), cv2.COLOR_RGB2BGR))
        log.info("frames -> %s", args.frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
