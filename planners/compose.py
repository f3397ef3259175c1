"""Robot MJCF from the URDF (via ``mujoco.MjSpec``) and a scene MJCF with the robot mounted in it.

MuJoCo cannot resolve ``package://`` URIs and cannot load the Panda's .dae visual meshes, so the
URDF is rewritten before import: visuals dropped, collision mesh paths made absolute. Each
collision geom becomes a collision geom ``<link>_cNN`` (group 3) plus a visual copy
``<link>_visual_NN`` (group 2, contype 0). Arm and finger joints get position actuators named
after the joint; the second finger follows the first by an equality; every robot body has gravity
compensation, so a position-controlled arm holds its pose.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planners.errors import PlanningError
from planners.robot import RobotSpec, get_robot_spec


@dataclass(frozen=True)
class ActuatorGains:
    """Position-actuator gains. kp [N m / rad], kv [N m s / rad]; finger kp [N / m]."""

    arm_kp: float = 4000.0
    arm_kv: float = 200.0
    finger_kp: float = 1000.0
    finger_kv: float = 10.0
    armature: float = 0.1
    finger_armature: float = 0.01


def _urdf_for_mujoco(spec: RobotSpec) -> str:
    tree = ET.parse(spec.urdf)
    root = tree.getroot()
    for link in root.iter("link"):
        for v in link.findall("visual"):
            link.remove(v)
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename", "")
        if fn.startswith("package://"):
            rel = fn[len("package://") :]
            for d in spec.package_dirs:
                if (Path(d) / rel).is_file():
                    fn = str(Path(d) / rel)
                    break
            else:
                raise PlanningError(
                    f"Cannot resolve {mesh.get('filename')} in {spec.package_dirs}."
                )
        elif not os.path.isabs(fn):
            fn = str((Path(spec.urdf).parent / fn).resolve())
        mesh.set("filename", fn)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(
        mj,
        "compiler",
        strippath="false",
        fusestatic="false",
        discardvisual="false",
        balanceinertia="true",
    )
    return ET.tostring(root, encoding="unicode")


def robot_spec_mjcf(robot: str | RobotSpec = "panda", gains: ActuatorGains = ActuatorGains()):
    """``mujoco.MjSpec`` of the robot alone (fixed base at the origin), with actuators."""
    import mujoco

    spec = robot if isinstance(robot, RobotSpec) else get_robot_spec(robot)
    mj = mujoco.MjSpec.from_string(_urdf_for_mujoco(spec))
    mj.compile()
    for body in mj.bodies:
        if body.name == "world":
            continue
        body.gravcomp = 1.0
        geoms = [g for g in body.geoms]
        for n, g in enumerate(geoms):
            g.name = f"{body.name}_c{n:02d}"
            g.group, g.contype, g.conaffinity = 3, 1, 1
            if "finger" in body.name:  # soft, high-friction pads so a squeezed object does not slip
                g.condim, g.friction = 4, [2.0, 0.05, 0.001]
                g.solref, g.solimp = [0.004, 1.0], [0.95, 0.99, 0.001, 0.5, 2.0]
                # the pads' stiff contact parameters win over the object's (MuJoCo 4.1 dropped
                # solmix, which did this by weight; priority does it in every version)
                g.priority = 1
            v = body.add_geom()
            v.name = f"{body.name}_visual_{n:02d}"
            v.type, v.size, v.pos, v.quat = g.type, g.size, g.pos, g.quat
            if g.type == mujoco.mjtGeom.mjGEOM_MESH:
                v.meshname = g.meshname
            v.group, v.contype, v.conaffinity, v.density = 2, 0, 0, 0.0
            v.rgba = [0.95, 0.95, 0.95, 1] if "finger" not in body.name else [0.2, 0.2, 0.2, 1]
    for j in mj.joints:
        if j.name in spec.arm_joints:
            j.armature = gains.armature
            j.damping = [1.0, 0.0, 0.0]
            a = mj.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            a.set_to_position(kp=gains.arm_kp, kv=gains.arm_kv)
            a.ctrlrange, a.ctrllimited = j.range, 1
            a.forcerange, a.forcelimited = [-400, 400], 1
    f1, *rest = spec.gripper_joints
    for f in spec.gripper_joints:
        mj.joint(f).armature = gains.finger_armature
    jf = mj.joint(f1)
    a = mj.add_actuator(name="gripper", target=f1, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    a.set_to_position(kp=gains.finger_kp, kv=gains.finger_kv)
    a.ctrlrange, a.ctrllimited = jf.range, 1
    a.forcerange, a.forcelimited = [-70, 70], 1
    if rest and not len(mj.equalities):  # MuJoCo's URDF import turns <mimic> into an equality
        for f in rest:
            mj.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=f, name2=f1, data=[0, 1] + [0] * 10)
    # the hand rests against the last link: exclude the fingers' contacts with the hand
    for f in ("panda_leftfinger", "panda_rightfinger"):
        if f in [b.name for b in mj.bodies]:
            mj.add_exclude(bodyname1="panda_hand", bodyname2=f)
    if spec.name == "panda":
        mj.add_exclude(bodyname1="panda_leftfinger", bodyname2="panda_rightfinger")
    return mj, spec


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, np.float64).ravel())
    return q


def _restore_precision(root: ET.Element, spec) -> None:
    """``MjSpec.to_xml`` writes 6 significant digits; put full precision back on named bodies,
    frames and geoms (FK must match pinocchio to 1e-9, not 1e-6)."""
    fmt = lambda v: " ".join(repr(float(x)) for x in v)
    items = {("body", b.name): b for b in spec.bodies if b.name}
    items.update({("frame", f.name): f for f in spec.frames if f.name})
    items.update({("geom", g.name): g for g in spec.geoms if g.name})
    for el in root.iter():
        obj = items.get((el.tag, el.get("name")))
        if obj is None or el.tag == "body" and el.get("name") == "world":
            continue
        if el.get("pos") is not None or np.any(np.asarray(obj.pos) != 0):
            el.set("pos", fmt(obj.pos))
        if el.get("quat") is not None:
            el.set("quat", fmt(obj.quat))


def compose_robot_scene(
    scene_xml: str | Path,
    out_xml: str | Path,
    robot: str = "panda",
    base_pose: np.ndarray | None = None,
    gains: ActuatorGains = ActuatorGains(),
) -> Path:
    """Write one MJCF with the robot mounted at ``base_pose`` (4, 4, world) and the scene.

    Robot meshes are copied to ``<out dir>/assets/robot/``; scene meshes are referenced relative to
    the output file. The result is compiled before it is written (atomically). Returns out_xml.
    A keyframe "home" holds the robot's home configuration with the scene's initial object poses.
    """
    import mujoco

    scene_xml, out_xml = Path(scene_xml).resolve(), Path(out_xml).resolve()
    try:
        scene = mujoco.MjSpec.from_file(str(scene_xml))
    except Exception as e:
        raise PlanningError(f"MuJoCo could not load {scene_xml}: {e}") from e
    rspec = get_robot_spec(robot, base_pose)
    rmj, rspec = robot_spec_mjcf(rspec, gains)
    out_dir = out_xml.parent
    (out_dir / "assets" / "robot").mkdir(parents=True, exist_ok=True)
    # scene meshes: absolute -> relative to the output folder
    mdir = Path(scene.meshdir) if scene.meshdir else Path()
    mdir = mdir if mdir.is_absolute() else scene_xml.parent / mdir
    scene.meshdir = ""
    for m in scene.meshes:
        if m.file:
            p = Path(m.file) if os.path.isabs(m.file) else (mdir / m.file).resolve()
            m.file = str(p)
    for m in rmj.meshes:
        src = Path(m.file)
        dst = out_dir / "assets" / "robot" / src.name
        if not dst.exists() or dst.stat().st_size != src.stat().st_size:
            shutil.copyfile(src, dst)
        m.file = str(dst)
    if scene.compiler.degree:
        raise PlanningError(
            f'{scene_xml} uses degrees; scenes must use <compiler angle="radian"/> (docs/CONTRACTS.md).'
        )
    # merge the two MJCF trees (MjSpec.attach without a name prefix would warn and log to the cwd)
    root, rroot = ET.fromstring(scene.to_xml()), ET.fromstring(rmj.to_xml())
    _restore_precision(root, scene)
    _restore_precision(rroot, rmj)
    _merge_robot(root, rroot, rspec.base_pose)
    try:
        merged = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    except Exception as e:
        raise PlanningError(f"The composed robot + scene MJCF does not parse: {e}") from e
    return _finish(merged, rspec, out_xml, out_dir)


def _merge_robot(root: ET.Element, robot: ET.Element, T: np.ndarray) -> None:
    """Move the robot's assets, bodies (under a ``robot_base`` frame at T), contact exclusions,
    equalities and actuators into the scene tree ``root``."""

    def section(tag):
        el = root.find(tag)
        return el if el is not None else ET.SubElement(root, tag)

    fmt = lambda v: " ".join(repr(float(x)) for x in v)
    for tag in ("asset", "contact", "equality", "tendon", "actuator", "sensor"):
        src = robot.find(tag)
        if src is not None:
            dst = section(tag)
            for child in list(src):
                dst.append(child)
    frame = ET.SubElement(
        section("worldbody"),
        "frame",
        name="robot_base",
        pos=fmt(T[:3, 3]),
        quat=fmt(_quat_from_matrix(T[:3, :3])),
    )
    for child in list(robot.find("worldbody")):
        frame.append(child)


def _finish(scene, rspec: RobotSpec, out_xml: Path, out_dir: Path) -> Path:
    import mujoco

    scene.compiler.degree = False
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST  # stiff position servos
    try:
        model = scene.compile()
    except Exception as e:
        raise PlanningError(f"The composed robot + scene MJCF does not compile: {e}") from e
    # keyframe: home arm, open gripper, object poses from the scene's qpos0
    qpos = model.qpos0.copy()
    for name, val in zip(rspec.arm_joints, rspec.home or ()):
        qpos[model.jnt_qposadr[model.joint(name).id]] = val
    for name in rspec.gripper_joints:
        qpos[model.jnt_qposadr[model.joint(name).id]] = rspec.gripper_open
    ctrl = np.zeros(model.nu)
    for i in range(model.nu):
        jid = model.actuator_trnid[i, 0]
        ctrl[i] = qpos[model.jnt_qposadr[jid]]
    scene.add_key(name="home", qpos=qpos, ctrl=ctrl)
    scene.compile()
    root = ET.fromstring(scene.to_xml())
    _restore_precision(root, scene)
    for m in root.iter("mesh"):  # relative paths so the output folder can move
        if m.get("file") and os.path.isabs(m.get("file")):
            m.set("file", os.path.relpath(m.get("file"), out_dir))
    xml = ET.tostring(root, encoding="unicode")
    fd, tmp = tempfile.mkstemp(dir=out_dir, suffix=".xml.tmp")
    with os.fdopen(fd, "w") as f:
        f.write(xml)
    try:
        mujoco.MjModel.from_xml_path(tmp)
    except Exception as e:
        os.unlink(tmp)
        raise PlanningError(f"The written MJCF does not reload: {e}") from e
    os.replace(tmp, out_xml)
    return out_xml
