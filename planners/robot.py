"""A fixed-base arm from a URDF + SRDF: pinocchio kinematics and FCL collision geometry.

The layer is generic: ``RobotSpec`` names the URDF, the SRDF, the planned (arm) joints, the
gripper joints and the tool frame; ``panda_spec()`` fills it in for the Franka Panda of
``example-robot-data``. Frames: the robot base frame is the URDF root; ``base_pose`` is the
(4, 4) base-to-world transform. All poses returned here are in the world frame, metres.
"""

from __future__ import annotations

import importlib.metadata
import itertools
import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from planners.errors import PlanningError
from planners.geometry import convex_from_vertices

log = logging.getLogger(__name__)

#: Panda base in the synthetic shelf layouts: world (-0.55, 0, 0), facing +x.
DEFAULT_PANDA_BASE = np.array(
    [[1.0, 0, 0, -0.55], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]], dtype=np.float64
)


@dataclass(frozen=True)
class RobotSpec:
    """What is needed to load a fixed-base arm.

    Attributes:
        name: short name ("panda").
        urdf: path to the URDF.
        srdf: path to the SRDF (self-collision exclusions, home state), or None.
        package_dirs: folders that resolve ``package://`` URIs.
        arm_joints: names of the planned joints, in order.
        gripper_joints: names of the finger joints (held at ``gripper_open`` / ``gripper_closed``).
        tcp_frame: tool centre point frame; its +z is the approach axis, +y the closing axis.
        hand_links: links allowed to touch a held object (hand and fingers).
        gripper_open: finger joint value when open [m] (per finger).
        gripper_closed: finger joint value when closed on nothing [m].
        home: (n_arm,) home configuration [rad]; None = SRDF "default" state or mid-range.
        base_pose: (4, 4) base-to-world transform.
    """

    name: str
    urdf: str
    srdf: str | None
    package_dirs: tuple[str, ...]
    arm_joints: tuple[str, ...]
    gripper_joints: tuple[str, ...]
    tcp_frame: str
    hand_links: tuple[str, ...]
    gripper_open: float = 0.04
    gripper_closed: float = 0.0
    home: tuple[float, ...] | None = None
    base_pose: np.ndarray = field(default_factory=lambda: DEFAULT_PANDA_BASE.copy())

    def __post_init__(self):
        T = np.asarray(self.base_pose, np.float64)
        if T.shape != (4, 4):
            raise PlanningError(f"base_pose must be a (4, 4) transform, got shape {T.shape}.")
        object.__setattr__(self, "base_pose", T)
        if not Path(self.urdf).is_file():
            raise PlanningError(f"URDF not found: {self.urdf}")


@lru_cache(maxsize=1)
def _erd_share() -> Path:
    files = importlib.metadata.files("example-robot-data") or []
    for f in files:
        if str(f).endswith("panda_description/urdf/panda.urdf"):
            urdf = Path(f.locate()).resolve()
            return urdf.parents[4]  # .../cmeel.prefix/share
    raise PlanningError("example-robot-data has no panda URDF; install `example-robot-data`.")


def panda_spec(base_pose: np.ndarray | None = None) -> RobotSpec:
    """The Franka Panda of example-robot-data, base at ``base_pose`` (default: world (-0.55, 0, 0))."""
    share = _erd_share()
    d = share / "example-robot-data" / "robots" / "panda_description"
    return RobotSpec(
        name="panda",
        urdf=str(d / "urdf" / "panda.urdf"),
        srdf=str(d / "srdf" / "panda.srdf"),
        package_dirs=(str(share),),
        arm_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
        gripper_joints=("panda_finger_joint1", "panda_finger_joint2"),
        tcp_frame="panda_hand_tcp",
        hand_links=("panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_link7"),
        home=(0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398),
        base_pose=DEFAULT_PANDA_BASE if base_pose is None else base_pose,
    )


ROBOTS = {"panda": panda_spec}


def spec_from_urdf(
    urdf: str,
    srdf: str | None = None,
    base_pose: np.ndarray | None = None,
    package_dirs: tuple[str, ...] = (),
) -> RobotSpec:
    """A ``RobotSpec`` for any URDF with an SRDF (default: ``<name>.srdf`` beside it or in ../srdf).

    From the SRDF: the planned joints are the group "arm" (else the first group), the gripper
    joints the group "hand" or "gripper", the tool frame the ``end_effector`` parent link, the
    home the ``group_state`` "default"/"home", the links allowed to touch a held object the links
    of the gripper group's joints plus the tool link.
    """
    u = Path(urdf)
    if srdf is None:
        for c in (u.with_suffix(".srdf"), u.parent.parent / "srdf" / (u.stem + ".srdf")):
            if c.is_file():
                srdf = str(c)
                break
    if srdf is None or not Path(srdf).is_file():
        raise PlanningError(
            f"No SRDF for {urdf}: pass one (needed for the arm group and self-collision pairs)."
        )
    root = ET.parse(srdf).getroot()
    groups = {
        g.get("name"): [j.get("name") for j in g.findall("joint")] for g in root.findall("group")
    }
    arm = groups.get("arm") or next((v for v in groups.values() if v), [])
    hand = groups.get("hand") or groups.get("gripper") or []
    ee = root.find("end_effector")
    if not arm or ee is None:
        raise PlanningError(
            f"{srdf} needs an arm group and an end_effector. Groups there: {sorted(groups)}"
        )
    joints = {j.get("name"): j for j in ET.parse(urdf).getroot().iter("joint")}
    home = None
    for st in root.iter("group_state"):
        if st.get("name") in ("default", "home"):
            vals = {j.get("name"): float(j.get("value")) for j in st.findall("joint")}
            if all(a in vals for a in arm):
                home = tuple(vals[a] for a in arm)
    hand_links = tuple(joints[j].find("child").get("link") for j in hand if j in joints)
    pkg = package_dirs or tuple(
        str(p) for p in list(u.resolve().parents)[:6]
    )  # package:// roots to try
    return RobotSpec(
        name=u.stem,
        urdf=str(u),
        srdf=str(srdf),
        package_dirs=tuple(pkg),
        arm_joints=tuple(arm),
        gripper_joints=tuple(hand),
        tcp_frame=ee.get("parent_link"),
        hand_links=hand_links + (ee.get("parent_link"),),
        home=home,
        base_pose=DEFAULT_PANDA_BASE if base_pose is None else base_pose,
    )


def get_robot_spec(name: str, base_pose: np.ndarray | None = None) -> RobotSpec:
    """Robot spec by registered name ("panda") or by the path of a URDF (with its SRDF)."""
    if name.endswith(".urdf"):
        return spec_from_urdf(name, base_pose=base_pose)
    if name not in ROBOTS:
        raise PlanningError(
            f"Unknown robot {name!r}. Available robots: {sorted(ROBOTS)}, or the path of a URDF."
        )
    return ROBOTS[name](base_pose)


def parse_srdf_disabled(srdf: str | None) -> set[frozenset[str]]:
    """Link pairs whose collisions the SRDF disables (as frozensets of two link names)."""
    if srdf is None:
        return set()
    root = ET.parse(srdf).getroot()
    return {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}


@dataclass(frozen=True)
class LinkGeom:
    """One collision geometry of a robot link.

    Attributes:
        name: geometry name ("panda_link3_0").
        link: link (frame) name it belongs to.
        joint_id: pinocchio parent joint id.
        placement: (4, 4) geometry pose in the parent joint frame.
        geometry: the ``fcl.CollisionGeometry``.
        radius: bounding-sphere radius about the geometry origin [m].
        kind: "mesh", "box", "sphere", "cylinder" or "capsule"; ``size`` holds its parameters.
        size: box full extents / (radius,) / (radius, length) [m]; vertices for "mesh".
    """

    name: str
    link: str
    joint_id: int
    placement: np.ndarray
    geometry: object
    radius: float
    kind: str
    size: np.ndarray


class Robot:
    """Kinematics (pinocchio) and collision geometry (FCL) of a fixed-base arm.

    Configurations ``q`` passed to the public methods are arm configurations: (n_arm,) float64
    [rad or m], ordered as ``spec.arm_joints``; the fingers are held at ``finger`` [m].
    """

    def __init__(self, spec: RobotSpec):
        import pinocchio as pin

        self.spec = spec
        self._pin = pin
        self.model, self.collision_model, _ = pin.buildModelsFromUrdf(
            spec.urdf, package_dirs=list(spec.package_dirs)
        )
        self.data = self.model.createData()
        self._q_neutral = pin.neutral(self.model)  # (nq,) copied by full_q
        names = list(self.model.names)
        missing = [j for j in spec.arm_joints + spec.gripper_joints if j not in names]
        if missing:
            raise PlanningError(
                f"Joints {missing} are not in {spec.urdf}. Joints there: {names[1:]}"
            )
        self.arm_idx = np.array([self.model.joints[names.index(j)].idx_q for j in spec.arm_joints])
        self.arm_vidx = np.array([self.model.joints[names.index(j)].idx_v for j in spec.arm_joints])
        self.finger_idx = np.array(
            [self.model.joints[names.index(j)].idx_q for j in spec.gripper_joints]
        )
        self.lower = self.model.lowerPositionLimit[self.arm_idx].copy()
        self.upper = self.model.upperPositionLimit[self.arm_idx].copy()
        self.velocity_limit = self.model.velocityLimit[self.arm_idx].copy()
        if not self.model.existFrame(spec.tcp_frame):
            raise PlanningError(
                f"Tool frame {spec.tcp_frame!r} is not in the URDF. Frames: {[f.name for f in self.model.frames]}"
            )
        self.tcp_id = self.model.getFrameId(spec.tcp_frame)
        self.base = spec.base_pose.copy()
        self.geoms = self._load_geoms()
        self._geom_joints = sorted({g.joint_id for g in self.geoms})
        self._geom_joint_index = np.array([self._geom_joints.index(g.joint_id) for g in self.geoms])
        self._geom_joint_ids = np.array([g.joint_id for g in self.geoms], dtype=int)  # (G,)
        self._placements = np.stack([g.placement for g in self.geoms])
        self.self_pairs = self._self_collision_pairs(parse_srdf_disabled(spec.srdf))
        self.home = np.array(spec.home if spec.home is not None else (self.lower + self.upper) / 2)
        self.finger = spec.gripper_open

    # ----------------------------------------------------------------- geometry loading
    def _load_geoms(self) -> list[LinkGeom]:
        import fcl
        import trimesh

        out = []
        for g in self.collision_model.geometryObjects:
            link = self.model.frames[g.parentFrame].name
            M = g.placement.homogeneous.copy()
            kind = type(g.geometry).__name__
            if g.meshPath and Path(g.meshPath).is_file():
                mesh = trimesh.load(g.meshPath, force="mesh")
                verts = np.asarray(mesh.vertices) * np.asarray(g.meshScale)
                geom, hv = convex_from_vertices(verts)
                out.append(
                    LinkGeom(
                        g.name,
                        link,
                        g.parentJoint,
                        M,
                        geom,
                        float(np.linalg.norm(hv, axis=1).max()),
                        "mesh",
                        hv,
                    )
                )
            elif kind == "Box":
                size = 2.0 * np.asarray(g.geometry.halfSide)
                out.append(
                    LinkGeom(
                        g.name,
                        link,
                        g.parentJoint,
                        M,
                        fcl.Box(*size),
                        float(np.linalg.norm(size) / 2),
                        "box",
                        size,
                    )
                )
            elif kind == "Sphere":
                r = float(g.geometry.radius)
                out.append(
                    LinkGeom(
                        g.name, link, g.parentJoint, M, fcl.Sphere(r), r, "sphere", np.array([r])
                    )
                )
            elif kind in ("Cylinder", "Capsule"):
                r, hl = float(g.geometry.radius), float(g.geometry.halfLength)
                geom = fcl.Cylinder(r, 2 * hl) if kind == "Cylinder" else fcl.Capsule(r, 2 * hl)
                out.append(
                    LinkGeom(
                        g.name,
                        link,
                        g.parentJoint,
                        M,
                        geom,
                        float(np.hypot(r, hl) + r),
                        kind.lower(),
                        np.array([r, 2 * hl]),
                    )
                )
            else:
                raise PlanningError(f"Unsupported robot collision geometry {kind} ({g.name}).")
        return out

    def _self_collision_pairs(self, disabled: set[frozenset[str]]) -> np.ndarray:
        """(P, 2) int geometry index pairs to check for self-collision."""
        parent_of = {}
        for j in range(1, self.model.njoints):
            parent_of[j] = self.model.parents[j]
        pairs = []
        for a in range(len(self.geoms)):
            for b in range(a + 1, len(self.geoms)):
                ga, gb = self.geoms[a], self.geoms[b]
                if ga.link == gb.link or frozenset((ga.link, gb.link)) in disabled:
                    continue
                ja, jb = ga.joint_id, gb.joint_id
                if ja == jb or parent_of.get(ja) == jb or parent_of.get(jb) == ja:
                    continue  # adjacent links always touch at the joint
                pairs.append((a, b))
        return np.array(pairs, dtype=np.int64).reshape(-1, 2)

    # ----------------------------------------------------------------- kinematics
    def full_q(self, q: np.ndarray, finger: float | None = None) -> np.ndarray:
        """Arm configuration (n_arm,) -> pinocchio configuration (nq,)."""
        qf = self._q_neutral.copy()
        qf[self.arm_idx] = q
        qf[self.finger_idx] = self.finger if finger is None else finger
        return qf

    def _fk(self, q: np.ndarray, finger: float | None = None) -> None:
        self._pin.framesForwardKinematics(self.model, self.data, self.full_q(q, finger))

    def tcp_pose(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) tool-frame pose in the world frame at arm configuration q."""
        self._fk(q)
        return self.base @ self.data.oMf[self.tcp_id].homogeneous

    def frame_pose(self, q: np.ndarray, frame: str, finger: float | None = None) -> np.ndarray:
        """(4, 4) pose of any named frame (link) in the world frame."""
        self._fk(q, finger)
        return self.base @ self.data.oMf[self.model.getFrameId(frame)].homogeneous

    def tcp_jacobian(self, q: np.ndarray) -> np.ndarray:
        """(6, n_arm) Jacobian of the tool frame, world-aligned axes ([v; w], world frame)."""
        pin = self._pin
        qf = self.full_q(q)
        J = pin.computeFrameJacobian(
            self.model, self.data, qf, self.tcp_id, pin.LOCAL_WORLD_ALIGNED
        )
        R = self.base[:3, :3]
        Jw = np.vstack([R @ J[:3], R @ J[3:]])
        return Jw[:, self.arm_vidx]

    def geom_poses(self, q: np.ndarray, finger: float | None = None) -> np.ndarray:
        """(G, 4, 4) world poses of every collision geometry at arm configuration q."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, self.full_q(q, finger))
        # every joint's placement at once (indexing ``oMi`` copies an SE3 per call: slower)
        H = np.array([m.homogeneous for m in self.data.oMi.tolist()])  # (njoints, 4, 4), base frame
        return self.base @ H[self._geom_joint_ids] @ self._placements  # (G, 4, 4)

    def tcp_pose_of_geom_poses(self) -> np.ndarray:
        """(4, 4) tool-frame pose in the world frame at the configuration of the last
        :meth:`geom_poses` call (its joint placements, no forward kinematics of its own)."""
        self._pin.updateFramePlacement(self.model, self.data, self.tcp_id)
        return self.base @ self.data.oMf[self.tcp_id].homogeneous

    def random_q(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform arm configuration within the joint limits."""
        return rng.uniform(self.lower, self.upper)

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(((q >= self.lower - tol) & (q <= self.upper + tol)).all())

    def within_limits_many(self, Q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """(N,) bool: each of the (N, n_arm) configurations within the joint limits."""
        return ((Q >= self.lower - tol) & (Q <= self.upper + tol)).all(axis=1)

    def reach(self) -> tuple[np.ndarray, float]:
        """(shoulder (3,), radius [m]): the world position of the second arm joint at home and
        an upper bound of the tool frame's distance from it, the sum of the distances between
        consecutive arm joint origins and from the last to the tool frame (fixed by the links,
        whatever the configuration). A point farther from the shoulder cannot be reached."""
        jids = [self.model.getJointId(j) for j in self.spec.arm_joints]
        T_tcp = self.tcp_pose(self.home)  # forward kinematics at home: oMi below
        pts = [self.base[:3, :3] @ self.data.oMi[j].translation + self.base[:3, 3] for j in jids]
        pts = pts[1:] if len(pts) > 1 else pts
        chain = [*pts, T_tcp[:3, 3]]
        radius = float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(chain)))
        return np.asarray(pts[0], np.float64), radius


def load_robot(
    name_or_spec: str | RobotSpec = "panda", base_pose: np.ndarray | None = None
) -> Robot:
    """Load a robot by registered name ("panda") or from a ``RobotSpec``."""
    spec = (
        name_or_spec
        if isinstance(name_or_spec, RobotSpec)
        else get_robot_spec(name_or_spec, base_pose)
    )
    return Robot(spec)
