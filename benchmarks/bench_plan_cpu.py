"""Benchmark: CPU seconds per K = 8 retrieval plan (build + solve) on the reconstructions a
``bench_planning.py`` run left in its ``--work`` folder, to compare two versions of the planner
side by side on the same scenes (run it from each checkout, e.g. with ``PYTHONPATH``).

    python benchmarks/bench_plan_cpu.py --work /tmp/bench/work hidden_003:object_00 ...

Each task is ``SCENE:TARGET`` with the ground-truth target's name (mapped to the reconstructed
object through the scene's ``geometric/reconstruction.json``). Prints, per task, whether a plan
was found, the grasps tried and the CPU seconds, then the sum and the median / p90 of the
build + solve CPU (all tasks) and of the plans' own planning CPU (``planning_cpu_s``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from planners.errors import PlanningError
    from planners.ompl_plan import MotionConfig
    from planners.retrieval import RetrievalConfig, build_retrieval, solve_retrieval
    from planners.robot import load_robot
    from planners.world import load_scene

    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("tasks", nargs="+", help="SCENE:TARGET (ground-truth target name)")
    p.add_argument("--work", required=True, help="a bench_planning.py --work folder")
    p.add_argument("--backend", default="geometric")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    robot = load_robot("panda")
    total, times, planning = 0.0, [], []
    for task in args.tasks:
        scene, target = task.split(":")
        rec = json.loads(
            (Path(args.work) / scene / args.backend / "reconstruction.json").read_text()
        )
        samples = [load_scene(f) for f in rec["files"]]
        cfg = RetrievalConfig(
            motion=MotionConfig(time_limit=10.0, seed=args.seed + 1), seed=args.seed
        )
        t = time.process_time()
        try:
            plan = solve_retrieval(build_retrieval(robot, samples, rec["name_map"][target], cfg))
            found, grasps = "plan", plan.stats["grasps_tried"]
            planning.append(plan.stats["planning_cpu_s"])
        except PlanningError:
            found, grasps = "fail", "-"
        dt = time.process_time() - t
        total += dt
        times.append(dt)
        print(f"{task}: {found}, grasps tried {grasps}, {dt:.2f} CPU s")
    print(f"sum {total:.2f} CPU s over {len(args.tasks)} tasks")
    for what, v in (("build + solve", times), ("planning (planned tasks)", planning)):
        if v:
            print(f"{what}: median {np.median(v):.3f} s, p90 {np.percentile(v, 90):.3f} s")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
