"""Retrieval planning on reconstructed scenes: robot, FCL worlds, IK, grasps, OMPL, MuJoCo.

    from planners import load_robot, load_scene, build_retrieval, solve_retrieval
    robot = load_robot("panda")
    samples = [load_scene(f) for f in ("out/scene_00.xml", "out/scene_01.xml")]
    plan = solve_retrieval(build_retrieval(robot, samples, "object_03"))

CLI: ``real2sim plan SCENE_OR_DIR --target object_03 --out plan.json`` (or ``python -m planners``).
"""

from planners.collision import CheckerConfig, CollisionChecker
from planners.compose import compose_robot_scene
from planners.errors import NoPlanError, PlanningError, TargetError, UnreachableError
from planners.execute import ExecutionResult, execute_plan
from planners.grasps import Grasp, GraspConfig, sample_grasps
from planners.ik import IKConfig, IKProblem, IKResult, build_ik, solve_ik
from planners.ompl_plan import MotionConfig, MotionProblem, build_motion_problem, planner_names, solve_motion
from planners.retrieval import RetrievalConfig, RetrievalPlan, RetrievalProblem, build_retrieval, solve_retrieval
from planners.robot import Robot, RobotSpec, load_robot, panda_spec
from planners.world import SceneGeom, SceneSample, load_scene, resolve_scene_files

__all__ = [
    "CheckerConfig", "CollisionChecker", "compose_robot_scene", "NoPlanError", "PlanningError", "TargetError",
    "UnreachableError", "ExecutionResult", "execute_plan", "Grasp", "GraspConfig", "sample_grasps", "IKConfig",
    "IKProblem", "IKResult", "build_ik", "solve_ik", "MotionConfig", "MotionProblem", "build_motion_problem",
    "planner_names", "solve_motion", "RetrievalConfig", "RetrievalPlan", "RetrievalProblem", "build_retrieval",
    "solve_retrieval", "Robot", "RobotSpec", "load_robot", "panda_spec", "SceneGeom", "SceneSample", "load_scene",
    "resolve_scene_files",
]
