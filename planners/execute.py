"""Execute a joint-space plan in MuJoCo with the position actuators of a composed robot scene.

The controller interpolates the plan's (times, positions) at the control rate and writes the arm
actuators' targets; the gripper target is open before the grasp and ``gripper_closed`` after it
(so the fingers squeeze the object). It reports whether the target came out and how far every
other object moved.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from planners.errors import PlanningError
from real2sim.sim.mjcf import anchor_name

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExecutionResult:
    """Outcome of an execution.

    Attributes:
        target: target name; target_displacement: (3,) final - initial position [m].
        target_in_hand: target centre within ``hold_radius`` of the tool frame at the end.
        extracted: target in hand at the end and moved back (against the approach direction) by at
            least ``extract_fraction`` of the plan's straight pull-out and at least 5 cm.
        others_moved: {name: translation [m]} for every other free object.
        max_other_motion: largest of those [m].
        tracking_error: largest |q_cmd - q| over the run [rad].
        others_vs_idle: {name: distance [m]} between each other object's final position and where
            it ends when the arm stays still for the same time: what the robot moved, without
            what falls or slides by itself (e.g. a badly supported reconstructed object).
        max_other_vs_idle: largest of those [m].
    """

    target: str
    target_displacement: np.ndarray
    target_in_hand: bool
    extracted: bool
    others_moved: dict
    max_other_motion: float
    tracking_error: float
    others_vs_idle: dict
    max_other_vs_idle: float

    def to_dict(self) -> dict:
        return {
            "target": self.target,
            "target_displacement": self.target_displacement.tolist(),
            "target_in_hand": self.target_in_hand,
            "extracted": self.extracted,
            "others_moved": self.others_moved,
            "max_other_motion": self.max_other_motion,
            "tracking_error": self.tracking_error,
            "others_vs_idle": self.others_vs_idle,
            "max_other_vs_idle": self.max_other_vs_idle,
        }


def _free_bodies(model) -> dict[str, int]:
    import mujoco

    out = {}
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            b = model.jnt_bodyid[j]
            out[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)] = b
    return out


def execute_plan(
    composed_xml: str,
    plan: dict,
    settle_time: float = 0.5,
    hold_time: float = 1.0,
    hold_radius: float = 0.08,
    extract_fraction: float = 0.7,
    gripper_closed: float = 0.0,
    tcp_body: str = "panda_hand_tcp",
    frame_cb=None,
) -> ExecutionResult:
    """Run ``plan`` (the dict of ``RetrievalPlan.to_dict()``) in the composed MJCF.

    Args:
        composed_xml: robot + scene MJCF (``compose_robot_scene``), with a "home" keyframe.
        plan: plan dict (joint_names, times [s], positions (T, n) [rad], phases, target).
        settle_time: simulated time before the plan starts [s] (objects settle, arm holds start).
        hold_time: simulated time after the plan ends [s].
        frame_cb: optional callable(model, data, t) called every 20 ms of simulated time.

    A target the conversion anchored (weld ``<target>_anchor``, scene.json ``anchored``) is
    released at the end of the grasp phase, when the fingers hold it; other anchors stay.
    """
    import mujoco

    if plan.get("status", "planned") != "planned":
        why = (plan.get("reason") or {}).get("message", "no reason given")
        raise PlanningError(
            f"The plan for {plan.get('target')!r} holds no motion (status "
            f"{plan.get('status')!r}): {why}"
        )
    model = mujoco.MjModel.from_xml_path(str(composed_xml))
    data = mujoco.MjData(model)
    names = plan["joint_names"]
    try:
        qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in names])
        act = np.array([model.actuator(n).id for n in names])
        grip = model.actuator("gripper").id
    except KeyError as e:
        raise PlanningError(
            f"{composed_xml} lacks the robot joint/actuator {e}; compose it with the robot."
        ) from e
    times = np.asarray(plan["times"])
    Q = np.asarray(plan["positions"])
    t_grasp = next(p["t_start"] for p in plan["phases"] if p["name"] == "grasp")
    t_held = next(p["t_end"] for p in plan["phases"] if p["name"] == "grasp")
    key = model.key("home").id if model.nkey else None
    if key is not None:
        mujoco.mj_resetDataKeyframe(model, data, key)
    data.qpos[qadr] = Q[0]
    data.ctrl[act] = Q[0]
    data.ctrl[grip] = plan.get("gripper", [0.04])[0]
    mujoco.mj_forward(model, data)
    bodies = _free_bodies(model)
    target = plan["target"]
    if target not in bodies:
        raise PlanningError(
            f"Target {target!r} is not a free body of {composed_xml}: {sorted(bodies)}"
        )
    # a target the conversion anchored (real2sim.sim.anchor) is released once the fingers hold it
    anchor = next(
        (
            i
            for i in range(model.neq)
            if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, i) == anchor_name(target)
        ),
        None,
    )
    dt = model.opt.timestep
    for _ in range(int(settle_time / dt)):
        mujoco.mj_step(model, data)
    p0 = {n: data.xpos[b].copy() for n, b in bodies.items()}
    tcp = model.body(tcp_body).id
    err, t, next_cb = 0.0, 0.0, 0.0
    T_end = times[-1] + hold_time
    # velocity feed-forward: a position servo with damping kv lags by (kv / kp) * qdot
    lead = np.array(
        [-model.actuator_biasprm[a, 2] / max(model.actuator_gainprm[a, 0], 1e-9) for a in act]
    )
    Qd = np.gradient(Q, times, axis=0) if len(times) > 1 else np.zeros_like(Q)
    while t < T_end:
        q_cmd = np.array([np.interp(t, times, Q[:, j]) for j in range(Q.shape[1])])
        qd = (
            np.array([np.interp(t, times, Qd[:, j]) for j in range(Q.shape[1])])
            if t < times[-1]
            else 0 * q_cmd
        )
        data.ctrl[act] = q_cmd + lead * qd
        data.ctrl[grip] = plan.get("gripper", [0.04])[0] if t < t_grasp else gripper_closed
        if anchor is not None and t >= t_held:
            data.eq_active[anchor] = 0
        mujoco.mj_step(model, data)
        t += dt
        err = max(err, float(np.abs(q_cmd - data.qpos[qadr]).max())) if t < times[-1] else err
        if frame_cb is not None and t >= next_cb:
            frame_cb(model, data, t)
            next_cb += 0.02
    d = data.xpos[bodies[target]] - p0[target]
    in_hand = float(np.linalg.norm(data.xpos[bodies[target]] - data.xpos[tcp])) < hold_radius
    ret = next((p for p in plan["phases"] if p["name"] == "retreat"), None)
    pull = 0.0
    if ret is not None:
        wp = np.asarray(plan["waypoints"]["retreat"])
        pull = _tcp_travel(model, composed_xml, names, wp, tcp_body)
    back = -d[:2] @ _unit(np.asarray(plan["grasp"]["pose"])[:2, 2])
    extracted = in_hand and back >= max(0.05, extract_fraction * pull)
    others = {
        n: float(np.linalg.norm(data.xpos[b] - p0[n])) for n, b in bodies.items() if n != target
    }
    # the same time with the arm holding its start pose: motion the robot did not cause
    base = mujoco.MjData(model)
    if key is not None:
        mujoco.mj_resetDataKeyframe(model, base, key)
    base.qpos[qadr], base.ctrl[act] = Q[0], Q[0]
    base.ctrl[grip] = plan.get("gripper", [0.04])[0]
    for _ in range(int(settle_time / dt) + int(T_end / dt)):
        mujoco.mj_step(model, base)
    by_robot = {
        n: float(np.linalg.norm(data.xpos[b] - base.xpos[b]))
        for n, b in bodies.items()
        if n != target
    }
    return ExecutionResult(
        target,
        d,
        in_hand,
        bool(extracted),
        others,
        max(others.values(), default=0.0),
        err,
        by_robot,
        max(by_robot.values(), default=0.0),
    )


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def _tcp_travel(model, xml, names, wp, tcp_body) -> float:
    """Horizontal tool travel [m] between the first and last waypoint of a phase."""
    import mujoco

    d = mujoco.MjData(model)
    qadr = [model.jnt_qposadr[model.joint(n).id] for n in names]
    pts = []
    for q in (wp[0], wp[-1]):
        d.qpos[qadr] = q
        mujoco.mj_kinematics(model, d)
        pts.append(d.xpos[model.body(tcp_body).id].copy())
    return float(np.linalg.norm((pts[1] - pts[0])[:2]))
