"""Shelf retrieval: reach, grasp a named object, pull it out, carry it to a place configuration.

``build_retrieval`` loads nothing itself: it takes the robot and the K scene samples, checks the
target, builds the robust collision checker and the grasp candidates. ``solve_retrieval`` runs the
task, per grasp candidate (best first) until one works:

1. IK of the grasp (collision-free with the hand open, in all required samples);
2. approach: straight Cartesian line from the pre-grasp (``pregrasp_distance`` back) to the grasp;
3. attach the target to the tool; lift ``lift_height`` straight up (contacts between the target
   and what it stood on are allowed for this segment only);
4. retreat: pull straight back along the horizontal approach direction until the target is clear of
   the geometry in front of it (plus ``retreat_margin``);
5. OMPL transit home -> pre-grasp (target an obstacle) and transfer retreat -> place (target
   attached, checked against everything else), shortcut-smoothed;
then time-parameterised and re-checked densely in every sample.

When no grasp works, ``UnreachableError`` (or ``NoPlanError`` when time ran out) carries
``.reason``, a :class:`planners.reasons.Unreachable`: per stage that failed, why, with what was
measured (the target's width against the gripper's opening, the distance to the grasp against
the arm's reach, what collided with what, the planner's time).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from planners.cartesian import cartesian_path
from planners.collision import CheckerConfig, CollisionChecker
from planners.errors import NoPlanError, PlanningError, UnreachableError
from planners.grasps import Grasp, GraspConfig, sample_grasps, target_widths
from planners.ik import IKConfig, build_ik, solve_ik
from planners.ompl_plan import MotionConfig, build_motion_problem, motion_valid, solve_motion
from planners.reasons import StageFailure, Unreachable, describe_collisions
from planners.robot import Robot
from planners.smoothing import shortcut
from planners.stage_clock import StageClock
from planners.timing import TimingConfig, time_parameterize
from planners.world import SceneSample, check_target

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RetrievalConfig:
    """Task settings (lengths in metres, angles in radians, times in seconds).

    Attributes:
        motion: OMPL settings (planner, time limit, validation resolution, seed).
        grasp, ik, checker, timing: the pieces' settings.
        lift_height: straight lift after the grasp [m] (less if the shelf above is closer).
        min_lift: smallest acceptable lift [m].
        min_approach: shortest acceptable straight approach [m] (it is as long as needed to start
            outside the shelf, or ``grasp.pregrasp_distance``, when the arm can).
        retreat_margin: extra pull beyond the geometry in front of the target [m].
        min_retreat: smallest pull-out distance [m].
        cartesian_step: waypoint spacing of straight tool motions [m].
        dense_resolution: joint step of the final per-sample re-check [rad].
        max_grasps: grasp candidates tried at most.
        motion_time: OMPL time per joint-space motion [s] (the whole task is capped by
            ``motion.time_limit``), so one hard grasp does not use up the budget of the others.
        smoothing_iterations: shortcut attempts per OMPL segment.
        place: (n,) place configuration [rad]; None = the robot's home. If it is in collision with
            the target in hand, the nearest free variation of joints 4-7 (+-0.4, +-0.8 rad) is used.
        grasp_dwell: time the gripper is given to close [s].
        seed: seed of every numpy random step (grasp sampling, IK seeds, shortcutting).
    """

    motion: MotionConfig = field(default_factory=MotionConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    ik: IKConfig = field(default_factory=IKConfig)
    checker: CheckerConfig = field(default_factory=CheckerConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    lift_height: float = 0.02
    min_lift: float = 0.004
    min_approach: float = 0.05
    retreat_margin: float = 0.03
    min_retreat: float = 0.10
    cartesian_step: float = 0.005
    dense_resolution: float = 0.005
    max_grasps: int = 40
    motion_time: float = 2.0
    smoothing_iterations: int = 40
    place: tuple[float, ...] | None = None
    grasp_dwell: float = 0.5
    seed: int = 0


@dataclass(frozen=True)
class RetrievalProblem:
    """A built retrieval problem (inspect before solving)."""

    robot: Robot
    samples: tuple[SceneSample, ...]
    target: str
    checker: CollisionChecker
    grasps: tuple[Grasp, ...]
    start: np.ndarray
    place: np.ndarray
    config: RetrievalConfig
    build_clock: StageClock = field(default_factory=StageClock)


@dataclass(frozen=True)
class Phase:
    """A planned phase: name, checker mode, joint polyline (M, n), gripper value [m]."""

    name: str
    mode: str
    path: np.ndarray
    gripper: float


@dataclass(frozen=True)
class RetrievalPlan:
    """The result. times (T,) [s], positions (T, n) [rad], gripper (T,) [m per finger]; phases with
    their start/end times; clearance (K,) [m] minimum distance to all non-target geometry per
    sample; collides (K,) bool from the dense re-check; stats (planning time, checks/s, ...)."""

    joint_names: tuple[str, ...]
    gripper_joint: str
    times: np.ndarray
    positions: np.ndarray
    gripper: np.ndarray
    phases: tuple[Phase, ...]
    phase_times: tuple[tuple[str, float, float], ...]
    grasp: Grasp
    target: str
    sample_files: tuple[str, ...]
    clearance: np.ndarray
    collides: np.ndarray
    stats: dict

    def to_dict(self) -> dict:
        return {
            "format_version": 1,
            "status": "planned",
            "target": self.target,
            "samples": list(self.sample_files),
            "joint_names": list(self.joint_names),
            "gripper_joint": self.gripper_joint,
            "times": self.times.tolist(),
            "positions": self.positions.tolist(),
            "gripper": self.gripper.tolist(),
            "phases": [{"name": n, "t_start": a, "t_end": b} for n, a, b in self.phase_times],
            "waypoints": {p.name: p.path.tolist() for p in self.phases},
            "grasp": self.grasp.to_dict(),
            "clearance_per_sample": self.clearance.tolist(),
            "min_clearance": float(self.clearance.min()),
            "collides_per_sample": self.collides.tolist(),
            "stats": self.stats,
        }


def build_retrieval(
    robot: Robot,
    samples: list[SceneSample],
    target: str,
    config: RetrievalConfig = RetrievalConfig(),
    start: np.ndarray | None = None,
) -> RetrievalProblem:
    """Check the target in every sample, build the robust checker and the grasp candidates
    (their wall times in ``build_clock``: ``checker``, ``grasps``)."""
    clock = StageClock()
    check_target(samples, target)
    with clock("checker"):
        checker = CollisionChecker(robot, samples, target, config.checker)
    rng = np.random.default_rng(config.seed)
    # grasps on the hull of the target's parts in every sample: the jaws open around its
    # largest plausible extent, so a grasp is not tied to one sample's guess of the hidden side
    per_sample = [
        np.vstack([g.world_vertices() for g in s.object_geoms(target)] or [np.zeros((0, 3))])
        for s in samples
    ]
    for s, v in zip(samples, per_sample):
        if len(v) < 4:
            raise PlanningError(f"Target {target!r} has no collision geometry in {s.path}.")
    pts = np.vstack(per_sample)
    rejected: dict = {}
    with clock("grasps"):
        grasps = sample_grasps(pts, robot.base[:3, 3], config.grasp, rng, rejected)
    if not grasps:
        f = _no_grasp(pts, config.grasp, rejected)
        reason = Unreachable(target, f, (f,), time_limit_s=config.motion.time_limit)
        raise UnreachableError(reason.message(), reason)
    q0 = np.asarray(start if start is not None else robot.home, np.float64)
    place = np.asarray(config.place if config.place is not None else robot.home, np.float64)
    return RetrievalProblem(
        robot, tuple(samples), target, checker, tuple(grasps), q0, place, config, clock
    )


class _Diagnostics:
    """Failure diagnostics (what collided, why a straight motion stopped) are looked up for the
    first ``detailed`` failures of each (stage, code) only, and the time they take [s]
    (``seconds``) is given back to the planning deadline: explaining a failure costs no
    planning time."""

    def __init__(self, detailed: int = 3):
        self.detailed, self.seconds, self._counts = detailed, 0.0, {}

    def run(self, stage: str, code: str, fn, *args, default=None):
        """``fn(*args)``, timed, or ``default`` past the first ``detailed`` of (stage, code)."""
        k = (stage, code)
        self._counts[k] = self._counts.get(k, 0) + 1
        if self._counts[k] > self.detailed:
            return default
        t = time.perf_counter()
        try:
            return fn(*args)
        finally:
            self.seconds += time.perf_counter() - t


def _with(found: list[dict] | None) -> tuple[str, dict]:
    """(": what collides", {"with": found}) or ("", {}) when not looked up."""
    if found is None:
        return "", {}
    return f": {describe_collisions(found)}", {"with": found}


def _mm(x: float) -> str:
    return f"{1000 * x:.0f} mm"


def _no_grasp(pts: np.ndarray, gc: GraspConfig, rejected: dict) -> StageFailure:
    """Why ``sample_grasps`` found nothing on the target's points: its widths against the
    gripper's opening, and what dropped the sampled contacts (``rejected``)."""
    w = target_widths(pts)
    d = {**w, "max_opening_m": gc.max_width, "min_width_m": gc.min_width, "rejected": rejected}
    n, nh = w["narrowest_m"], w["narrowest_horizontal_m"]
    if n >= gc.max_width:
        msg = (
            f"no grasp fits: the target is {_mm(nh)} wide at its narrowest horizontally and "
            f"{_mm(n)} in any direction, the gripper opens at most {_mm(gc.max_width)}"
        )
        return StageFailure("grasp", "no_grasp_fits", msg, d, grasps=0)
    if nh >= gc.max_width and n > gc.min_width:
        msg = (
            f"no side grasp fits: the target is {_mm(nh)} wide at its narrowest horizontally, "
            f"the gripper opens at most {_mm(gc.max_width)} (it is {_mm(n)} thin only along a "
            "steep direction, which a side grasp does not close along)"
        )
        return StageFailure("grasp", "no_grasp_fits", msg, d, grasps=0)
    if n <= gc.min_width:
        msg = (
            f"the target is {1000 * n:.1f} mm thin at its narrowest, less than the "
            f"{1000 * gc.min_width:.1f} mm the gripper holds"
        )
        return StageFailure("grasp", "too_thin", msg, d, grasps=0)
    r = rejected
    cone = f"{np.degrees(gc.friction_cone):.0f} deg"
    depth = f"{_mm(gc.finger_depth)} finger depth or {_mm(gc.support_clearance)} above the bottom"
    drops = [
        (r.get("too_wide", 0), f"span more than the {_mm(gc.max_width)} opening"),
        (r.get("too_thin", 0), f"span less than {1000 * gc.min_width:.0f} mm"),
        (r.get("not_antipodal", 0), f"have no opposite contact within the {cone} friction cone"),
        (r.get("along_approach", 0), "would close the jaws along the approach"),
    ]
    pairs = [
        (r.get("no_fit", 0), f"lose their contacts moved to the {depth}"),
        (r.get("jaw_under", 0), "put a jaw under the object"),
    ]
    said = ", ".join(f"{k} {t}" for k, t in drops if k)
    said2 = ", ".join(f"{k} {t}" for k, t in pairs if k)
    msg = (
        f"no antipodal side grasp: the target ({_mm(n)} at its narrowest, {_mm(nh)} "
        f"horizontally, {_mm(w['height_m'])} tall) fits the {_mm(gc.max_width)} opening, but of "
        f"{r.get('points', 0)} sampled contacts {said or 'none were dropped'}"
        + (f"; of the (contact, approach) pairs left, {said2}" if said2 else "")
    )
    return StageFailure("grasp", "no_antipodal_grasp", msg, d, grasps=0)


def _first_blocked(ck: CollisionChecker, a: np.ndarray, b: np.ndarray, resolution: float):
    """The first invalid state on the segment a -> b (b included, a not), or None; not counted
    in ``ck.n_checks`` (diagnostics, not planning)."""
    n0 = ck.n_checks
    try:
        n = max(1, int(np.ceil(np.abs(b - a).max() / resolution)))
        for i in range(1, n + 1):
            q = a + (b - a) * (i / n)
            if not ck.state_valid(q):
                return q
        return None
    finally:
        ck.n_checks = n0


def _blocked_edge(problem: RetrievalProblem, a: np.ndarray, b: np.ndarray) -> tuple[str, dict]:
    """What collides on the first invalid state of a -> b: (text, {"with": [...]})."""
    ck = problem.checker
    q = _first_blocked(ck, a, b, problem.config.motion.resolution)
    if q is None:
        return "no collision found on a re-check", {}
    if not problem.robot.within_limits(q):
        return "a joint limit", {"joint_limit": True}
    found = ck.collisions(q)
    return describe_collisions(found), {"with": found}


def _why_stopped(
    problem: RetrievalProblem, done: np.ndarray, T_goal: np.ndarray, step: float
) -> tuple[str, dict]:
    """Why a straight tool motion (``cartesian_path`` from ``done[0]`` to ``T_goal``) stopped
    after the valid waypoints ``done``: what the next state collides with, or that the IK has
    no continuous solution further."""
    full = cartesian_path(problem.robot, done[0], T_goal, step, partial=True)  # IK only
    if len(full) > len(done):
        text, d = _blocked_edge(problem, done[-1], full[len(done)])
        if d:
            return f"blocked: {text}", d
    why = (
        "no continuous IK solution further along the line (joint limits, a singularity or "
        "the end of the arm's reach)"
    )
    return why, {}


def _no_ik(problem: RetrievalProblem, g: Grasp, sol, attempts: int) -> StageFailure:
    """No IK solution for grasp ``g``: its distance from the shoulder against the arm's reach,
    and how close the best IK attempt came."""
    shoulder, reach = problem.robot.reach()
    p = g.pose[:3, 3]
    dist = float(np.linalg.norm(p - shoulder))
    d = {
        "grasp_position": np.round(p, 4).tolist(),
        "distance_from_shoulder_m": round(dist, 4),
        "reach_m": round(reach, 4),
        "ik_position_error_m": round(sol.pos_err, 5),
        "ik_rotation_error_rad": round(sol.rot_err, 5),
        "ik_attempts": attempts,
    }
    at = "(" + ", ".join(f"{x:.2f}" for x in p) + ")"
    if dist > reach:
        msg = (
            f"no IK solution: the grasp at {at} is {dist:.2f} m from the robot's shoulder, "
            f"beyond the arm's reach (at most {reach:.2f} m); the closest IK result ends "
            f"{sol.pos_err:.2f} m from it"
        )
    else:
        msg = (
            f"no IK solution for the grasp at {at} ({dist:.2f} m from the shoulder, within the "
            f"arm's {reach:.2f} m): the closest of {attempts} IK attempts ends "
            f"{1000 * sol.pos_err:.1f} mm and {np.degrees(sol.rot_err):.1f} deg off (joint "
            "limits or the grasp's orientation)"
        )
    return StageFailure("ik", "no_ik", msg, d)


def _motion_failure(stage: str, what: str, e: NoPlanError) -> StageFailure:
    """An OMPL motion's failure (``e.reason``, stage "motion") as the task's ``stage``."""
    r = e.reason if isinstance(e.reason, StageFailure) else None
    if r is None:
        return StageFailure(stage, "planner_timeout", f"{what}: {e}")
    return replace(r, stage=stage, message=f"{what}: {r.message}")


def _retreat_distance(problem: RetrievalProblem, a_h: np.ndarray) -> float:
    """Pull-out distance along -a_h so the target clears what is in front of it [m]."""
    cfg = problem.config
    best = cfg.min_retreat
    for s in problem.samples:
        tv = np.vstack([g.world_vertices() for g in s.object_geoms(problem.target)])
        lo, hi = tv.min(0) - 0.01, tv.max(0) + 0.01
        perp = np.abs(a_h) < 0.7  # axes across the pull direction
        far = (tv @ a_h).max()
        for g in s.other_geoms(problem.target):
            v = g.world_vertices()
            if len(v) == 0:
                continue
            glo, ghi = v.min(0), v.max(0)
            if np.all((glo[perp] <= hi[perp]) & (ghi[perp] >= lo[perp])) and (v @ a_h).min() < far:
                best = max(best, far - (v @ a_h).min() + cfg.retreat_margin)
    return best


def _pull_axis(approach: np.ndarray, snap_deg: float = 30.0) -> np.ndarray:
    """Horizontal unit axis the target is pulled back against (the horizontal part of the
    approach), snapped to the nearest world axis when within ``snap_deg`` (shelves are usually
    axis aligned, which keeps the clearance computation of ``_retreat_distance`` tight)."""
    a = np.array([approach[0], approach[1], 0.0])
    a /= max(np.linalg.norm(a), 1e-9)
    k = int(np.argmax(np.abs(a[:2])))
    if abs(a[k]) > np.cos(np.deg2rad(snap_deg)):
        a = np.zeros(3)
        a[k] = np.sign(approach[k])
    return a


def _valid_prefix(valid, path: np.ndarray, resolution: float) -> np.ndarray:
    """The longest prefix of a (M, n) polyline whose states and edges are valid (>= 1 state)."""
    for i in range(1, len(path)):
        if not motion_valid(valid, path[i - 1], path[i], resolution, check_ends=True):
            return path[:i]
    return path


def _place_goal(problem: RetrievalProblem) -> np.ndarray | None:
    """The place configuration, or the nearest wrist/elbow variation of it that is collision-free
    with the target in hand (a long object held at home can hit the arm or the shelf)."""
    ck, robot, q0 = problem.checker, problem.robot, problem.place
    cands = [q0]
    for j in (5, 3, 4, 6):
        for dq in (0.4, -0.4, 0.8, -0.8):
            q = q0.copy()
            q[j] += dq
            cands.append(np.clip(q, robot.lower, robot.upper))
    return next((q for q in cands if ck.state_valid(q)), None)


def _hand_collisions(problem: RetrievalProblem, g: Grasp) -> list[dict] | None:
    """What the hand collides with at grasp ``g`` (``CollisionChecker.collisions`` at an IK
    solution of it), or None when no IK solution is found (only the hand was checked)."""
    robot = problem.robot
    sol = solve_ik(robot, build_ik(robot, g.pose, [problem.start], problem.config.ik), first=True)
    return problem.checker.collisions(sol.q) if sol.success else None


def _try_grasp(
    problem: RetrievalProblem,
    g: Grasp,
    rng,
    deadline: float,
    diag: _Diagnostics | None = None,
    clock: StageClock | None = None,
) -> list[Phase] | StageFailure:
    """The phases of a retrieval with grasp ``g``, or why it failed (the time of each stage
    goes to ``clock``, via ``enter``: the caller calls ``clock.stop()`` afterwards)."""
    robot, ck, cfg = problem.robot, problem.checker, problem.config
    diag = diag if diag is not None else _Diagnostics()
    clock = clock if clock is not None else StageClock()
    clock.enter("hand_check")
    ck.detach()
    if ck.hand_collides_at(g.pose):  # the hand alone, at the grasp: no IK can help
        log.debug("grasp %.3f: the hand collides at the grasp pose", g.score)
        found = diag.run("grasp_pose", "grasp_in_collision", _hand_collisions, problem, g)
        text, d = _with(found)
        return StageFailure(
            "grasp_pose",
            "grasp_in_collision",
            f"the grasp configuration collides{text}",
            {"hand_only": True, **d},
        )
    clock.enter("ik")
    res = cfg.motion.resolution
    ck.detach()
    # seeds: the start, and the start turned toward the grasp (joint 1 = azimuth from the base)
    rel = np.linalg.inv(robot.base) @ np.r_[g.pose[:3, 3], 1.0]
    turned = problem.start.copy()
    turned[0] = np.clip(np.arctan2(rel[1], rel[0]), robot.lower[0], robot.upper[0])
    ik = build_ik(robot, g.pose, [problem.start, turned], cfg.ik, rng)
    sol = solve_ik(robot, ik, first=False, preferred=2)  # random seeds only if needed
    if not sol.success:
        log.debug("grasp %.3f: no IK", g.score)
        return _no_ik(problem, g, sol, len(ik.seeds))
    if not ck.state_valid(sol.q):
        log.debug("grasp %.3f: grasp state in collision", g.score)
        text, d = _with(diag.run("grasp_pose", "grasp_in_collision", ck.collisions, sol.q))
        return StageFailure(
            "grasp_pose",
            "grasp_in_collision",
            f"the grasp configuration collides{text}",
            {"q": np.round(sol.q, 4).tolist(), **d},
        )
    q_g = sol.q
    clock.enter("approach")
    step, a = cfg.cartesian_step, _pull_axis(g.pose[:3, 2])
    exit_d = _retreat_distance(problem, a)
    # approach: straight along the tool axis from outside the shelf if the arm can, else shorter
    along = max(abs(float(a @ g.pose[:3, 2])), 0.3)
    T_pre = g.pregrasp(max(cfg.grasp.pregrasp_distance, exit_d / along))
    back = cartesian_path(robot, q_g, T_pre, step, valid=ck.state_valid, partial=True)
    travel = float(np.linalg.norm(robot.tcp_pose(back[-1])[:3, 3] - g.pose[:3, 3]))
    if travel < cfg.min_approach - 1e-6:
        log.debug("grasp %.3f: straight approach only %.3f m long", g.score, travel)
        why, d = diag.run(
            "approach",
            "approach_blocked",
            _why_stopped,
            problem,
            back,
            T_pre,
            step,
            default=("", {}),
        )
        return StageFailure(
            "approach",
            "approach_blocked",
            f"the straight approach to the grasp is only {_mm(travel)} long (needs "
            f"{_mm(cfg.min_approach)})" + (f": {why}" if why else ""),
            {"approach_m": round(travel, 4), "min_approach_m": cfg.min_approach, **d},
        )
    approach = _valid_prefix(ck.state_valid, back, res)[::-1]
    if len(approach) < len(back):
        log.debug("grasp %.3f: approach in collision between waypoints", g.score)
        text, d = diag.run(
            "approach",
            "approach_blocked",
            _blocked_edge,
            problem,
            back[len(approach) - 1],
            back[len(approach)],
            default=("", {}),
        )
        return StageFailure(
            "approach",
            "approach_blocked",
            "the straight approach collides between its waypoints" + (f": {text}" if text else ""),
            d,
        )
    # attached: lift (as high as allowed, up to lift_height), then pull out as far as possible
    clock.enter("lift_retreat")
    ck.attach(q_g)
    ck.set_mode("lift")
    T_lift = g.pose.copy()
    T_lift[:3, 3] += [0, 0, cfg.lift_height]
    lift = _valid_prefix(
        ck.state_valid,
        cartesian_path(robot, q_g, T_lift, step / 2, valid=ck.state_valid, partial=True),
        res,
    )
    lifted = float(robot.tcp_pose(lift[-1])[2, 3] - g.pose[2, 3])
    if lifted < cfg.min_lift:
        log.debug("grasp %.3f: cannot lift the target %.3f m", g.score, cfg.min_lift)
        why, d = diag.run(
            "lift",
            "lift_collides",
            _why_stopped,
            problem,
            lift,
            T_lift,
            step / 2,
            default=("", {}),
        )
        return StageFailure(
            "lift",
            "lift_collides",
            f"the target can be lifted only {1000 * lifted:.1f} mm (needs "
            f"{1000 * cfg.min_lift:.0f} mm)" + (f": {why}" if why else ""),
            {"lift_m": round(lifted, 4), "min_lift_m": cfg.min_lift, **d},
        )
    ck.set_mode("attached")
    if not ck.state_valid(lift[-1]):
        log.debug("grasp %.3f: the lifted target still touches its support", g.score)
        text, d = _with(diag.run("lift", "still_touching", ck.collisions, lift[-1]))
        return StageFailure(
            "lift",
            "still_touching",
            f"after a lift of {1000 * lifted:.1f} mm the held target still collides{text}",
            {"lift_m": round(lifted, 4), **d},
        )
    T_ret = robot.tcp_pose(lift[-1])
    T_ret[:3, 3] -= exit_d * a
    retreat = _valid_prefix(
        ck.state_valid,
        cartesian_path(robot, lift[-1], T_ret, step, valid=ck.state_valid, partial=True),
        res,
    )
    # OMPL transfer (attached) and transit (free)
    budget = lambda: max(0.05, min(cfg.motion_time, deadline - time.perf_counter()))
    mc = lambda: MotionConfig(**{**cfg.motion.__dict__, "time_limit": budget()})
    clock.enter("place")
    place = _place_goal(problem)
    if place is None:
        log.debug("grasp %.3f: no place configuration is free with the target in hand", g.score)
        text, d = _with(diag.run("place", "place_in_collision", ck.collisions, problem.place))
        return StageFailure(
            "place",
            "place_in_collision",
            "the place configuration and its 16 wrist/elbow variations all collide with the "
            "target in hand" + (f" (at the place configuration: {text[2:]})" if text else ""),
            {"place": np.round(problem.place, 4).tolist(), **d},
        )
    clock.enter("transfer_ompl")
    try:
        transfer = solve_motion(
            build_motion_problem(retreat[-1], place, robot.lower, robot.upper, ck.state_valid, mc())
        )
    except NoPlanError as e:
        return _motion_failure("transfer", "transfer (pulled out -> place, target in hand)", e)
    clock.enter("smoothing")
    transfer = shortcut(transfer, ck.state_valid, res, cfg.smoothing_iterations, rng)
    ck.detach()
    clock.enter("transit_ompl")
    try:
        transit = solve_motion(
            build_motion_problem(
                problem.start, approach[0], robot.lower, robot.upper, ck.state_valid, mc()
            )
        )
    except NoPlanError as e:
        return _motion_failure("transit", "transit (start -> pre-grasp)", e)
    clock.enter("smoothing")
    transit = shortcut(transit, ck.state_valid, res, cfg.smoothing_iterations, rng)
    clock.stop()
    closed = max(robot.spec.gripper_closed, g.width / 2 - 0.005)
    op = robot.spec.gripper_open
    return [
        Phase("transit", "free", transit, op),
        Phase("approach", "free", approach, op),
        Phase("grasp", "lift", np.stack([q_g, q_g]), closed),
        Phase("lift", "lift", lift, closed),
        Phase("retreat", "attached", retreat, closed),
        Phase("transfer", "attached", transfer, closed),
    ]


def _timed(problem: RetrievalProblem, phases: list[Phase]):
    cfg, robot = problem.config, problem.robot
    ts, qs, gr, spans, t = (
        [np.zeros(1)],
        [phases[0].path[:1]],
        [np.array([phases[0].gripper])],
        [],
        0.0,
    )
    modes = []
    for p in phases:
        t_start = t
        if p.name == "grasp":
            T = np.array([t + cfg.grasp_dwell])
            Q = p.path[:1]
        else:
            groups = (
                [p.path]
                if p.name in ("approach", "lift", "retreat")
                else [p.path[i : i + 2] for i in range(len(p.path) - 1)]
            )
            T, Q = time_parameterize(groups, robot.velocity_limit, cfg.timing, t0=t)
            T, Q = T[1:], Q[1:]
        if len(T):
            t = float(T[-1])
        ts.append(T)
        qs.append(Q)
        gr.append(np.full(len(T), p.gripper))
        modes += [p.mode] * len(T)
        spans.append((p.name, t_start, t))
    return np.concatenate(ts), np.vstack(qs), np.concatenate(gr), ["free"] + modes, spans


def _dense_check(
    problem: RetrievalProblem, Q: np.ndarray, modes: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample collision (K,) and clearance (K,) along the timed path at dense resolution."""
    ck, cfg = problem.checker, problem.config
    hit = np.zeros(ck.K, dtype=bool)
    clear = np.full(ck.K, np.inf)
    for i in range(len(Q)):
        ck.set_mode(modes[i])  # the target is attached at the grasp: "free" just ignores it
        a = Q[i - 1] if i > 0 else Q[0]
        n = max(1, int(np.ceil(np.abs(Q[i] - a).max() / cfg.dense_resolution)))
        for k in range(1 if i > 0 else 0, n + 1):
            hit |= ck.sample_collisions(a + (Q[i] - a) * (k / n))
        if i % 5 == 0 or i == len(Q) - 1:
            clear = np.minimum(clear, ck.clearance(Q[i]))
    return hit, clear


def solve_retrieval(problem: RetrievalProblem) -> RetrievalPlan:
    """Plan the retrieval.

    Raises:
        UnreachableError: no grasp works; ``.reason`` (:class:`planners.reasons.Unreachable`)
            says why, per stage.
        NoPlanError: the same, when time ran out (the planner's or the overall time limit).
    """
    cfg, ck = problem.config, problem.checker
    t0, c0 = time.perf_counter(), time.process_time()
    diag = _Diagnostics()  # the time spent explaining failures is added to the deadline
    deadline = t0 + cfg.motion.time_limit
    rng = np.random.default_rng(cfg.seed + 1)
    ck.n_checks = 0
    ck.check_seconds = 0.0
    clock = StageClock(counter=lambda: ck.n_checks)
    tried, failures = 0, []
    ck.detach()
    if not ck.state_valid(problem.start):
        found = ck.collisions(problem.start)
        q = np.round(problem.start, 3).tolist()
        f = StageFailure(
            "start",
            "start_in_collision",
            f"the start configuration {q} is in collision: {describe_collisions(found)}",
            {"q": q, "with": found},
            grasps=0,
        )
        reason = Unreachable(
            problem.target,
            f,
            (f,),
            grasp_candidates=len(problem.grasps),
            time_limit_s=cfg.motion.time_limit,
        )
        raise UnreachableError(reason.message(), reason)
    for g in problem.grasps[: cfg.max_grasps]:
        deadline = t0 + cfg.motion.time_limit + diag.seconds
        if time.perf_counter() > deadline:
            break
        tried += 1
        try:
            phases = _try_grasp(problem, g, rng, deadline, diag, clock)
        finally:
            clock.stop()
        if isinstance(phases, StageFailure):
            failures.append(phases)
            continue
        t_plan, cpu_plan = time.perf_counter() - t0, time.process_time() - c0
        n_plan_checks = ck.n_checks
        with clock("timing"):
            times, Q, grip, modes, spans = _timed(problem, phases)
        with clock("dense_check"):
            ck.attach(phases[2].path[0])
            hit, clear = _dense_check(problem, Q, modes)
            ck.detach()
        if hit.sum() > ck.allowed:
            bad = np.flatnonzero(hit).tolist()
            failures.append(
                StageFailure(
                    "recheck",
                    "recheck_collides",
                    f"the timed path collides in sample(s) {bad} at the dense re-check "
                    f"({cfg.dense_resolution:g} rad steps; {ck.allowed} allowed to)",
                    {
                        "samples": bad,
                        "allowed_colliding_samples": ck.allowed,
                        "dense_resolution_rad": cfg.dense_resolution,
                    },
                )
            )
            continue
        stats = {
            "planning_time_s": t_plan,
            "planning_cpu_s": cpu_plan,
            "total_time_s": time.perf_counter() - t0,
            "validity_checks": n_plan_checks,
            "checks_per_s": n_plan_checks / max(t_plan, 1e-9),
            "checks_per_cpu_s": n_plan_checks / max(cpu_plan, 1e-9),
            "grasps_tried": tried,
            "grasp_candidates": len(problem.grasps),
            "K": ck.K,
            "allowed_colliding_samples": ck.allowed,
            "planner": cfg.motion.planner,
            "resolution_rad": cfg.motion.resolution,
            "dense_resolution_rad": cfg.dense_resolution,
            "duration_s": float(times[-1]),
            "stage_s": {
                **problem.build_clock.merged(clock).as_dict(),
                "collision_checks": round(ck.check_seconds, 4),
            },
            "stage_checks": clock.counts,
        }
        return RetrievalPlan(
            problem.robot.spec.arm_joints,
            problem.robot.spec.gripper_joints[0],
            times,
            Q,
            grip,
            tuple(phases),
            tuple(spans),
            g,
            problem.target,
            tuple(s.path for s in problem.samples),
            clear,
            hit,
            stats,
        )
    elapsed = time.perf_counter() - t0
    deadline = t0 + cfg.motion.time_limit + diag.seconds
    untried = min(cfg.max_grasps, len(problem.grasps)) - tried
    if (time.perf_counter() > deadline and untried > 0) or not failures:
        failures.append(
            StageFailure(
                "time",
                "time_limit",
                f"the time limit of {cfg.motion.time_limit:g} s ran out after {tried} of "
                f"{tried + untried} grasps ({untried} not tried); try a longer --time-limit",
                {"time_limit_s": cfg.motion.time_limit, "grasps_not_tried": untried},
                grasps=untried,
            )
        )
    reason = Unreachable.of(
        problem.target,
        failures,
        grasps_tried=tried,
        grasp_candidates=len(problem.grasps),
        time_limit_s=cfg.motion.time_limit,
        elapsed_s=elapsed,
    )
    raise (NoPlanError if reason.timed_out else UnreachableError)(reason.message(), reason)
