"""Joint-space motion planning with OMPL (2.x nanobind bindings).

``build_motion_problem`` checks start and goal and fixes the space, bounds, planner and
resolution; ``solve_motion`` runs OMPL and returns the waypoints. The validity checker is any
callable ``valid(q: (n,) ndarray) -> bool`` (e.g. a ``CollisionChecker``, which also answers
the states of a motion at once: ``first_invalid``). Motions are checked at ``resolution`` [rad]
by a motion validator with the states and order of OMPL's discrete one (L2 joint steps, the end
state first, then the interior coarse-to-fine), handed over together; every returned edge is
re-checked here at the same resolution (L-inf joint step).

OMPL's RNG is seeded once per process (OMPL ignores later seeds): the first ``solve_motion``
call sets it from its config, so one process with the same inputs and seed gives the same plan.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from planners.errors import NoPlanError, PlanningError
from planners.reasons import StageFailure

log = logging.getLogger(__name__)

PLANNERS = {
    "rrtconnect": "RRTConnect",
    "rrt": "RRT",
    "rrtstar": "RRTstar",
    "informedrrtstar": "InformedRRTstar",
    "bitstar": "BITstar",
    "prm": "PRM",
    "prmstar": "PRMstar",
    "kpiece": "KPIECE1",
    "bkpiece": "BKPIECE1",
    "lbkpiece": "LBKPIECE1",
    "fmt": "FMT",
    "bfmt": "BFMT",
    "aorrtc": "AORRTC",
}
#: planners that use the whole time limit (asymptotically optimal / roadmap)
ANYTIME = {"rrtstar", "informedrrtstar", "bitstar", "prm", "prmstar", "fmt", "bfmt", "aorrtc"}

_SEEDED: list[int] = []


def planner_names() -> list[str]:
    return sorted(PLANNERS)


def normalize_planner(name: str) -> str:
    key = name.lower().replace("*", "star").replace("-", "").replace("_", "")
    if key not in PLANNERS:
        raise PlanningError(f"Unknown planner {name!r}. Available planners: {planner_names()}")
    return key


@dataclass(frozen=True)
class MotionConfig:
    """Planner settings.

    Attributes:
        planner: one of ``planner_names()`` ("rrtconnect", "rrtstar", "bitstar", "prm", ...).
        time_limit: planning time [s] (anytime planners use all of it, capped by ``anytime_time``).
        anytime_time: time given to anytime planners [s].
        resolution: motion-validation step [rad] (joint space).
        range: planner step size [rad]; 0 = OMPL default.
        seed: OMPL RNG seed (applied once per process).
    """

    planner: str = "rrtconnect"
    time_limit: float = 5.0
    anytime_time: float = 1.0
    resolution: float = 0.01
    range: float = 0.0
    seed: int = 1

    def __post_init__(self):
        object.__setattr__(self, "planner", normalize_planner(self.planner))
        if self.time_limit <= 0 or self.resolution <= 0:
            raise PlanningError(
                f"time_limit and resolution must be > 0 (got {self.time_limit}, {self.resolution})."
            )


@dataclass(frozen=True)
class MotionProblem:
    """A built joint-space problem: start/goal (n,), bounds (n,), validity callable."""

    start: np.ndarray
    goal: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    valid: Callable[[np.ndarray], bool]
    config: MotionConfig = field(default_factory=MotionConfig)


def first_invalid(valid, Q: np.ndarray) -> int:
    """Index of the first invalid state of ``Q`` (N, n), in its order; -1 when all are valid.
    ``valid`` is a callable ``q -> bool``; one that also has ``first_invalid(Q)`` (a
    ``CollisionChecker``) answers all N at once."""
    batch = getattr(valid, "first_invalid", None)
    if batch is not None:
        return batch(Q)
    return next((i for i, q in enumerate(Q) if not valid(q)), -1)


def segment_states(a: np.ndarray, b: np.ndarray, n: int, ends: tuple[int, ...] = ()) -> np.ndarray:
    """(M, n_dof) states ``a + (b - a) i / n`` of the segment a -> b split into ``n`` steps:
    the indices ``ends`` first, then the interior coarse-to-fine (bisection order)."""
    i = np.array(list(ends) + _bisection_order(n), dtype=np.float64)
    return a + (b - a) * (i / n)[:, None]


def motion_valid(
    valid: Callable[[np.ndarray], bool],
    a: np.ndarray,
    b: np.ndarray,
    resolution: float,
    check_ends: bool = False,
) -> bool:
    """True if every state on the segment a -> b, at L-inf steps <= ``resolution`` [rad], is valid.

    States are checked coarse-to-fine (bisection order) so collisions are found early.
    """
    n = max(1, int(np.ceil(np.abs(b - a).max() / resolution)))
    return first_invalid(valid, segment_states(a, b, n, (0, n) if check_ends else ())) < 0


def first_invalid_edge(
    valid,
    path: np.ndarray,
    resolution: float,
    check_ends: bool = False,
    check_start: bool = False,
) -> int:
    """Index i of the first edge path[i] -> path[i + 1] of a (M, n) polyline that
    ``motion_valid`` rejects (-1 when none does): the states of every edge, each edge's in
    ``motion_valid``'s order, handed to ``first_invalid`` at once (one query for the polyline
    instead of one per edge; the first invalid state lies on the first invalid edge).

    ``check_start`` (without ``check_ends``): path[0] is checked as edge 0's first state and
    the other waypoints not, for a polyline whose waypoints path[1:] are known valid (as
    ``cartesian_path`` with ``valid`` returns them): the answer of ``check_ends`` then, since
    a valid waypoint makes no edge invalid, with fewer states checked."""
    if len(path) < 2:
        return -1
    states, edge = [], []
    for i in range(len(path) - 1):
        a, b = path[i], path[i + 1]
        n = max(1, int(np.ceil(np.abs(b - a).max() / resolution)))
        ends = (0, n) if check_ends else (0,) if check_start and i == 0 else ()
        states.append(segment_states(a, b, n, ends))
        edge.append(np.full(len(states[-1]), i))
    S, edge = np.vstack(states), np.concatenate(edge)
    if len(S) == 0:
        return -1
    j = first_invalid(valid, S)
    return -1 if j < 0 else int(edge[j])


def _bisection_order(n: int) -> list[int]:
    """Interior indices 1..n-1 in coarse-to-fine order."""
    out, seen = [], set()
    step = n
    while step > 1:
        step = max(1, step // 2)
        for i in range(step, n, step):
            if i not in seen:
                seen.add(i)
                out.append(i)
    for i in range(1, n):
        if i not in seen:
            out.append(i)
    return out


def path_valid(valid, path: np.ndarray, resolution: float) -> bool:
    """All states of a (M, n) polyline valid at ``resolution`` (ends included)."""
    return first_invalid(valid, path) < 0 and first_invalid_edge(valid, path, resolution) < 0


def _motion_validator(ob, si, valid, resolution: float, n: int):
    """An OMPL motion validator checking the states of a motion at L2 steps <= ``resolution``
    [rad], the end state first and then the interior coarse-to-fine: the states and order of
    OMPL's discrete validator, handed to ``first_invalid`` at once (a ``CollisionChecker``
    answers them in a few array operations instead of one Python call per state)."""

    class Validator(ob.MotionValidator):
        def checkMotion(self, s1, s2):
            a = np.array([s1[i] for i in range(n)])
            b = np.array([s2[i] for i in range(n)])
            steps = max(1, int(np.ceil(np.linalg.norm(b - a) / resolution)))
            return first_invalid(valid, segment_states(a, b, steps, (steps,))) < 0

    return Validator(si)


def build_motion_problem(
    start, goal, lower, upper, valid, config: MotionConfig = MotionConfig()
) -> MotionProblem:
    """Check the inputs (shapes, bounds, start/goal validity) and return a ``MotionProblem``."""
    s, g = np.asarray(start, np.float64), np.asarray(goal, np.float64)
    lo, hi = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
    if not (s.shape == g.shape == lo.shape == hi.shape) or s.ndim != 1:
        raise PlanningError(
            f"start/goal/bounds shapes differ: {s.shape}, {g.shape}, {lo.shape}, {hi.shape}."
        )
    for name, q in (("start", s), ("goal", g)):
        if np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9):
            raise PlanningError(
                f"The {name} configuration {np.round(q, 3).tolist()} is outside the joint limits."
            )
        if not valid(q):
            raise NoPlanError(
                f"The {name} configuration {np.round(q, 3).tolist()} is in collision.",
                StageFailure(
                    "motion",
                    "motion_in_collision",
                    f"the motion's {name} configuration is in collision",
                    {"which": name, "q": np.round(q, 4).tolist()},
                ),
            )
    return MotionProblem(s, g, lo, hi, valid, config)


def _seed_once(seed: int) -> None:
    import ompl.util as ou

    if not _SEEDED:
        ou.RNG.setSeed(int(seed) if seed > 0 else 1)
        _SEEDED.append(seed)
    elif _SEEDED[0] != seed:
        log.info(
            "OMPL RNG was seeded with %s in this process; seed %s is ignored.", _SEEDED[0], seed
        )


def solve_motion(problem: MotionProblem) -> np.ndarray:
    """Plan; returns (M, n) waypoints from start to goal, each edge valid at the resolution.

    Raises:
        NoPlanError: no exact solution within the time limit.
    """
    import ompl.base as ob
    import ompl.geometric as og
    import ompl.util as ou

    cfg = problem.config
    s, g = problem.start, problem.goal
    if motion_valid(problem.valid, s, g, cfg.resolution):
        return np.stack([s, g])
    ou.setLogLevel(ou.LOG_ERROR)
    _seed_once(cfg.seed)
    n = len(s)
    space = ob.RealVectorStateSpace(n)
    b = ob.RealVectorBounds(n)
    for i in range(n):
        b.setLow(i, float(problem.lower[i]))
        b.setHigh(i, float(problem.upper[i]))
    space.setBounds(b)
    ss = og.SimpleSetup(space)
    valid = problem.valid
    ss.setStateValidityChecker(lambda st: bool(valid(np.array([st[i] for i in range(n)]))))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(cfg.resolution / space.getMaximumExtent())
    si.setMotionValidator(_motion_validator(ob, si, valid, cfg.resolution, n))
    st, gl = space.allocState(), space.allocState()
    for i in range(n):
        st[i], gl[i] = float(s[i]), float(g[i])
    ss.setStartAndGoalStates(st, gl)
    planner = getattr(og, PLANNERS[cfg.planner])(si)
    if cfg.range > 0 and hasattr(planner, "setRange"):
        planner.setRange(cfg.range)
    ss.setPlanner(planner)
    t = min(cfg.time_limit, cfg.anytime_time) if cfg.planner in ANYTIME else cfg.time_limit
    ss.solve(float(t))
    if not ss.haveExactSolutionPath():
        raise NoPlanError(
            f"{PLANNERS[cfg.planner]} found no collision-free motion in {t:.1f} s "
            f"(from {np.round(s, 2).tolist()} to {np.round(g, 2).tolist()}). Try a longer --time-limit "
            "or another --planner.",
            StageFailure(
                "motion",
                "planner_timeout",
                f"{PLANNERS[cfg.planner]} found no collision-free motion within its {t:.2f} s",
                {
                    "planner": cfg.planner,
                    "planner_time_s": round(float(t), 3),
                    "from": np.round(s, 4).tolist(),
                    "to": np.round(g, 4).tolist(),
                },
            ),
        )
    path = ss.getSolutionPath()
    W = np.array([[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())])
    W[0], W[-1] = s, g
    if not path_valid(valid, W, cfg.resolution):
        raise NoPlanError(
            "OMPL returned a path that fails the re-check at the stated resolution.",
            StageFailure(
                "motion",
                "recheck_collides",
                f"{PLANNERS[cfg.planner]}'s path fails the re-check at {cfg.resolution:g} rad steps",
                {"planner": cfg.planner, "resolution_rad": cfg.resolution},
            ),
        )
    return W
