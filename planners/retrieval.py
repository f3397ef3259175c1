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

The pieces: :mod:`planners.retrieval_types` (settings, problem, plan), :mod:`planners.grasp_attempt`
(one grasp, stage by stage), :mod:`planners.diagnose` (why a stage failed),
:mod:`planners.timed_path` (timing and the dense re-check).
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace

import numpy as np

from planners.collision import CollisionChecker
from planners.diagnose import Diagnostics, no_grasp
from planners.errors import NoPlanError, PlanningError, UnreachableError
from planners.grasp_attempt import attach_target, carry_depth, pulled_out, try_grasp
from planners.pull_out import pull_axis
from planners.reasons import StageFailure, Unreachable, describe_collisions, sample_blame
from planners.retrieval_types import Phase, RetrievalConfig, RetrievalPlan, RetrievalProblem
from planners.robot import Robot
from planners.robust_grasps import graspable, sample_robust_grasps
from planners.stage_clock import StageClock
from planners.timed_path import dense_check, timed_phases
from planners.world import SceneSample, check_target

__all__ = [
    "Phase",
    "RetrievalConfig",
    "RetrievalPlan",
    "RetrievalProblem",
    "build_retrieval",
    "plan_retrieval",
    "solve_retrieval",
]

log = logging.getLogger(__name__)

#: the default settings (a frozen dataclass: one shared instance)
DEFAULT_CONFIG = RetrievalConfig()


def build_retrieval(
    robot: Robot,
    samples: list[SceneSample],
    target: str,
    config: RetrievalConfig = DEFAULT_CONFIG,
    start: np.ndarray | None = None,
) -> RetrievalProblem:
    """Check the target in every sample, build the robust checker and the grasp candidates
    (their wall times in ``build_clock``: ``checker``, ``grasps``).

    With K > 1 samples, the samples in which the target is wider than the gripper opens in every
    direction are left out (``config.drop_ungraspable``: ``problem.dropped_samples``), and the
    grasps are ranked by the fraction of samples they fit (``planners.robust_grasps``)."""
    clock = StageClock()
    check_target(samples, target)
    rng = np.random.default_rng(config.seed)
    # the target's parts per sample: grasps on their union first (the jaws open around its
    # largest plausible extent), ranked by how many samples they fit
    per_sample = [
        np.vstack([g.world_vertices() for g in s.object_geoms(target)] or [np.zeros((0, 3))])
        for s in samples
    ]
    for s, v in zip(samples, per_sample):
        if len(v) < 4:
            raise PlanningError(f"Target {target!r} has no collision geometry in {s.path}.")
    dropped: tuple[int, ...] = ()
    if config.drop_ungraspable and len(samples) > 1:
        ok = [graspable(v, robot.base[:3, 3], config.grasp) for v in per_sample]
        if any(ok) and not all(ok):  # plan for the samples under which the task can succeed
            dropped = tuple(k for k, o in enumerate(ok) if not o)
            log.info("target %s is wider than the gripper in sample(s) %s", target, dropped)
            samples = [s for s, o in zip(samples, ok) if o]
            per_sample = [v for v, o in zip(per_sample, ok) if o]
    with clock("checker"):
        checker = CollisionChecker(robot, samples, target, config.checker)
    pts = np.vstack(per_sample)
    rejected: dict = {}
    with clock("grasps"):
        grasps, support = sample_robust_grasps(
            per_sample, robot.base[:3, 3], config.grasp, rng, rejected
        )
    if not grasps:
        f = no_grasp(pts, config.grasp, rejected)
        reason = Unreachable(target, f, (f,), time_limit_s=config.motion.time_limit)
        raise UnreachableError(reason.message(), reason)
    q0 = np.asarray(start if start is not None else robot.home, np.float64)
    place = np.asarray(config.place if config.place is not None else robot.home, np.float64)
    return RetrievalProblem(
        robot,
        tuple(samples),
        target,
        checker,
        tuple(grasps),
        q0,
        place,
        config,
        clock,
        tuple(float(x) for x in support),
        dropped,
    )


def solve_retrieval(problem: RetrievalProblem) -> RetrievalPlan:
    """Plan the retrieval.

    Raises:
        UnreachableError: no grasp works; ``.reason`` (:class:`planners.reasons.Unreachable`)
            says why, per stage.
        NoPlanError: the same, when time ran out (the planner's or the overall time limit).
    """
    cfg, ck = problem.config, problem.checker
    t0, c0 = time.perf_counter(), time.process_time()
    diag = Diagnostics()  # the time spent explaining failures is added to the deadline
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
    candidates = list(problem.grasps[: cfg.max_grasps])
    # two passes: every grasp with first_motion_time per OMPL motion, then the grasps whose
    # motion was not found in it with motion_time (a hard or hopeless grasp first costs little)
    first = min(cfg.first_motion_time, cfg.motion_time) or cfg.motion_time
    queue = [(g, first, i) for i, g in enumerate(candidates)]
    failed_at: dict[int, int] = {}  # grasp index -> its entry in failures
    while queue:
        g, motion_time, gi = queue.pop(0)
        deadline = t0 + cfg.motion.time_limit + diag.seconds
        if time.perf_counter() > deadline:
            break
        tried += gi not in failed_at
        try:
            phases = try_grasp(problem, g, rng, deadline, diag, clock, motion_time)
        finally:
            clock.stop()
        if isinstance(phases, StageFailure):
            if gi in failed_at:  # its second pass: this failure replaces the first
                failures[failed_at[gi]] = phases
                continue
            failed_at[gi] = len(failures)
            failures.append(phases)
            if motion_time < cfg.motion_time and phases.code == "planner_timeout":
                queue.append((g, cfg.motion_time, gi))
            continue
        t_plan, cpu_plan = time.perf_counter() - t0, time.process_time() - c0
        n_plan_checks = ck.n_checks
        with clock("timing"):
            times, Q, grip, modes, spans = timed_phases(problem, phases)
        with clock("dense_check"):
            a = pull_axis(g.pose[:3, 2])
            depth = carry_depth(problem, g, pulled_out(problem.robot, phases[4].path, a))
            attach_target(problem, phases[2].path[0], g, depth)
            hit, clear = dense_check(problem, Q, modes)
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
            "grasp_index": gi,
            "grasp_support": (
                problem.grasp_support[gi] if len(problem.grasp_support) > gi else None
            ),
            "motion_time_s": motion_time,
            "carried_hidden_m": depth,
            "grasp_candidates": len(problem.grasps),
            "K": ck.K,
            "samples_dropped": list(problem.dropped_samples),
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
    untried = len(candidates) - tried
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
        sample_blame=sample_blame(failures, ck.K),
    )
    raise (NoPlanError if reason.timed_out else UnreachableError)(reason.message(), reason)


def plan_retrieval(
    robot: Robot,
    samples: list[SceneSample],
    target: str,
    config: RetrievalConfig = DEFAULT_CONFIG,
    start: np.ndarray | None = None,
) -> RetrievalPlan:
    """:func:`build_retrieval` and :func:`solve_retrieval`, and, with
    ``config.outlier_samples`` > 0 and at least ``config.outlier_min_k`` samples, when no plan
    fits all of them because grasps collided in some samples but not in all (not for lack of
    time): the same without the sample those collisions named most often
    (``Unreachable.sample_blame``), in the time left, up to ``outlier_samples`` samples in all.

    The plan's stats name the left-out samples (``outlier_samples``, indices into ``samples``;
    ``samples_dropped`` holds them with those dropped as ungraspable) and the first attempt's
    reason (``robust_failure``). When no plan is found without them either, the first attempt's
    error is raised, its message saying what the retry found.
    """
    t0 = time.perf_counter()
    idx = list(range(len(samples)))  # the given sample each of the current samples is
    left_out: list[int] = []
    first: PlanningError | None = None
    while True:
        kept = idx
        try:
            problem = build_retrieval(robot, [samples[i] for i in idx], target, config, start)
            kept = [i for j, i in enumerate(idx) if j not in problem.dropped_samples]
            plan = solve_retrieval(problem)
        except (UnreachableError, NoPlanError) as e:
            blame = np.asarray(getattr(e.reason, "sample_blame", ()), int)
            left = config.motion.time_limit - (time.perf_counter() - t0)
            if (
                len(left_out) >= config.outlier_samples
                or len(kept) < config.outlier_min_k
                or len(blame) != len(kept)
                or getattr(e.reason, "timed_out", True)
                or blame.max(initial=0) == 0
                or left < 1.0
            ):
                if first is None:
                    raise
                why = e.reason.summary() if hasattr(e.reason, "summary") else str(e)
                raise type(first)(
                    f"{first}\n  without sample(s) {left_out}: {why}", first.reason
                ) from e
            first = first or e
            # ties: the later sample (sample 0 is a posterior's point estimate)
            worst = kept[len(blame) - 1 - int(np.argmax(blame[::-1]))]
            log.info("%s: no plan fits all samples; leaving out sample %d", target, worst)
            left_out.append(worst)
            idx = [i for i in kept if i != worst]
            config = replace(config, motion=replace(config.motion, time_limit=left))
            continue
        if left_out:
            plan.stats["outlier_samples"] = left_out
            plan.stats["samples_dropped"] = sorted(set(range(len(samples))) - set(kept))
            plan.stats["robust_failure"] = first.reason.summary()
            plan.stats["total_time_s"] = time.perf_counter() - t0
        return plan
