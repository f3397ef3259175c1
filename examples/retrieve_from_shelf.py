"""Capture -> scene -> plan -> execute: retrieve an object from a shelf with a Panda in MuJoCo.

    MUJOCO_GL=egl python examples/retrieve_from_shelf.py --generate --seed 3  # a generated shelf task
    MUJOCO_GL=egl python examples/retrieve_from_shelf.py                      # the shipped shelf view
    MUJOCO_GL=egl python examples/retrieve_from_shelf.py --synth --seed 3     # a new real2sim synth view
    MUJOCO_GL=egl python examples/retrieve_from_shelf.py --demo               # inline demo shelf, no reconstruction
    MUJOCO_GL=egl python examples/retrieve_from_shelf.py --generate --family hidden --seed 1 --frames out/frames

1. capture: an RGB-D view of a shelf: ``planners.shelf_tasks`` (a real2sim.synth shelf layout with
   graspable boxes and cylinders, rendered; ``--generate``), ``real2sim synth`` (``--synth``) or
   ``examples/data/shelf_example``;
2. scene: ``real2sim.scene.make_scene`` (backend ``geometric`` by default) writes scene.xml and
   scene_panda.xml (the same scene with the robot);
3. plan: ``planners`` plans the retrieval of ``--target`` (default: the first object that can be
   planned, largest visible first) against the scene sample(s);
4. execute: a joint-space position controller plays the plan in MuJoCo; the report says whether the
   target came out and how far every other object moved, in the reconstructed scene and, where
   the capture has ground truth (``--generate``), in the true scene (the same plan, the target
   matched by position). With ``--frames DIR`` the replay in the reconstructed scene is also
   rendered: ``DIR/frame_NNN.png`` every 0.5 s and ``DIR/contact_sheet.png`` (``planners.frames``).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

log = logging.getLogger("retrieve_from_shelf")


def capture(args) -> Path:
    out = Path(args.out) / "capture"
    if args.generate:
        import numpy as np

        from planners.shelf_tasks import make_family_task, write_capture

        write_capture(make_family_task(args.family, np.random.default_rng(args.seed)), out)
        return out
    if not args.synth:
        return Path(args.view)
    subprocess.run(
        [
            sys.executable,
            "-m",
            "real2sim.cli",
            "synth",
            "--layout",
            "shelf",
            "--n",
            "1",
            "--seed",
            str(args.seed),
            "--views",
            "1",
            "--flat",
            "--no-progress",
            "--out",
            str(out),
        ],
        check=True,
    )
    return next(out.glob("scene_*"))


def scene(args, view: Path) -> tuple[Path, Path]:
    if args.demo:
        from planners.compose import compose_robot_scene
        from planners.shelf_demo import write_shelf_scene

        xml = write_shelf_scene(Path(args.out) / "scene.xml")
        return xml, compose_robot_scene(xml, Path(args.out) / "scene_panda.xml")
    from real2sim.cli import robot_files
    from real2sim.io import load_observation
    from real2sim.scene import make_scene

    res = make_scene(
        load_observation(str(view)),
        Path(args.out) / "scene.xml",
        backend=args.backend,
        seed=args.seed,
        samples=args.samples,
        extra_files=robot_files("scene", "panda"),
    )
    return res.xml, Path(args.out) / "scene_panda.xml"


def candidates(xml: Path) -> list[str]:
    manifest = xml.with_suffix(".json")
    if manifest.is_file():
        objs = json.loads(manifest.read_text()).get("objects", [])

        def size(o):
            return o.get("visible_pixels") or o.get("pixels") or 0

        return [o["name"] for o in sorted(objs, key=size, reverse=True)]
    from planners.world import load_scene

    return list(load_scene(xml).objects)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--view", default=str(Path(__file__).parent / "data" / "shelf_example"))
    p.add_argument(
        "--generate",
        action="store_true",
        help="generate a shelf task (planners.shelf_tasks), with GT",
    )
    p.add_argument(
        "--family",
        default="open",
        help="--generate: the task family (planners.shelf_tasks.FAMILIES: open, hidden)",
    )
    p.add_argument(
        "--synth", action="store_true", help="generate a new shelf view with real2sim synth"
    )
    p.add_argument(
        "--demo", action="store_true", help="use planners.shelf_demo instead of a reconstruction"
    )
    p.add_argument("--backend", default="coda", help="as real2sim scene's (default: coda)")
    p.add_argument("--samples", type=int, default=1, help="K scene samples to plan against")
    p.add_argument("--target", default=None)
    p.add_argument("--time-limit", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="/tmp/real2sim_retrieve")
    p.add_argument(
        "--frames",
        default=None,
        metavar="DIR",
        help="render the MuJoCo replay: DIR/frame_NNN.png every 0.5 s and DIR/contact_sheet.png",
    )
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from planners.cli import plan_from_files, write_json_atomic
    from planners.errors import PlanningError
    from planners.execute import execute_plan
    from planners.preview import render_plan

    Path(args.out).mkdir(parents=True, exist_ok=True)
    view = capture(args)
    xml, with_robot = scene(args, view)
    log.info("scene: %s (robot: %s)", xml, with_robot)
    targets = [args.target] if args.target else candidates(xml)
    plan = None
    for t in targets:
        try:
            plan, _files = plan_from_files(
                str(xml.parent) if args.samples > 1 else str(xml),
                t,
                time_limit=args.time_limit,
                seed=args.seed,
            )
            break
        except PlanningError as e:
            log.info("target %s: %s", t, e)
            if args.target:
                return 3
    if plan is None:
        log.error("no object of %s could be planned for", xml)
        return 3
    d = plan.to_dict()
    write_json_atomic(Path(args.out) / "plan.json", d)
    render_plan(d, str(xml), str(Path(args.out) / "plan.png"))
    log.info(
        "plan for %s: %.2f s planning, %.1f s of motion, min clearance %.1f mm",
        plan.target,
        plan.stats["planning_time_s"],
        plan.stats["duration_s"],
        1000 * plan.clearance.min(),
    )
    rec = frame_recorder(plan) if args.frames else None
    res = execute_plan(str(with_robot), d, frame_cb=rec)
    if rec is not None:
        paths = rec.write(args.frames)
        rec.close()
        log.info("frames: %d PNGs and %s", len(paths) - 1, paths[-1])
    log.info(
        "execution: target %s came out: %s (in hand: %s, moved %s m)",
        plan.target,
        res.extracted,
        res.target_in_hand,
        [round(float(x), 3) for x in res.target_displacement],
    )
    for name, m in sorted(res.others_moved.items()):
        log.info(
            "  %s moved %.1f mm (%.1f mm more than with the arm idle)",
            name,
            1000 * m,
            1000 * res.others_vs_idle[name],
        )
    report = {"reconstructed_scene": res.to_dict()}
    gt_xml = view / "gt.xml"
    if gt_xml.is_file():
        report["ground_truth_scene"] = execute_in_ground_truth(d, xml, gt_xml, Path(args.out))
    (Path(args.out) / "execution.json").write_text(json.dumps(report, indent=1))
    return 0 if res.extracted else 1


def frame_recorder(plan):
    """A ``planners.frames.FrameRecorder`` looking at the arm and the target (between the
    robot's base and the grasp, at the grasp's height)."""
    import numpy as np

    from planners.frames import FrameRecorder

    g = np.asarray(plan.grasp.pose)[:3, 3]
    base = np.array([-0.55, 0.0, 0.0])  # planners.robot.DEFAULT_PANDA_BASE
    look = 0.35 * base + 0.65 * g
    look[2] = g[2]
    return FrameRecorder(look, plan.phase_times)


def execute_in_ground_truth(plan: dict, scene_xml: Path, gt_xml: Path, out: Path) -> dict:
    """Play the plan in the true scene; the target is the GT object nearest the planned one."""
    import numpy as np

    from planners.compose import compose_robot_scene
    from planners.execute import execute_plan
    from planners.world import load_scene

    rec, gt = load_scene(scene_xml), load_scene(gt_xml)
    c = np.vstack([g.world_vertices() for g in rec.object_geoms(plan["target"])]).mean(0)
    gt_name = min(
        gt.objects,
        key=lambda n: np.linalg.norm(
            np.vstack([g.world_vertices() for g in gt.object_geoms(n)]).mean(0) - c
        ),
    )
    res = execute_plan(
        str(compose_robot_scene(gt_xml, out / "gt_panda.xml")), {**plan, "target": gt_name}
    )
    log.info(
        "in the true scene: target %s (= %s) came out: %s; other objects moved at most %.1f mm "
        "(%.1f mm by the robot)",
        gt_name,
        plan["target"],
        res.extracted,
        1000 * res.max_other_motion,
        1000 * res.max_other_vs_idle,
    )
    return res.to_dict()


if __name__ == "__main__":
    sys.exit(main())
