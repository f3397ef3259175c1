"""One grasp candidate of a retrieval, tried stage by stage: the phases, or why it failed.

``try_grasp`` runs, for one grasp: the open hand alone at the grasp pose, IK, the straight
approach (from outside the shelf when the arm can), attach and lift, the straight pull-out
(``planners.pull_out``: how far, along what), the place configuration (``place_goal``), then OMPL
transfer (target in hand) and transit (target an obstacle), shortcut-smoothed. A failure comes
back as a :class:`planners.reasons.StageFailure` from :mod:`planners.diagnose`.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from planners.cartesian import cartesian_path
from planners.diagnose import (
    Diagnostics,
    blocked_edge,
    hand_collisions,
    mm,
    motion_failure,
    no_ik,
    why_stopped,
    with_collisions,
)
from planners.errors import NoPlanError
from planners.grasps import Grasp
from planners.ik import build_ik, solve_ik
from planners.ompl_plan import (
    MotionConfig,
    build_motion_problem,
    first_invalid_edge,
    solve_motion,
)
from planners.pull_out import hedged_depths, pull_axis, retreat_distance
from planners.reasons import StageFailure
from planners.retrieval_types import Phase, RetrievalProblem
from planners.smoothing import shortcut
from planners.stage_clock import StageClock

log = logging.getLogger("planners.retrieval")


def sample_retreat_distance(problem: RetrievalProblem, a_h: np.ndarray) -> float:
    """Pull-out distance along -a_h [m] so the target clears what is in front of it in every
    sample (``planners.pull_out.retreat_distance``, its unseen depth hedged up to one far
    plane, ``config.hidden_depth`` behind sample 0's back: ``pull_out.hedged_depths``)."""
    cfg = problem.config
    best = cfg.min_retreat
    tvs = [
        np.vstack([g.world_vertices() for g in s.object_geoms(problem.target)])
        for s in problem.samples
    ]
    for s, tv, h in zip(problem.samples, tvs, hedged_depths(tvs, a_h, cfg.hidden_depth)):
        others = [g.world_vertices() for g in s.other_geoms(problem.target)]
        best = max(best, retreat_distance(tv, others, a_h, cfg.retreat_margin, cfg.min_retreat, h))
    return best


def pulled_out(robot, path: np.ndarray, a: np.ndarray) -> float:
    """How far the tool moves against the pull axis ``a`` (3,) from path[0] to path[-1] [m]."""
    return float((robot.tcp_pose(path[0])[:3, 3] - robot.tcp_pose(path[-1])[:3, 3]) @ a)


def carry_depth(
    problem: RetrievalProblem, g: Grasp, pulled: float, exit_d: float | None = None
) -> float:
    """Depth of the hidden extent the held target carries after a straight pull-out of
    ``pulled`` [m] with grasp ``g``: ``config.carry_hidden``, or ``config.carry_short_pull``
    when the pull-out stopped short of ``exit_d``, the distance that brings the target's hedged
    back out (default ``sample_retreat_distance``, which the caller may have at hand): that back
    may then still be inside the shelf, and the transfer has to pull it out before it swings;
    at most ``config.hidden_depth``."""
    cfg = problem.config
    depth = cfg.carry_hidden
    if exit_d is None:
        exit_d = sample_retreat_distance(problem, pull_axis(g.pose[:3, 2]))
    short = pulled < exit_d - 1e-3
    if cfg.carry_short_pull > depth and short:
        depth = cfg.carry_short_pull
    return min(depth, cfg.hidden_depth)


def attach_target(
    problem: RetrievalProblem, q_g: np.ndarray, g: Grasp, depth: float | None = None
) -> None:
    """Attach the target at the grasp configuration ``q_g`` of grasp ``g``: with a hidden
    depth > 0 (``depth`` [m], default ``config.carry_hidden``; at most ``config.hidden_depth``),
    each sample's target with its hidden extent along the pull axis
    (``planners.pull_out.hidden_extent``, that deep at most)."""
    cfg = problem.config
    depth = min(cfg.carry_hidden if depth is None else depth, cfg.hidden_depth)
    hidden = None
    if depth > 0:
        hidden = (pull_axis(g.pose[:3, 2]), depth, cfg.hidden_inset)
    problem.checker.attach(q_g, hidden)


def valid_prefix(
    valid, path: np.ndarray, resolution: float, waypoints_valid: bool = False
) -> np.ndarray:
    """The longest prefix of a (M, n) polyline whose states and edges are valid (>= 1 state):
    every edge's states (ends included) checked in one query (``first_invalid_edge``). With
    ``waypoints_valid`` (path[1:] known valid for ``valid`` as it is now: the waypoints of
    ``cartesian_path(..., valid=valid)``) path[0] and the edges' interior states alone are
    checked: the same prefix, fewer checks."""
    i = first_invalid_edge(
        valid, path, resolution, check_ends=not waypoints_valid, check_start=waypoints_valid
    )
    return path if i < 0 else path[: i + 1]


def slide_clear(problem: RetrievalProblem, lift: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The lift (M, n) continued, still in "lift" mode (contacts with what the target touched
    at the grasp allowed), straight along the pull-out direction ``-a`` (3,) by up to
    ``config.release_distance``, to its first waypoint where the target is clear in "attached"
    mode (what lifting does not leave: a wall flush with the target's back or side, which the
    target slides off); the lift unchanged if none is (or ``release_distance`` is 0). Leaves
    the checker in "attached"."""
    robot, ck, cfg = problem.robot, problem.checker, problem.config
    if cfg.release_distance <= 0:
        return lift
    T = robot.tcp_pose(lift[-1])
    T[:3, 3] -= cfg.release_distance * a
    ck.set_mode("lift")
    step = cfg.cartesian_step / 2
    slide = valid_prefix(
        ck,
        cartesian_path(robot, lift[-1], T, step, valid=ck, partial=True),
        cfg.motion.resolution,
        waypoints_valid=True,
    )
    ck.set_mode("attached")
    clear = next((i for i in range(1, len(slide)) if ck.state_valid(slide[i])), None)
    return lift if clear is None else np.vstack([lift, slide[1 : clear + 1]])


def place_goal(problem: RetrievalProblem) -> np.ndarray | None:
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


def try_grasp(
    problem: RetrievalProblem,
    g: Grasp,
    rng,
    deadline: float,
    diag: Diagnostics | None = None,
    clock: StageClock | None = None,
    motion_time: float | None = None,
) -> list[Phase] | StageFailure:
    """The phases of a retrieval with grasp ``g``, or why it failed (the time of each stage
    goes to ``clock``, via ``enter``: the caller calls ``clock.stop()`` afterwards). Each OMPL
    motion gets ``motion_time`` [s] (None: ``config.motion_time``), less if ``deadline`` is
    nearer."""
    robot, ck, cfg = problem.robot, problem.checker, problem.config
    motion_time = cfg.motion_time if motion_time is None else motion_time
    diag = diag if diag is not None else Diagnostics()
    clock = clock if clock is not None else StageClock()
    clock.enter("hand_check")
    ck.detach()
    if ck.hand_collides_at(g.pose):  # the hand alone, at the grasp: no IK can help
        log.debug("grasp %.3f: the hand collides at the grasp pose", g.score)
        found = diag.run("grasp_pose", "grasp_in_collision", hand_collisions, problem, g)
        text, d = with_collisions(found)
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
        return no_ik(problem, g, sol, len(ik.seeds))
    if not ck.state_valid(sol.q):
        log.debug("grasp %.3f: grasp state in collision", g.score)
        text, d = with_collisions(
            diag.run("grasp_pose", "grasp_in_collision", ck.collisions, sol.q)
        )
        return StageFailure(
            "grasp_pose",
            "grasp_in_collision",
            f"the grasp configuration collides{text}",
            {"q": np.round(sol.q, 4).tolist(), **d},
        )
    q_g = sol.q
    clock.enter("approach")
    step, a = cfg.cartesian_step, pull_axis(g.pose[:3, 2])
    exit_d = sample_retreat_distance(problem, a)
    # approach: straight along the tool axis from outside the shelf if the arm can, else shorter
    along = max(abs(float(a @ g.pose[:3, 2])), 0.3)
    T_pre = g.pregrasp(max(cfg.grasp.pregrasp_distance, exit_d / along))
    back = cartesian_path(robot, q_g, T_pre, step, valid=ck, partial=True)
    travel = float(np.linalg.norm(robot.tcp_pose(back[-1])[:3, 3] - g.pose[:3, 3]))
    if travel < cfg.min_approach - 1e-6:
        log.debug("grasp %.3f: straight approach only %.3f m long", g.score, travel)
        return diag.explain(
            "approach",
            "approach_blocked",
            f"the straight approach to the grasp is only {mm(travel)} long (needs "
            f"{mm(cfg.min_approach)})",
            {"approach_m": round(travel, 4), "min_approach_m": cfg.min_approach},
            why_stopped,
            problem,
            back,
            T_pre,
            step,
        )
    approach = valid_prefix(ck, back, res, waypoints_valid=True)[::-1]
    if len(approach) < len(back):
        log.debug("grasp %.3f: approach in collision between waypoints", g.score)
        return diag.explain(
            "approach",
            "approach_blocked",
            "the straight approach collides between its waypoints",
            {},
            blocked_edge,
            problem,
            back[len(approach) - 1],
            back[len(approach)],
        )
    # attached: lift (as high as allowed, up to lift_height), then pull out as far as possible
    clock.enter("lift_retreat")
    attach_target(problem, q_g, g)
    ck.set_mode("lift")
    T_lift = g.pose.copy()
    T_lift[:3, 3] += [0, 0, cfg.lift_height]
    lift = valid_prefix(
        ck,
        cartesian_path(robot, q_g, T_lift, step / 2, valid=ck, partial=True),
        res,
        waypoints_valid=True,
    )
    lifted = float(robot.tcp_pose(lift[-1])[2, 3] - g.pose[2, 3])
    if lifted < cfg.min_lift:
        log.debug("grasp %.3f: cannot lift the target %.3f m", g.score, cfg.min_lift)
        return diag.explain(
            "lift",
            "lift_collides",
            f"the target can be lifted only {1000 * lifted:.1f} mm (needs "
            f"{1000 * cfg.min_lift:.0f} mm)",
            {"lift_m": round(lifted, 4), "min_lift_m": cfg.min_lift},
            why_stopped,
            problem,
            lift,
            T_lift,
            step / 2,
        )
    ck.set_mode("attached")
    if not ck.state_valid(lift[-1]):
        lift = slide_clear(problem, lift, a)
    if not ck.state_valid(lift[-1]):
        log.debug("grasp %.3f: the lifted target still touches its support", g.score)
        text, d = with_collisions(diag.run("lift", "still_touching", ck.collisions, lift[-1]))
        return StageFailure(
            "lift",
            "still_touching",
            f"after a lift of {1000 * lifted:.1f} mm the held target still collides{text}",
            {"lift_m": round(lifted, 4), **d},
        )
    T_ret = robot.tcp_pose(lift[-1])
    T_ret[:3, 3] -= exit_d * a
    retreat = valid_prefix(
        ck,
        cartesian_path(robot, lift[-1], T_ret, step, valid=ck, partial=True),
        res,
        waypoints_valid=True,
    )
    pulled = pulled_out(robot, retreat, a)
    depth = carry_depth(problem, g, pulled, exit_d)
    if depth > min(cfg.carry_hidden, cfg.hidden_depth):  # the pull-out stopped short
        attach_target(problem, q_g, g, depth)
        ck.set_mode("attached")
        bad = first_invalid_edge(ck, retreat, res, check_ends=True)
        if bad >= 0:
            text, d = with_collisions(
                diag.run("lift", "hidden_back_collides", ck.collisions, retreat[bad + 1])
            )
            return StageFailure(
                "lift",
                "hidden_back_collides",
                f"the straight pull-out stops after {mm(pulled)}, short of the {mm(exit_d)} "
                f"that bring a back up to {mm(depth)} deeper than seen out of the shelf, and "
                f"the target with that back collides{text}",
                {"pull_out_m": round(pulled, 4), "exit_m": round(exit_d, 4), **d},
            )
    # OMPL transfer (attached) and transit (free)
    budget = lambda: max(0.05, min(motion_time, deadline - time.perf_counter()))
    mc = lambda: MotionConfig(**{**cfg.motion.__dict__, "time_limit": budget()})
    clock.enter("place")
    place = place_goal(problem)
    if place is None:
        log.debug("grasp %.3f: no place configuration is free with the target in hand", g.score)
        text, d = with_collisions(
            diag.run("place", "place_in_collision", ck.collisions, problem.place)
        )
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
            build_motion_problem(retreat[-1], place, robot.lower, robot.upper, ck, mc())
        )
    except NoPlanError as e:
        return motion_failure("transfer", "transfer (pulled out -> place, target in hand)", e)
    clock.enter("smoothing")
    transfer = shortcut(transfer, ck, res, cfg.smoothing_iterations, rng)
    ck.detach()
    clock.enter("transit_ompl")
    try:
        transit = solve_motion(
            build_motion_problem(problem.start, approach[0], robot.lower, robot.upper, ck, mc())
        )
    except NoPlanError as e:
        return motion_failure("transit", "transit (start -> pre-grasp)", e)
    clock.enter("smoothing")
    transit = shortcut(transit, ck, res, cfg.smoothing_iterations, rng)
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
