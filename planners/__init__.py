"""Retrieval planning on reconstructed scenes: robot, FCL worlds, IK, grasps, OMPL, MuJoCo.

    from planners import load_robot, load_scene, build_retrieval, solve_retrieval
    robot = load_robot("panda")
    samples = [load_scene(f) for f in ("out/scene_00.xml", "out/scene_01.xml")]
    plan = solve_retrieval(build_retrieval(robot, samples, "object_03"))

CLI: ``real2sim plan SCENE_OR_DIR --target object_03 --out plan.json`` (or ``--pixel U,V``: the
object under a pixel of the capture). A target without a plan raises ``UnreachableError`` /
``NoPlanError`` whose ``.reason`` (``planners.reasons.Unreachable``) says why, per stage.
"""

import importlib.util as _util

# pinocchio (pin), fcl (python-fcl) and ompl come with the plan extra; say so at once instead of a
# bare ModuleNotFoundError at the first plan (looks for them without importing them)
_missing = [m for m in ("pinocchio", "fcl", "ompl") if _util.find_spec(m) is None]
if _missing:
    raise ImportError(
        f'planners needs the plan extra: pip install -e ".[plan]" '
        f"({', '.join(_missing)} not installed).",
        name=_missing[0],
    )

from planners.collision import CheckerConfig, CollisionChecker
from planners.compose import compose_robot_scene
from planners.errors import NoPlanError, PlanningError, TargetError, UnreachableError
from planners.execute import ExecutionResult, execute_plan
from planners.grasps import Grasp, GraspConfig, sample_grasps
from planners.ik import IKConfig, IKProblem, IKResult, build_ik, solve_ik
from planners.ompl_plan import (
    MotionConfig,
    MotionProblem,
    build_motion_problem,
    planner_names,
    solve_motion,
)
from planners.pixel import object_at_pixel
from planners.reasons import StageFailure, Unreachable
from planners.retrieval import (
    RetrievalConfig,
    RetrievalPlan,
    RetrievalProblem,
    build_retrieval,
    solve_retrieval,
)
from planners.robot import Robot, RobotSpec, load_robot, panda_spec
from planners.world import SceneGeom, SceneSample, load_scene, resolve_scene_files

__all__ = [
    "CheckerConfig",
    "CollisionChecker",
    "ExecutionResult",
    "Grasp",
    "GraspConfig",
    "IKConfig",
    "IKProblem",
    "IKResult",
    "MotionConfig",
    "MotionProblem",
    "NoPlanError",
    "PlanningError",
    "RetrievalConfig",
    "RetrievalPlan",
    "RetrievalProblem",
    "Robot",
    "RobotSpec",
    "SceneGeom",
    "SceneSample",
    "StageFailure",
    "TargetError",
    "Unreachable",
    "UnreachableError",
    "build_ik",
    "build_motion_problem",
    "build_retrieval",
    "compose_robot_scene",
    "execute_plan",
    "load_robot",
    "load_scene",
    "object_at_pixel",
    "panda_spec",
    "planner_names",
    "resolve_scene_files",
    "sample_grasps",
    "solve_ik",
    "solve_motion",
    "solve_retrieval",
]
