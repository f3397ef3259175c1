"""Inverse kinematics of the tool frame: damped least squares with joint limits, several seeds.

``build_ik`` makes an inspectable ``IKProblem`` (target pose, seeds, tolerances); ``solve_ik``
solves it. The error is the 6-vector [p_target - p; log(R_target R^T)] in the world frame
(metres, radians); each step solves (J J^T + lambda^2 I) dx = e, takes dq = J^T dx, clips the
step and clamps to the joint limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planners.errors import PlanningError
from planners.robot import Robot


@dataclass(frozen=True)
class IKConfig:
    """Solver settings.

    Attributes:
        damping: lambda of the damped least squares [-].
        max_iters: iterations per seed.
        pos_tol: position tolerance [m].
        rot_tol: orientation tolerance [rad].
        max_step: largest joint step per iteration [rad].
        n_random_seeds: random seeds tried after the given ones.
        posture_gain: null-space pull toward the posture (the robot's home) per iteration [-].
    """

    damping: float = 0.05
    max_iters: int = 150
    pos_tol: float = 1e-4
    rot_tol: float = 1e-3
    max_step: float = 0.3
    n_random_seeds: int = 8
    posture_gain: float = 0.0

    def __post_init__(self):
        if self.damping <= 0 or self.max_iters < 1 or self.pos_tol <= 0 or self.rot_tol <= 0:
            raise PlanningError(
                f"Invalid IKConfig {self}: damping, tolerances > 0 and max_iters >= 1."
            )


@dataclass(frozen=True)
class IKProblem:
    """A built IK problem: reach ``target`` (4, 4, world) from each of ``seeds`` (S, n_arm)."""

    target: np.ndarray
    seeds: np.ndarray
    config: IKConfig = field(default_factory=IKConfig)


@dataclass(frozen=True)
class IKResult:
    """Outcome: q (n_arm,), success, final errors [m], [rad], iterations used, seed index."""

    q: np.ndarray
    success: bool
    pos_err: float
    rot_err: float
    iterations: int
    seed_index: int


def _rot_log(R: np.ndarray) -> tuple[float, float, float]:
    """so(3) log of a rotation matrix: axis * angle [rad], as 3 floats."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    c = min(max((r00 + r11 + r22 - 1) / 2, -1.0), 1.0)
    th = float(np.arccos(c))  # numpy's, not math.acos: they differ in the last bit
    w0, w1, w2 = r21 - r12, r02 - r20, r10 - r01
    if th < 1e-9:
        return w0 / 2, w1 / 2, w2 / 2
    if np.pi - th < 1e-6:
        # near pi: axis from the diagonal
        w = np.array([w0, w1, w2])
        ax = np.sqrt(np.maximum((np.diag(R) + 1) / 2, 0))
        ax *= np.sign(w + (np.abs(w) < 1e-12))
        return tuple((ax * th).tolist())
    s = 2 * math.sin(th)
    return w0 * th / s, w1 * th / s, w2 * th / s


def pose_error(T: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(6,) [dp; dw] from pose T to target, world frame [m, rad]."""
    (t0, t1, t2), (p0, p1, p2) = target[:3, 3].tolist(), T[:3, 3].tolist()
    return np.array([t0 - p0, t1 - p1, t2 - p2, *_rot_log(target[:3, :3] @ T[:3, :3].T)])


def _error_norms(e: np.ndarray) -> tuple[float, float]:
    """Euclidean norms of the position and the rotation part of a (6,) ``pose_error`` [m, rad]."""
    x0, x1, x2, w0, w1, w2 = e.tolist()
    return math.sqrt(x0 * x0 + x1 * x1 + x2 * x2), math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)


def _base_shift(robot: Robot) -> np.ndarray | None:
    """The robot base's translation (3,) [m, world] when its rotation is exactly the identity
    (the tool pose is then pinocchio's with the translation added, the Jacobian pinocchio's:
    see ``_tcp_pose_jacobian``), else None."""
    b = robot.base
    return b[:3, 3].copy() if np.array_equal(b[:3, :3], np.eye(3)) else None


def _tcp_pose_jacobian(
    robot: Robot, qf: np.ndarray, shift: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(4, 4) tool pose and (6, n_arm) tool Jacobian ([v; w], world-aligned axes), world frame,
    at pinocchio configuration qf (nq,) from one pinocchio pass (the values of
    ``robot.tcp_pose`` and ``robot.tcp_jacobian``).

    With ``shift`` = ``_base_shift(robot)`` (a base that only translates) the base is folded
    in without the matrix products: ``base @ H`` has rotation 1 * R + 0 * ... = R and
    translation 1 * p + 0 * ... + t * 1, whose one rounding is that of p + t, so the values
    are those of the products exactly (at most the sign of a zero entry differs; tests check
    bit equality); the Jacobian's rows are pinocchio's likewise."""
    pin = robot._pin
    J = pin.computeFrameJacobian(robot.model, robot.data, qf, robot.tcp_id, pin.LOCAL_WORLD_ALIGNED)
    H = robot.data.oMf[robot.tcp_id].homogeneous  # a fresh (4, 4) array: the tool in the base
    av = _columns(robot.arm_vidx)  # the arm's columns: a view (as ``_solve_one`` takes them)
    if shift is not None:
        H[:3, 3] += shift
        return H, J[:, av]
    Jw = (robot.base[:3, :3] @ J.reshape(2, 3, -1)).reshape(6, -1)  # J: (6, nv); tool placed
    return robot.base @ H, Jw[:, av]


def build_ik(
    robot: Robot,
    target: np.ndarray,
    seeds: np.ndarray | list | None = None,
    config: IKConfig = IKConfig(),
    rng: np.random.Generator | None = None,
) -> IKProblem:
    """IK problem for ``target`` (4, 4) with the given seeds (default: home) plus random ones."""
    T = np.asarray(target, np.float64)
    if T.shape != (4, 4):
        raise PlanningError(f"IK target must be a (4, 4) pose, got shape {T.shape}.")
    given = np.atleast_2d(np.asarray(seeds if seeds is not None else robot.home, np.float64))
    rng = rng if rng is not None else np.random.default_rng(0)
    rand = np.array([robot.random_q(rng) for _ in range(config.n_random_seeds)]).reshape(
        -1, len(robot.lower)
    )
    return IKProblem(T, np.vstack([given, rand]), config)


def _limit_margin(robot: Robot, q: np.ndarray) -> float:
    """Smallest distance to a joint limit, as a fraction of the joint's range."""
    return float(np.min(np.minimum(q - robot.lower, robot.upper - q) / (robot.upper - robot.lower)))


def _columns(idx: np.ndarray) -> slice | np.ndarray:
    """``idx`` (a 1-D int index array) as a slice when it is a run of consecutive integers
    (indexing with it then takes a view of the same values, not a gather), else ``idx``."""
    i = np.asarray(idx).tolist()
    if i and i == list(range(i[0], i[0] + len(i))):
        return slice(i[0], i[0] + len(i))
    return idx


def _dls_step(J: np.ndarray, e: np.ndarray, damp: np.ndarray, gain: float, h: np.ndarray):
    """The damped least squares joint step (n_arm,) [rad] of one seed: J^T x with
    (J J^T + damp) x = e solved by Cholesky (``eigenpy.LLT``, pinocchio's Eigen binding: one
    C++ call where ``np.linalg.inv`` spends ~20 us in Python around LAPACK), plus ``gain`` (h -
    J^T (J J^T + damp)^-1 J h): the pull toward the posture h = home - q (n_arm,) [rad] in the
    task's null space. J: (6, n_arm) tool Jacobian, e: (6,) pose error, damp: (6, 6)
    lambda^2 I. ``_solve_seeds`` does each operation alike, seed by seed (the same floats)."""
    import eigenpy

    llt = eigenpy.LLT(J @ J.T + damp)
    dq = J.T @ llt.solve(e)
    if gain > 0:
        dq += gain * (h - J.T @ llt.solve(J @ h))
    return dq


def _solve_one(
    robot: Robot, target: np.ndarray, q: np.ndarray, cfg: IKConfig, start: int = 0
) -> tuple[np.ndarray, float, float, int]:
    """Damped least squares from ``q`` (n_arm,) [rad] toward ``target`` (4, 4, world), from
    iteration ``start`` on: (q (n_arm,), pos_err [m], rot_err [rad], last iteration).

    Each iteration is ``_tcp_pose_jacobian``, ``pose_error`` and ``_error_norms`` then
    ``_dls_step``, with the base's translation (``_base_shift``) added to the position in
    Python floats (the same one rounding) and pinocchio's arrays read once: written out
    here, not called, because this is the planners' hottest loop (77 against 89 us an
    iteration calling them, the same floats)."""
    pin, model, data, tcp = robot._pin, robot.model, robot.data, robot.tcp_id
    q = np.clip(q.copy(), robot.lower, robot.upper)
    qf = robot.full_q(q)
    damp = cfg.damping**2 * np.eye(6)
    shift = _base_shift(robot)
    s0, s1, s2 = shift.tolist() if shift is not None else (0.0, 0.0, 0.0)
    aq, av = _columns(robot.arm_idx), _columns(robot.arm_vidx)
    Rt, (t0, t1, t2) = target[:3, :3], target[:3, 3].tolist()
    lo, hi, home, gain, ms = robot.lower, robot.upper, robot.home, cfg.posture_gain, cfg.max_step
    it = start
    for it in range(start, cfg.max_iters):
        qf[aq] = q
        if shift is None:
            T, J = _tcp_pose_jacobian(robot, qf, None)
            p0, p1, p2 = T[:3, 3].tolist()
        else:
            J = pin.computeFrameJacobian(model, data, qf, tcp, pin.LOCAL_WORLD_ALIGNED)[:, av]
            T = data.oMf[tcp].homogeneous
            (_, _, _, p0), (_, _, _, p1), (_, _, _, p2), _ = T.tolist()
            p0, p1, p2 = p0 + s0, p1 + s1, p2 + s2
        x0, x1, x2 = t0 - p0, t1 - p1, t2 - p2
        w0, w1, w2 = _rot_log(Rt @ T[:3, :3].T)
        pe = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        re = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if pe < cfg.pos_tol and re < cfg.rot_tol:
            return q, pe, re, it
        dq = _dls_step(J, np.array([x0, x1, x2, w0, w1, w2]), damp, gain, home - q)
        n = max(map(abs, dq.tolist()))
        if n > ms:
            dq *= ms / n
        q = np.minimum(np.maximum(q + dq, lo), hi)
    pe, re = _error_norms(pose_error(robot.tcp_pose(q), target))  # at the last step's q
    return q, pe, re, it


#: with at most this many seeds still running, ``_solve_seeds`` goes on seed by seed (the array
#: operations' overhead is then larger than what they save)
SERIAL_BELOW = 3


def _pose_errors(T: np.ndarray, target: np.ndarray):
    """``pose_error`` and ``_error_norms`` of (m, 4, 4) tool poses ``T`` (world) toward
    ``target`` (4, 4), rows at once with the scalar code's operations in its order (the same
    floats): (e (m, 6) [p_target - p; log(R_target R^T)], pos_err (m,) [m], rot_err (m,)
    [rad])."""
    R = target[:3, :3] @ T[:, :3, :3].swapaxes(1, 2)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R.reshape(len(T), 9).T
    th = np.arccos(np.minimum(np.maximum((r00 + r11 + r22 - 1) / 2, -1.0), 1.0))
    w = np.stack((r21 - r12, r02 - r20, r10 - r01), axis=1)
    s2 = 2 * np.array([math.sin(x) for x in th.tolist()])
    with np.errstate(divide="ignore", invalid="ignore"):  # th = 0: that row is redone
        e = np.concatenate((target[:3, 3] - T[:, :3, 3], w * th[:, None] / s2[:, None]), axis=1)
    odd = (th < 1e-9) | (np.pi - th < 1e-6)
    if odd.any():  # an angle near 0 or pi: that row's log as _rot_log takes it
        for j in np.flatnonzero(odd).tolist():
            e[j, 3:] = _rot_log(R[j])
    x0, x1, x2, w0, w1, w2 = (e * e).T
    return e, np.sqrt(x0 + x1 + x2), np.sqrt(w0 + w1 + w2)


def _solve_seeds(robot: Robot, target: np.ndarray, seeds: np.ndarray, cfg: IKConfig) -> list:
    """Damped least squares from each of ``seeds`` (S, n_arm) [rad] toward ``target`` (4, 4,
    world), all seeds in lockstep: pinocchio's Jacobian per seed, the rest of each step for all
    the seeds still running in array operations. Returns per seed (q (n_arm,), pos_err [m],
    rot_err [rad], iterations): the same floats as solving each seed alone with
    ``_tcp_pose_jacobian``, ``pose_error`` and ``_error_norms`` (each array operation is the
    scalar code's operation, in the same order, on every seed's slice; tests check the results
    bit for bit)."""
    import eigenpy

    pin, model, data, tcp = robot._pin, robot.model, robot.data, robot.tcp_id
    S, nv = len(seeds), robot.model.nv
    aq, av = _columns(robot.arm_idx), _columns(robot.arm_vidx)
    Q = np.minimum(np.maximum(np.array(seeds, np.float64), robot.lower), robot.upper)
    qf = [robot.full_q(q) for q in Q]
    idx = list(range(S))  # the seeds still running, in the rows of Q
    Jall, H = np.empty((S, 6, nv)), np.empty((S, 4, 4))
    base3 = robot.base[:3, :3]
    shift = _base_shift(robot)
    damp = cfg.damping**2 * np.eye(6)
    ms, out = cfg.max_step, [None] * S
    for it in range(cfg.max_iters):
        m = len(idx)
        if m <= SERIAL_BELOW:  # the same floats seed by seed, from this iteration on
            for j, si in enumerate(idx):
                out[si] = _solve_one(robot, target, Q[j], cfg, it)
            return out
        for j in range(m):
            f = qf[j]
            f[aq] = Q[j]
            Jall[j] = pin.computeFrameJacobian(model, data, f, tcp, pin.LOCAL_WORLD_ALIGNED)
            H[j] = data.oMf[tcp].homogeneous
        if shift is None:
            T = robot.base @ H[:m]
        else:  # the base folded in as _tcp_pose_jacobian does (H is refilled every iteration)
            T = H[:m]
            T[:, :3, 3] += shift
        e, pe, re = _pose_errors(T, target)
        done = (pe < cfg.pos_tol) & (re < cfg.rot_tol)
        if shift is None:
            J = (base3 @ Jall[:m].reshape(m, 2, 3, nv)).reshape(m, 6, nv)[:, :, av]
        else:
            J = Jall[:m][:, :, av]
        if done.any():
            for j in np.flatnonzero(done).tolist():
                out[idx[j]] = (Q[j].copy(), float(pe[j]), float(re[j]), it)
            keep = np.flatnonzero(~done)
            if not len(keep):
                return out
            idx, qf = [idx[j] for j in keep.tolist()], [qf[j] for j in keep.tolist()]
            Q, J, e = Q[keep], J[keep], e[keep]
        Jt = J.swapaxes(1, 2)
        A = J @ Jt + damp  # _dls_step's operations, the solves seed by seed
        X = np.empty((len(Q), 6))
        llts = [eigenpy.LLT(a) for a in A]
        for j, llt in enumerate(llts):
            X[j] = llt.solve(e[j])
        dq = (Jt @ X[:, :, None])[:, :, 0]
        if cfg.posture_gain > 0:
            h = robot.home - Q
            Jh = (J @ h[:, :, None])[:, :, 0]
            for j, llt in enumerate(llts):
                X[j] = llt.solve(Jh[j])
            dq += cfg.posture_gain * (h - (Jt @ X[:, :, None])[:, :, 0])
        big = np.abs(dq).max(axis=1)
        dq *= np.divide(ms, big, out=np.ones(len(big)), where=big > ms)[:, None]  # x 1: as is
        Q = np.minimum(np.maximum(Q + dq, robot.lower), robot.upper)
    for j, si in enumerate(idx):  # no convergence: the error at the last step's configuration
        pe, re = _error_norms(pose_error(robot.tcp_pose(Q[j]), target))
        out[si] = (Q[j].copy(), pe, re, cfg.max_iters - 1)
    return out


def solve_ik(
    robot: Robot,
    problem: IKProblem,
    first: bool = True,
    min_margin: float = 0.03,
    preferred: int = 0,
) -> IKResult:
    """Solve from each seed in turn.

    With ``first`` the first success is returned; otherwise every seed is solved and, among the
    successes at least ``min_margin`` (fraction of each joint's range) from the joint limits, the
    one closest to the first seed wins (a short, well-conditioned motion from there); failing
    that, the success farthest from the limits. Without any success, the result closest to the
    target is returned (``success=False``). With ``preferred`` = P > 0 (and not ``first``), the
    choice is made among the first P seeds' results alone when one of them succeeds at least
    ``min_margin`` from the limits (the remaining seeds are not solved).

    The seeds are solved in batches (``_solve_seeds``: the first seed, then the rest with
    ``first``; else the first P, then the rest): the results are those of solving one seed
    after another.
    """
    cfg = problem.config
    best: IKResult | None = None
    best_ok: IKResult | None = None
    near: IKResult | None = None
    ref = problem.seeds[0]
    S = len(problem.seeds)
    cut = 1 if first else preferred if 0 < preferred < S else S
    done: list = []
    for si in range(S):
        if not first and preferred and si == preferred and near is not None:
            break  # a well-conditioned solution from the preferred seeds
        if si == len(done):  # the next batch of seeds
            done += _solve_seeds(
                robot, problem.target, problem.seeds[si : cut if si < cut else S], cfg
            )
        q, pe, re, it = done[si]
        res = IKResult(q, pe < cfg.pos_tol and re < cfg.rot_tol, pe, re, it, si)
        if res.success:
            if first:
                return res
            if best_ok is None or _limit_margin(robot, res.q) > _limit_margin(robot, best_ok.q):
                best_ok = res
            if _limit_margin(robot, res.q) >= min_margin and (
                near is None or np.abs(res.q - ref).sum() < np.abs(near.q - ref).sum()
            ):
                near = res
        elif best is None or pe + 0.1 * re < best.pos_err + 0.1 * best.rot_err:
            best = res
    return near if near is not None else best_ok if best_ok is not None else best
