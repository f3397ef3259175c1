"""Why a retrieval stage failed, in words and numbers: the diagnostics of ``try_grasp``.

Each function measures what a failure message needs (the target's widths against the gripper's
opening, the grasp's distance against the arm's reach, what collides on the first blocked state
of a straight motion) and returns a :class:`planners.reasons.StageFailure` or its text and
details. ``Diagnostics`` runs the costly look-ups for the first few failures of each kind only,
and keeps the time they take so the planner can give it back to its deadline.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from planners.cartesian import cartesian_path
from planners.collision import CollisionChecker
from planners.errors import NoPlanError
from planners.grasps import Grasp, GraspConfig, target_widths
from planners.ik import build_ik, solve_ik
from planners.reasons import StageFailure, describe_collisions
from planners.retrieval_types import RetrievalProblem


class Diagnostics:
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

    def explain(
        self, stage: str, code: str, message: str, details: dict, fn, *args
    ) -> StageFailure:
        """The failure of (stage, code): ``message`` with ``fn(*args)``'s (text, details) added
        (": text" and its details after ``details``), looked up as :meth:`run` allows."""
        why, found = self.run(stage, code, fn, *args, default=("", {}))
        return StageFailure(
            stage, code, message + (f": {why}" if why else ""), {**details, **found}
        )


def with_collisions(found: list[dict] | None) -> tuple[str, dict]:
    """(": what collides", {"with": found}) or ("", {}) when not looked up."""
    if found is None:
        return "", {}
    return f": {describe_collisions(found)}", {"with": found}


def mm(x: float) -> str:
    return f"{1000 * x:.0f} mm"


def no_grasp(pts: np.ndarray, gc: GraspConfig, rejected: dict) -> StageFailure:
    """Why ``sample_grasps`` found nothing on the target's points: its widths against the
    gripper's opening, and what dropped the sampled contacts (``rejected``)."""
    w = target_widths(pts)
    d = {**w, "max_opening_m": gc.max_width, "min_width_m": gc.min_width, "rejected": rejected}
    n, nh = w["narrowest_m"], w["narrowest_horizontal_m"]
    if n >= gc.max_width:
        msg = (
            f"no grasp fits: the target is {mm(nh)} wide at its narrowest horizontally and "
            f"{mm(n)} in any direction, the gripper opens at most {mm(gc.max_width)}"
        )
        return StageFailure("grasp", "no_grasp_fits", msg, d, grasps=0)
    if nh >= gc.max_width and n > gc.min_width:
        msg = (
            f"no side grasp fits: the target is {mm(nh)} wide at its narrowest horizontally, "
            f"the gripper opens at most {mm(gc.max_width)} (it is {mm(n)} thin only along a "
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
    depth = f"{mm(gc.finger_depth)} finger depth or {mm(gc.support_clearance)} above the bottom"
    drops = [
        (r.get("too_wide", 0), f"span more than the {mm(gc.max_width)} opening"),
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
        f"no antipodal side grasp: the target ({mm(n)} at its narrowest, {mm(nh)} "
        f"horizontally, {mm(w['height_m'])} tall) fits the {mm(gc.max_width)} opening, but of "
        f"{r.get('points', 0)} sampled contacts {said or 'none were dropped'}"
        + (f"; of the (contact, approach) pairs left, {said2}" if said2 else "")
    )
    return StageFailure("grasp", "no_antipodal_grasp", msg, d, grasps=0)


def first_blocked(ck: CollisionChecker, a: np.ndarray, b: np.ndarray, resolution: float):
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


def blocked_edge(problem: RetrievalProblem, a: np.ndarray, b: np.ndarray) -> tuple[str, dict]:
    """What collides on the first invalid state of a -> b: (text, {"with": [...]})."""
    ck = problem.checker
    q = first_blocked(ck, a, b, problem.config.motion.resolution)
    if q is None:
        return "no collision found on a re-check", {}
    if not problem.robot.within_limits(q):
        return "a joint limit", {"joint_limit": True}
    found = ck.collisions(q)
    return describe_collisions(found), {"with": found}


def why_stopped(
    problem: RetrievalProblem, done: np.ndarray, T_goal: np.ndarray, step: float
) -> tuple[str, dict]:
    """Why a straight tool motion (``cartesian_path`` from ``done[0]`` to ``T_goal``) stopped
    after the valid waypoints ``done``: what the next state collides with, or that the IK has
    no continuous solution further."""
    full = cartesian_path(problem.robot, done[0], T_goal, step, partial=True)  # IK only
    if len(full) > len(done):
        text, d = blocked_edge(problem, done[-1], full[len(done)])
        if d:
            return f"blocked: {text}", d
    why = (
        "no continuous IK solution further along the line (joint limits, a singularity or "
        "the end of the arm's reach)"
    )
    return why, {}


def no_ik(problem: RetrievalProblem, g: Grasp, sol, attempts: int) -> StageFailure:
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


def motion_failure(stage: str, what: str, e: NoPlanError) -> StageFailure:
    """An OMPL motion's failure (``e.reason``, stage "motion") as the task's ``stage``."""
    r = e.reason if isinstance(e.reason, StageFailure) else None
    if r is None:
        return StageFailure(stage, "planner_timeout", f"{what}: {e}")
    return replace(r, stage=stage, message=f"{what}: {r.message}")


def hand_collisions(problem: RetrievalProblem, g: Grasp) -> list[dict] | None:
    """What the hand collides with at grasp ``g`` (``CollisionChecker.collisions`` at an IK
    solution of it), or None when no IK solution is found (only the hand was checked)."""
    robot = problem.robot
    sol = solve_ik(robot, build_ik(robot, g.pose, [problem.start], problem.config.ik), first=True)
    return problem.checker.collisions(sol.q) if sol.success else None
