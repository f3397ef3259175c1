"""Why a target could not be retrieved: one structured reason per stage that failed.

Each stage of :mod:`planners.retrieval` that can fail gives a :class:`StageFailure`: the stage,
a code, one sentence with what was measured (widths, distances, times, what collided with what)
and the same numbers as JSON-ready ``details``. :func:`merge` folds the failures of every grasp
candidate into one per (stage, code), counting the grasps and joining what they collided with;
:class:`Unreachable` is the whole answer for a target (the main failure first), carried as
``.reason`` by :class:`~planners.errors.UnreachableError` and
:class:`~planners.errors.NoPlanError` and written to the plan JSON by ``real2sim plan``::

    {"status": "unreachable", "target": "object_03",
     "reason": {"code": "no_ik", "stage": "ik", "message": "...", "details": {...},
                "grasps_tried": 40, "grasp_candidates": 60, "time_limit_s": 10.0,
                "elapsed_s": 3.2, "stages": [{"stage": "ik", "code": "no_ik", "grasps": 40,
                                              "message": "...", "details": {...}}, ...]}}

Lengths in metres, angles in radians, times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

#: the stages in the order the task runs them (a later stage is closer to a plan)
STAGES = (
    "grasp",  # grasp candidates on the target's geometry
    "start",  # the start configuration
    "ik",  # inverse kinematics of a grasp
    "grasp_pose",  # the grasp configuration, hand open
    "approach",  # straight approach to the grasp
    "lift",  # straight lift with the target in hand
    "place",  # the place configuration with the target in hand
    "motion",  # one joint-space motion (planners.ompl_plan), renamed transfer/transit in a task
    "transfer",  # OMPL: pulled out -> place, target in hand
    "transit",  # OMPL: start -> pre-grasp
    "recheck",  # dense re-check of the timed path
    "time",  # the overall time limit
)

#: code -> what it means (the message says it with the numbers)
CODES = {
    "no_grasp_fits": "the target is wider than the gripper opens, in every direction",
    "too_thin": "the target is thinner than the smallest width the gripper holds",
    "no_antipodal_grasp": "the target fits the gripper but has no antipodal side grasp",
    "start_in_collision": "the start configuration is in collision",
    "no_ik": "no inverse-kinematics solution reaches the grasp",
    "grasp_in_collision": "the grasp configuration is in collision",
    "approach_blocked": "the straight approach to the grasp is blocked or not reachable",
    "lift_collides": "the target cannot be lifted off its support",
    "still_touching": "the lifted target still touches what it stood on",
    "hidden_back_collides": (
        "the straight pull-out stops short, and the target's unseen back, allowed for, collides"
    ),
    "place_in_collision": "no place configuration is free with the target in hand",
    "planner_timeout": "the motion planner found no path within its time",
    "motion_in_collision": "a motion's start or goal is in collision",
    "recheck_collides": "the timed path collides at the dense re-check",
    "time_limit": "the time limit ran out before every grasp was tried",
}
#: codes that mean "more time might help" (exit code 4, NoPlanError)
TIME_CODES = frozenset({"planner_timeout", "time_limit"})


@dataclass(frozen=True)
class StageFailure:
    """Why one stage failed.

    Attributes:
        stage: one of :data:`STAGES`.  code: one of :data:`CODES`.
        message: one sentence with the measured numbers (no trailing period).
        details: JSON-ready values (lengths [m], angles [rad], times [s], names); a "with" list
            names what collided ({"robot", "obstacle", "geom", "samples"}).
        grasps: grasp candidates that failed here (after :func:`merge`; 0 for a stage before
            the grasps).
    """

    stage: str
    code: str
    message: str
    details: dict = field(default_factory=dict)
    grasps: int = 1

    def __post_init__(self):
        if self.stage not in STAGES or self.code not in CODES:
            raise ValueError(f"unknown stage/code {self.stage!r}/{self.code!r}")

    def to_dict(self) -> dict:
        return {
            "stage": self.stage,
            "code": self.code,
            "grasps": self.grasps,
            "message": self.message,
            "details": self.details,
        }


def describe_collisions(found: list[dict], limit: int = 4) -> str:
    """``panda_hand with env_00 (geom env_00_c01), ...`` for :meth:`CollisionChecker.collisions`
    entries; samples are named when not all of them collide."""
    if not found:
        return "nothing found in collision at the state checked"
    parts = []
    for c in found[:limit]:
        s = f"{c['robot']} with {c['obstacle']}"
        if c.get("geom") and c["geom"] != c["obstacle"]:
            s += f" ({c['geom']})"
        if c.get("partial_samples"):
            s += f" in sample(s) {c['samples']}"
        parts.append(s)
    more = len(found) - limit
    return ", ".join(parts) + (f" and {more} more" if more > 0 else "")


def _join_with(a: list[dict], b: list[dict]) -> list[dict]:
    seen = {(c["robot"], c["obstacle"], c.get("geom")) for c in a}
    return a + [c for c in b if (c["robot"], c["obstacle"], c.get("geom")) not in seen]


def sample_blame(failures: list[StageFailure], k: int) -> tuple[int, ...]:
    """(k,) per sample, how many of ``failures`` (one per grasp) collided in that sample while
    not in all ``k``: the ``with`` lists of the diagnosed failures (entries with
    ``partial_samples``) and the dense re-check's ``samples``. A sample that blocks many grasps
    the others let through is an outlier hypothesis."""
    out = np.zeros(k, int)
    for f in failures:
        ks = set()
        for c in f.details.get("with", []):
            if c.get("partial_samples"):
                ks.update(c.get("samples", []))
        if f.code == "recheck_collides" and len(f.details.get("samples", [])) < k:
            ks.update(f.details["samples"])
        for i in ks:
            if 0 <= i < k:
                out[i] += 1
    return tuple(int(x) for x in out)


def merge(failures: list[StageFailure]) -> tuple[StageFailure, ...]:
    """One failure per (stage, code), in stage order: the first one's message and details, the
    number of grasps that failed there, and the union of what they collided with."""
    groups: dict[tuple[str, str], StageFailure] = {}
    for f in failures:
        key = (f.stage, f.code)
        g = groups.get(key)
        if g is None:
            groups[key] = f
            continue
        d = dict(g.details)
        if "with" in f.details:
            d["with"] = _join_with(d.get("with", []), f.details["with"])
        groups[key] = replace(g, grasps=g.grasps + f.grasps, details=d)
    return tuple(sorted(groups.values(), key=lambda f: STAGES.index(f.stage)))


@dataclass(frozen=True)
class Unreachable:
    """Why ``target`` has no plan: ``primary`` (the stage closest to a plan that failed, or the
    time limit when time ran out), every failed stage (``stages``, merged over the grasps), how
    many grasp candidates there were and were tried, the time limit and the time used [s], and
    per sample, how many failed grasps found a collision in it that not every sample had
    (``sample_blame``, (K,), from the diagnosed failures: :func:`sample_blame`)."""

    target: str
    primary: StageFailure
    stages: tuple[StageFailure, ...]
    grasps_tried: int = 0
    grasp_candidates: int = 0
    time_limit_s: float = 0.0
    elapsed_s: float = 0.0
    sample_blame: tuple[int, ...] = ()

    @classmethod
    def of(cls, target: str, failures: list[StageFailure], **kw) -> Unreachable:
        """From the failures of every grasp tried (at least one)."""
        stages = merge(failures)
        timed = [f for f in stages if f.code in TIME_CODES]
        primary = (timed or list(stages))[-1]
        return cls(target, primary, stages, **kw)

    @property
    def timed_out(self) -> bool:
        """More time might help (the planner or the overall time limit ran out)."""
        return self.primary.code in TIME_CODES

    def summary(self) -> str:
        """One sentence: the target, the main reason, how many grasps were tried."""
        p = self.primary
        tried = ""
        if self.grasps_tried and p.stage != "time":
            tried = (
                f" ({p.grasps} of the {self.grasps_tried} grasps tried failed here; "
                f"{self.grasp_candidates} candidates, {self.elapsed_s:.1f} s)"
            )
        elif self.grasps_tried:
            tried = f" ({self.elapsed_s:.1f} s)"
        return f"{self.target} cannot be retrieved: {p.message}{tried}."

    def message(self) -> str:
        """The summary, then one line per failed stage when there is more than one."""
        lines = [self.summary()]
        if len(self.stages) > 1:
            for f in self.stages:
                lines.append(f"  {f.stage} [{f.code}], {f.grasps} grasp(s): {f.message}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        p = self.primary
        return {
            "code": p.code,
            "stage": p.stage,
            "message": self.summary(),
            "details": p.details,
            "grasps_tried": self.grasps_tried,
            "grasp_candidates": self.grasp_candidates,
            "time_limit_s": self.time_limit_s,
            "elapsed_s": round(self.elapsed_s, 3),
            "stages": [f.to_dict() for f in self.stages],
            "sample_blame": list(self.sample_blame),
        }
