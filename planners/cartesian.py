"""Straight-line Cartesian tool motions as joint-space polylines (chained IK, constant orientation)."""

from __future__ import annotations

import numpy as np

from planners.ik import IKConfig, IKProblem, solve_ik
from planners.robot import Robot


def cartesian_path(
    robot: Robot,
    q_start: np.ndarray,
    T_goal: np.ndarray,
    step: float = 0.005,
    max_joint_jump: float = 0.15,
    ik: IKConfig = IKConfig(),  # noqa: B008 - a frozen dataclass: immutable
    valid=None,
    partial: bool = False,
) -> np.ndarray | None:
    """Joint waypoints that move the tool in a straight line from FK(q_start) to ``T_goal``.

    Orientation is interpolated by slerp (constant when start and goal agree). Each waypoint is
    solved by IK warm-started from the previous one.

    Args:
        robot: the robot.
        q_start: (n,) start configuration [rad].
        T_goal: (4, 4) goal tool pose, world frame.
        step: Cartesian spacing of the waypoints [m].
        max_joint_jump: largest allowed joint change between consecutive waypoints [rad]
            (larger means the IK switched branches or hit a singularity).
        ik: IK settings (random seeds are not used: continuity matters).
        valid: optional state validity callable; a waypoint failing it ends the path.
        partial: return the longest feasible prefix instead of None.

    Returns:
        (M, n) waypoints including q_start, or None if some waypoint has no continuous IK (or is
        invalid) and ``partial`` is False.
    """
    from scipy.spatial.transform import Rotation, Slerp

    T0 = robot.tcp_pose(q_start)
    dist = float(np.linalg.norm(T_goal[:3, 3] - T0[:3, 3]))
    ang = float(np.linalg.norm(Rotation.from_matrix(T_goal[:3, :3] @ T0[:3, :3].T).as_rotvec()))
    n = max(1, int(np.ceil(max(dist / step, ang / 0.05))))
    slerp = Slerp([0, 1], Rotation.from_matrix(np.stack([T0[:3, :3], T_goal[:3, :3]])))
    R = slerp(np.arange(1, n + 1) / n).as_matrix() if ang > 1e-9 else None  # (n, 3, 3)
    out = [np.asarray(q_start, np.float64)]
    q = out[0]
    for k in range(1, n + 1):
        s = k / n
        T = np.eye(4)
        T[:3, :3] = R[k - 1] if R is not None else T0[:3, :3]
        T[:3, 3] = (1 - s) * T0[:3, 3] + s * T_goal[:3, 3]
        res = solve_ik(robot, IKProblem(T, q[None], ik))
        if (
            not res.success
            or np.abs(res.q - q).max() > max_joint_jump
            or (valid is not None and not valid(res.q))
        ):
            return np.array(out) if partial else None
        q = res.q
        out.append(q)
    return np.array(out)
