"""Straight-line Cartesian tool motions as joint-space polylines (chained IK, constant orientation)."""

from __future__ import annotations

import numpy as np

from planners.ik import IKConfig, IKProblem, solve_ik
from planners.ompl_plan import first_invalid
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
        valid: optional state validity callable; a waypoint failing it ends the path. One with
            ``first_invalid`` (a ``CollisionChecker``) checks the waypoints a chunk at a time
            (4, 8, 16, ... 64 of them; their IK is solved first), the same answer as waypoint
            by waypoint.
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
    q, k, size = out[0], 1, 4
    while k <= n:  # the waypoints a chunk at a time: IK one by one, then validity at once
        end = min(n, k + size - 1)
        chunk, broken = [], False
        for j in range(k, end + 1):
            s = j / n
            T = np.eye(4)
            T[:3, :3] = R[j - 1] if R is not None else T0[:3, :3]
            T[:3, 3] = (1 - s) * T0[:3, 3] + s * T_goal[:3, 3]
            res = solve_ik(robot, IKProblem(T, q[None], ik))
            if not res.success or np.abs(res.q - q).max() > max_joint_jump:
                broken = True
                break
            q = res.q
            chunk.append(q)
        if valid is not None and chunk:
            i = first_invalid(valid, np.array(chunk))
            if i >= 0:
                chunk, broken = chunk[:i], True
        out += chunk
        if broken:
            return np.array(out) if partial else None
        k, size = end + 1, min(2 * size, 64)
    return np.array(out)
