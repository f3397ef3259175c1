"""Forward kinematics of many arm configurations at once, in numpy.

pinocchio evaluates one configuration per call, and reading its joint placements back into
numpy costs about 25 us per configuration in Python; the collision checker asks for the poses of
every state of a motion at once (a few to a few hundred), where a chain of 1-dof joints
vectorised over the N configurations costs about 1 us each. ``BatchFK`` reads the chain from
the pinocchio model (joint placements, parents, and each arm joint's motion, found by moving it
1 rad or 1 m), holds the other joints (the fingers) where ``Robot.full_q`` puts them, and gives
the same poses as ``Robot.geom_poses`` / ``Robot.tcp_pose`` (to ~1e-15 m; tests check it).
Arm joints must be revolute or prismatic with one degree of freedom.
"""

from __future__ import annotations

import numpy as np

from planners.errors import PlanningError


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _joint_motion(model, data, pin, q_ref: np.ndarray, j: int) -> tuple[str, np.ndarray]:
    """("R" or "P", unit axis (3,) in the joint frame) of 1-dof joint ``j``: its transform at
    q_ref with the joint moved by 1, relative to its placement."""
    q = q_ref.copy()
    q[model.joints[j].idx_q] = 0.0
    pin.forwardKinematics(model, data, q)
    M0 = data.liMi[j].homogeneous.copy()
    q[model.joints[j].idx_q] = 1.0
    pin.forwardKinematics(model, data, q)
    D = np.linalg.inv(M0) @ data.liMi[j].homogeneous
    R, t = D[:3, :3], D[:3, 3]
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * np.sin(1.0))
    if np.allclose(R, np.eye(3), atol=1e-9) and abs(np.linalg.norm(t) - 1) < 1e-9:
        return "P", t / np.linalg.norm(t)
    if np.linalg.norm(t) < 1e-9 and abs(np.linalg.norm(w) - 1) < 1e-9:
        return "R", w / np.linalg.norm(w)
    raise PlanningError(
        f"Joint {model.names[j]!r} is neither revolute nor prismatic with one degree of freedom; "
        "batched forward kinematics supports only those."
    )


class BatchFK:
    """Vectorised forward kinematics of ``robot`` (a ``planners.robot.Robot``).

    ``poses(Q)`` maps (N, n_arm) arm configurations [rad / m] to the (N, G, 4, 4) world poses of
    the robot's collision geometries and the (N, 4, 4) world pose of the tool frame.
    """

    def __init__(self, robot):
        pin, model, data = robot._pin, robot.model, robot.model.createData()
        q_ref = robot.full_q(robot.home)
        arm_q = {int(i): a for a, i in enumerate(robot.arm_idx)}
        self.parents = [int(model.parents[j]) for j in range(model.njoints)]
        self.fixed: dict[int, np.ndarray] = {}  # joint -> (4, 4) parent-to-joint, not planned
        self.moving: dict[int, tuple] = {}  # joint -> (placement (4, 4), kind, axis, arm index)
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if jm.nq == 1 and jm.idx_q in arm_q:
                kind, axis = _joint_motion(model, data, pin, q_ref, j)
                M = model.jointPlacements[j].homogeneous.copy()
                self.moving[j] = (M, kind, axis, arm_q[jm.idx_q])
            elif any(int(i) in arm_q for i in range(jm.idx_q, jm.idx_q + jm.nq)):
                raise PlanningError(f"Arm joint {model.names[j]!r} has {jm.nq} coordinates.")
        pin.forwardKinematics(model, data, q_ref)  # the joints not planned, where full_q puts them
        for j in range(1, model.njoints):
            if j not in self.moving:
                self.fixed[j] = data.liMi[j].homogeneous.copy()
        self.base = robot.base.copy()
        # a geometry, the tool frame or a planned joint on a joint that is not planned hangs,
        # through fixed transforms, from the nearest planned ancestor (or the base): fold those
        anchor = [self._anchor(j) for j in range(model.njoints)]
        self.steps = []  # per planned joint, parents first: (joint, anchor, transform, ...)
        for j in sorted(self.moving):  # pinocchio numbers joints parents first
            M, kind, axis, a = self.moving[j]
            p, Mp = anchor[self.parents[j]]
            K = _skew(axis)
            self.steps.append((j, p, Mp @ M, kind, axis, K, K @ K, a))
        self.geom_joint = np.array([anchor[g.joint_id][0] for g in robot.geoms], dtype=int)
        self.placements = np.stack([anchor[g.joint_id][1] @ g.placement for g in robot.geoms])
        frame = model.frames[robot.tcp_id]
        self.tcp_joint, M = anchor[int(frame.parentJoint)]
        self.tcp_placement = M @ frame.placement.homogeneous
        self.njoints = model.njoints

    def _anchor(self, j: int) -> tuple[int, np.ndarray]:
        """(the nearest planned joint at or above ``j`` (0: the base), (4, 4) transform from it
        to joint ``j`` through the fixed joints between)."""
        M = np.eye(4)
        while j > 0 and j in self.fixed:
            M = self.fixed[j] @ M
            j = self.parents[j]
        return j, M

    def poses(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, G, 4, 4) geometry poses and (N, 4, 4) tool poses, world frame, at (N, n_arm) Q."""
        Q = np.atleast_2d(np.asarray(Q, np.float64))
        H = np.empty((len(Q), self.njoints, 4, 4))
        H[:, 0] = self.base
        for j, p, M, kind, axis, K, K2, a in self.steps:
            B = H[:, p] @ M  # the joint frame at zero motion
            R = B[:, :3, :3]
            x = Q[:, a][:, None, None]
            if kind == "R":  # R Rot(axis, x) = R (I + sin(x) [axis] + (1 - cos(x)) [axis]^2)
                B[:, :3, :3] = R + np.sin(x) * (R @ K) + (1 - np.cos(x)) * (R @ K2)
            else:
                B[:, :3, 3] += x[:, :, 0] * (R @ axis)
            H[:, j] = B
        return H[:, self.geom_joint] @ self.placements, H[:, self.tcp_joint] @ self.tcp_placement
