"""``real2sim plan``: plan a shelf retrieval against one scene or K scene samples.

    real2sim plan OUT/ --target object_03 --out plan.json --preview plan.png
    real2sim plan OUT/ --pixel 412,260 --out plan.json      # the object under pixel (column, row)
    real2sim plan OUT/scene_00.xml --samples 'scene_*.xml' --planner bitstar --time-limit 10 --out plan.json

The target is named (``--target``) or picked by a pixel of the capture the scene was built from
(``--pixel U,V``: ``labels.png`` of the ``real2sim scene`` output, planners.pixel).

Exit codes: 0 plan written; 2 bad input (unknown target, a pixel on no object or outside the
image, missing files; nothing written); 3 unreachable target; 4 no plan within the time limit.
With 3 and 4 the plan JSON says why instead of a motion: ``{"status": "unreachable", "target",
"reason": {"code", "stage", "message", "details", "stages": [...], ...}}`` (planners.reasons); a
plan has ``"status": "planned"``. plan.json is written to a temporary file and renamed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

from planners.errors import NoPlanError, PlanningError, TargetError, UnreachableError

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the ``plan`` flags to a parser."""
    from planners.ompl_plan import planner_names

    p.add_argument("scene", help="scene MJCF (scene.xml / scene_00.xml) or a scene folder")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--target", help="object to retrieve, e.g. object_03")
    which.add_argument(
        "--pixel",
        type=_pixel_arg,
        metavar="U,V",
        help="retrieve the object under this pixel of the capture the scene was built from "
        "(u = column, v = row; the scene's labels.png)",
    )
    p.add_argument(
        "--samples",
        nargs="+",
        default=None,
        help="scene sample files or globs (relative to the scene folder), e.g. 'scene_*.xml'",
    )
    p.add_argument(
        "--planner", default="rrtconnect", help=f"OMPL planner: {', '.join(planner_names())}"
    )
    p.add_argument("--time-limit", type=float, default=10.0, help="total planning time [s]")
    p.add_argument(
        "--delta",
        type=float,
        default=0.0,
        help="chance constraint: allowed fraction of samples in collision (0 = all must be free)",
    )
    p.add_argument(
        "--outlier-samples",
        type=int,
        default=None,
        metavar="N",
        help="with 4 or more samples, when no plan fits all of them: plan again without the "
        "sample that blocked most grasps, up to N samples (default: "
        "RetrievalConfig.outlier_samples; 0 = every sample always)",
    )
    p.add_argument(
        "--robot", default="panda", help="robot name (registered in planners.robot.ROBOTS)"
    )
    p.add_argument(
        "--base",
        type=float,
        nargs=3,
        default=None,
        metavar=("X", "Y", "YAW"),
        help="robot base position [m] and yaw [rad] in the world (default: -0.55 0 0)",
    )
    p.add_argument("--resolution", type=float, default=0.01, help="motion validation step [rad]")
    p.add_argument("--seed", type=int, default=0, help="seed for grasps, IK, smoothing and OMPL")
    p.add_argument("--out", required=True, help="plan.json to write")
    p.add_argument(
        "--preview", default=None, help="PNG of the plan (start, grasp, pulled out, end)"
    )
    p.add_argument("-v", "--verbose", action="store_true")


def _pixel_arg(text: str) -> tuple[int, int]:
    from planners.pixel import parse_pixel

    try:
        return parse_pixel(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _base_pose(base):
    if base is None:
        return None
    x, y, yaw = base
    T = np.eye(4)
    T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    T[:3, 3] = [x, y, 0.0]
    return T


def write_json_atomic(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".json.tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def plan_from_files(
    scene: str,
    target: str,
    samples=None,
    planner="rrtconnect",
    time_limit=10.0,
    delta=0.0,
    robot="panda",
    base_pose=None,
    resolution=0.02,
    seed=0,
    outlier_samples=None,
):
    """Load the scene samples and plan (``planners.retrieval.plan_retrieval``); returns the
    ``RetrievalPlan`` (raises ``PlanningError``). ``outlier_samples`` None: the
    ``RetrievalConfig`` default."""
    from planners.collision import CheckerConfig
    from planners.ompl_plan import MotionConfig
    from planners.retrieval import RetrievalConfig, plan_retrieval
    from planners.robot import load_robot
    from planners.world import load_scene, resolve_scene_files

    files = resolve_scene_files(scene, samples)
    scenes = [load_scene(f) for f in files]
    rb = load_robot(robot, base_pose)
    cfg = RetrievalConfig(
        motion=MotionConfig(
            planner=planner, time_limit=time_limit, resolution=resolution, seed=seed + 1
        ),
        checker=CheckerConfig(delta=delta),
        seed=seed,
    )
    if outlier_samples is not None:
        cfg = dataclasses.replace(cfg, outlier_samples=outlier_samples)
    return plan_retrieval(rb, scenes, target, cfg), files


def _check_out(path: Path) -> None:
    """Refuse an --out that cannot be written, before any planning is done."""
    if path.is_dir():
        raise PlanningError(
            f"--out {path} is a directory; give a file name such as {path / 'plan.json'}."
        )
    for parent in [path.parent, *path.parent.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise PlanningError(
                    f"--out {path}: {parent} is a file, not a directory; choose another --out."
                )
            if not os.access(parent, os.W_OK):
                raise PlanningError(
                    f"--out {path}: {parent} is not writable; choose another --out."
                )
            break


def unreachable_dict(target: str, files, err: PlanningError, pixel=None) -> dict:
    """The plan JSON of a target without a plan: status, target, samples, the reason."""
    from planners.reasons import Unreachable

    reason = getattr(err, "reason", None)
    d = {
        "format_version": 1,
        "status": "unreachable",
        "target": target,
        "samples": [str(f) for f in files],
    }
    if pixel is not None:
        d["pixel"] = list(pixel)
    d["reason"] = (
        reason.to_dict()
        if isinstance(reason, Unreachable)
        else {"code": "unknown", "stage": None, "message": str(err), "details": {}, "stages": []}
    )
    return d


def run(args: argparse.Namespace) -> int:
    """Run ``real2sim plan``; returns the exit code."""
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(message)s")
    base = _base_pose(args.base)
    target, files = args.target, []
    try:
        _check_out(Path(args.out))
        if args.pixel is not None:
            from planners.pixel import object_at_pixel

            target, where = object_at_pixel(args.scene, *args.pixel)
            print(f"target {target}: the object under {where}")
        from planners.world import resolve_scene_files

        files = resolve_scene_files(args.scene, args.samples)
        plan, files = plan_from_files(
            args.scene,
            target,
            args.samples,
            args.planner,
            args.time_limit,
            args.delta,
            args.robot,
            base,
            args.resolution,
            args.seed,
            args.outlier_samples,
        )
        d = plan.to_dict()
        write_json_atomic(Path(args.out), d)
        s = plan.stats
        print(
            f"plan for {target}: {s['K']} sample(s), {s['planning_time_s']:.2f} s planning "
            f"({s['validity_checks']} checks), {s['duration_s']:.1f} s of motion, min clearance per sample "
            f"{np.round(plan.clearance * 1000, 1).tolist()} mm -> {args.out}"
        )
        if s.get("outlier_samples"):
            print(
                f"no plan fitted all {len(files)} samples; left out sample(s) "
                f"{s['outlier_samples']}, which blocked most grasps ({s['robust_failure']})"
            )
        if args.preview:
            from planners.preview import render_plan

            render_plan(d, str(files[0]), args.preview, args.robot, base)
            print(f"preview -> {args.preview}")
        return 0
    except TargetError as e:
        log.error("error: %s", e)
        return 2
    except (UnreachableError, NoPlanError) as e:
        write_json_atomic(Path(args.out), unreachable_dict(target, files, e, args.pixel))
        timed = isinstance(e, NoPlanError)
        log.error("%s: %s", "no plan" if timed else "unreachable", e)
        log.error('-> %s ("status": "unreachable", "reason" says why)', args.out)
        return 4 if timed else 3
    except PlanningError as e:
        log.error("error: %s", e)
        return 2
