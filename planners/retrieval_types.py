"""The retrieval task's values: its settings, a built problem, planned phases and the plan.

``RetrievalConfig`` (frozen settings), ``RetrievalProblem`` (what ``build_retrieval`` returns, to
inspect before solving), ``Phase`` (one planned joint polyline) and ``RetrievalPlan`` (the timed
result, written to JSON by ``to_dict``). Lengths in metres, angles in radians, times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planners.collision import CheckerConfig, CollisionChecker
from planners.grasps import Grasp, GraspConfig
from planners.ik import IKConfig
from planners.ompl_plan import MotionConfig
from planners.robot import Robot
from planners.stage_clock import StageClock
from planners.timing import TimingConfig
from planners.world import SceneSample


@dataclass(frozen=True)
class RetrievalConfig:
    """Task settings (lengths in metres, angles in radians, times in seconds).

    Attributes:
        motion: OMPL settings (planner, time limit, validation resolution, seed).
        grasp, ik, checker, timing: the pieces' settings.
        lift_height: straight lift after the grasp [m] (less if the shelf above is closer).
        min_lift: smallest acceptable lift [m].
        release_distance: when the lifted target still touches what it touched at the grasp (a
            wall flush with its back or side, which lifting does not leave), the lift goes on
            along the pull-out direction by up to this much [m], those contacts still allowed,
            until the target is clear (``grasp_attempt.slide_clear``); 0 = no slide.
        min_approach: shortest acceptable straight approach [m] (it is as long as needed to start
            outside the shelf, or ``grasp.pregrasp_distance``, when the arm can).
        retreat_margin: extra pull beyond the geometry in front of the target [m].
        hidden_depth: unseen depth the pull-out allows for [m]: the target's back is taken as
            far as the free space behind its believed back reaches, at most this much further
            (``planners.pull_out.hidden_back``); 0 = the believed back.
        carry_hidden: depth of the hidden extent the held target is checked with in
            "attached" mode (pull-out, transfer, place) [m]: itself swept from its believed back
            by up to this much (at most ``hidden_depth``, and never past what stands behind it;
            ``planners.pull_out.hidden_extent``), so that the transfer stays clear for a target
            that much deeper than each sample says; 0 = none. On the hidden-family benchmark
            most ground-truth collisions of K = 8 plans were the carried target's true back,
            deeper than every sample (3 cm in hidden_034), meeting a board or wall after a
            pull-out cut short; with 4 cm they fell from 8 to 3 in 85 tasks, success the same
            (54). Carrying the full ``hidden_depth`` (10 cm) made transfers so long that 4 of
            41 tasks ran out of time (seed 0: 66 % -> 56 %).
        carry_short_pull: depth of the hidden extent carried instead of ``carry_hidden`` when
            the straight pull-out stops short of the distance that brings the target's back,
            with ``hidden_depth`` of unseen depth allowed, out of the shelf [m] (at most
            ``hidden_depth``; ``grasp_attempt.carry_depth``): the back may then still be inside
            the shelf, and the transfer must pull it out before it swings. Most straight
            pull-outs stop short (14-28 cm of the 24-32 cm asked for: the arm folds), and
            coda's samples put every hidden back 1-12 cm short of the truth, alike in all
            K = 8 (median spread 4 mm), so ``carry_hidden`` alone let the held target's true
            back swing into a neighbour or a side wall. On the hidden family (44 tasks per
            seed, seeds 0 / 1) one geometric sample went 57 % / 34 % -> 84 % / 70 % (ground
            truth collisions 14 / 20 -> 2 / 4), coda's 67 % / 29 % -> 100 % / 57 % (6-7
            tasks). 0 = ``carry_hidden`` always.
        hidden_inset: the hidden extent is shrunk by this much across the pull axis and kept
            this far from what stands behind [m], so that at the grasp it touches nothing.
        min_retreat: smallest pull-out distance [m].
        cartesian_step: waypoint spacing of straight tool motions [m].
        dense_resolution: joint step of the final per-sample re-check [rad].
        max_grasps: grasp candidates tried at most.
        motion_time: OMPL time per joint-space motion [s] (the whole task is capped by
            ``motion.time_limit``), so one hard grasp does not use up the budget of the others
            (1 s since 2026-12-22: of 167 motions RRTConnect found on 99 hidden-family K = 8
            tasks, 3 took more than 1 s, at most 1.8 s, while 37 that it did not find used up
            their 2 s).
        first_motion_time: OMPL time per motion on the first pass over the grasps [s]: every
            grasp is tried with it, best first, and only the grasps whose motion was not found
            in it are tried again, with ``motion_time``, after all of them (0 = one pass with
            ``motion_time``). A grasp whose transfer is hard or impossible then delays the
            next grasp by this much instead of by ``motion_time``.
        smoothing_iterations: shortcut attempts per OMPL segment (after the greedy pass; 15
            instead of 40 since 2026-12-21: a third of the smoothing checks, paths ~5 % slower).
        place: (n,) place configuration [rad]; None = the robot's home. If it is in collision with
            the target in hand, the nearest free variation of joints 4-7 (+-0.4, +-0.8 rad) is used.
        grasp_dwell: time the gripper is given to close [s].
        drop_ungraspable: with K > 1 samples, leave out the samples in which the target is wider
            than the gripper opens in every direction (no grasp can hold it there, so no plan
            can succeed if that sample is the truth) when some sample is graspable.
        outlier_samples: with at least ``outlier_min_k`` samples, when no plan fits all of
            them and the grasps failed on collisions found in some samples but not in all (not
            for lack of time), plan again without the sample those collisions named most often,
            up to this many samples in all (``retrieval.plan_retrieval``; the plan's stats list
            them as ``outlier_samples``): the plan is then robust in K - 1 of the K hypotheses
            instead of none; 0 = every sample always. On the hidden-family benchmark (94
            geometric and 14 coda K = 8 tasks, seeds 0 and 1) the retry ran for 5 tasks whose
            every grasp collided in some sample, and all 5 then succeeded in the ground truth
            and in MuJoCo (geometric K = 8 72 -> 75 of 94, coda 8 -> 10 of 14).
        outlier_min_k: fewest samples for ``outlier_samples`` to leave any out.
        seed: seed of every numpy random step (grasp sampling, IK seeds, shortcutting).
    """

    motion: MotionConfig = field(default_factory=MotionConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    ik: IKConfig = field(default_factory=IKConfig)
    checker: CheckerConfig = field(default_factory=CheckerConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    lift_height: float = 0.02
    min_lift: float = 0.004
    release_distance: float = 0.02
    min_approach: float = 0.05
    retreat_margin: float = 0.03
    hidden_depth: float = 0.10
    carry_hidden: float = 0.04
    carry_short_pull: float = 0.10
    hidden_inset: float = 0.005
    min_retreat: float = 0.10
    cartesian_step: float = 0.005
    dense_resolution: float = 0.005
    max_grasps: int = 40
    motion_time: float = 1.0
    first_motion_time: float = 0.25
    smoothing_iterations: int = 15
    place: tuple[float, ...] | None = None
    grasp_dwell: float = 0.5
    drop_ungraspable: bool = True
    outlier_samples: int = 1
    outlier_min_k: int = 4
    seed: int = 0


@dataclass(frozen=True)
class RetrievalProblem:
    """A built retrieval problem (inspect before solving). grasp_support: per grasp, the
    fraction of samples it is a grasp in (``planners.robust_grasps``); dropped_samples: the
    indices of the given samples left out because the target is wider than the gripper in
    them (``RetrievalConfig.drop_ungraspable``; ``samples`` holds the others)."""

    robot: Robot
    samples: tuple[SceneSample, ...]
    target: str
    checker: CollisionChecker
    grasps: tuple[Grasp, ...]
    start: np.ndarray
    place: np.ndarray
    config: RetrievalConfig
    build_clock: StageClock = field(default_factory=StageClock)
    grasp_support: tuple[float, ...] = ()
    dropped_samples: tuple[int, ...] = ()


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
