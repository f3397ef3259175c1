"""Benchmark: retrieval planning under hidden-geometry uncertainty, judged in the ground truth.

For each generated shelf scene (``real2sim synth --layout shelf``) and each graspable, mostly
visible target, plan a retrieval against four versions of the scene and judge the plan in the
ground-truth scene:

* ``gt``:      the ground-truth objects (convex hull of each GT mesh);
* ``visible``: the visible surface only (each object's observed points, 4 mm thick);
* ``one``:     one completion sample;
* ``k8``:      K = 8 completion samples (robust: valid in all 8);
* with ``--backend NAME`` (built-in tasks): ``NAME1`` and ``NAME8``, sample 0 and all 8 samples
  of ``real2sim scene --backend NAME --samples 8`` on the task's rendered capture: its own
  environment, segmentation and hidden-geometry posterior, so this is the whole pipeline (the
  target is the reconstructed object whose box centre is within 4 cm of the GT target's).

Completion samples: a stand-in posterior over the hidden depth of each object (the shipped CODA
checkpoint is too coarse to plan against: complete F@5 0.09 on the fixed set). Each object is its
observed points (clean depth, GT instance mask / segmentation render) completed horizontally away
from the camera (along the world axis nearest the viewing direction, +x into the shelf) by their
mirror image behind the silhouette's grazing points (the geometric backend's symmetry prior),
scaled so the object's whole depth behind its nearest observed point is ``t`` (a flat back plane
where the front is flat), with ``t`` drawn per object per
sample uniformly in [``--t-min``, ``--t-max``] (``--posterior uniform``) or as the true depth
times U(0.7, 1.3) (``--posterior calibrated``: a completion model with +-30 % depth error), never
into an observed surface (another object's visible points or an environment box in its
footprint), then the convex hull. (Before 2026-12-14 the observed points were shifted by ``t``,
which made every sample deeper than ``t`` by the observed depth span, so the "calibrated"
samples were 30-60 % too deep on average, not unbiased, and flat-backed.)
It knows nothing of the true depth. Objects the camera does not see (< 30 visible pixels) are
absent from every version but ``gt``. The environment (shelf boxes) is the GT one in all versions.

Only targets the planner can serve with the true geometry are tasks (the others are listed as
infeasible). A plan succeeds when (1) its timed path, re-checked at 5 mrad in the GT scene with the GT target
attached at the planned grasp, is collision-free, and (2) executed in MuJoCo (GT scene + Panda,
position control) it leaves the target in the hand, pulled out, and moves no other object more
than 1 cm. A planning failure counts as a failure.

    python benchmarks/bench_planning.py --synth /tmp/bench/shelf --out /tmp/bench/results.json
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(
    0, str(Path(__file__).resolve().parents[1])
)  # the repository root: planners, benchmarks

log = logging.getLogger("bench_planning")
CONDITIONS = ("gt", "visible", "one", "k8")


def visible_points(gt, k: int, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) world points of object k seen by the camera, and (N, 3) unit view rays."""
    from real2sim.camera import backproject_pixels, transform_points

    obs = gt.observation
    m = gt.objects[k].visible_mask & (gt.depth_clean > 0)
    v, u = np.nonzero(m)
    v, u = v[::stride], u[::stride]
    pc = backproject_pixels(u, v, gt.depth_clean[v, u].astype(np.float64), obs.K)
    pw = transform_points(obs.T_wc, pc)
    rays = pw - obs.T_wc[:3, 3]
    return pw, rays / np.linalg.norm(rays, axis=1, keepdims=True)


from planners.shelf_tasks import scene_xml


def _depth_axis(rays: np.ndarray) -> np.ndarray:
    """Direction of an object's hidden depth: the world axis nearest its mean horizontal viewing
    direction (into the shelf, +x, for a camera behind the robot)."""
    d = rays.mean(0)
    k = int(np.argmax(np.abs(d[:2])))
    out = np.zeros(3)
    out[k] = np.sign(d[k])
    return out


def _free_depth(name: str, seen: dict, env: list[dict], gap: float = 0.003) -> float:
    """How deep object ``name`` can extend behind its observed points before it would overlap an
    observed surface (another object's, or an environment box's) in its footprint [m]."""
    p, r = seen[name]
    d = _depth_axis(r)
    perp = np.abs(d) < 0.5
    lo, hi = p.min(0) - 0.005, p.max(0) + 0.005
    front = float((p @ d).max())
    limit = 0.5
    for other, (q, _) in seen.items():
        if other == name:
            continue
        inside = np.all((q[:, perp] >= lo[perp]) & (q[:, perp] <= hi[perp]), axis=1) & (
            q @ d > front
        )
        if inside.any():
            limit = min(limit, float((q[inside] @ d).min()) - front)
    for e in env:
        c, h = np.asarray(e["center"]), np.asarray(e["half_extents"])
        if np.all((c - h)[perp] <= hi[perp]) and np.all((c + h)[perp] >= lo[perp]):
            near = float(np.min([(c + sgn * h) @ d for sgn in (-1, 1)]))
            if near > front - 1e-3:
                limit = min(limit, near - front)
    return max(0.004, limit - gap)


def write_versions(
    out: Path,
    env: list[dict],
    gt_objs: list,
    seen: dict,
    rng: np.random.Generator,
    t_range=(0.01, 0.12),
    K: int = 8,
    posterior: str = "uniform",
    rel_err: float = 0.3,
) -> dict:
    """Write gt.xml, visible.xml and sample_00..K-1.xml; returns the file lists per condition.

    gt_objs: (name, (N, 3) world vertices, density, rgba); seen: {name: (points, rays)}.
    posterior: "uniform" (hidden depth ~ U(t_range), knows nothing of the truth) or "calibrated"
        (true hidden depth times U(1 - rel_err, 1 + rel_err): a completion model with that error).
    """
    import trimesh

    out.mkdir(parents=True, exist_ok=True)
    (out / "gt.xml").write_text(scene_xml(env, gt_objs))
    dens = {o[0]: o[2] for o in gt_objs}
    rgba = {o[0]: o[3] for o in gt_objs}

    room = {n: _free_depth(n, seen, env) for n in seen}

    def hulls(points_of):
        objs = []
        for name in seen:
            try:
                v = trimesh.convex.convex_hull(points_of(name)).vertices
            except Exception:  # noqa: BLE001, S112 - a degenerate (flat) hull: no body
                continue
            objs.append((name, np.asarray(v), dens[name], rgba[name]))
        return objs

    def shell(name, t=0.004):  # the visible surface, ``t`` thick
        p, r = seen[name]
        return np.vstack([p, p + min(t, room[name]) * _depth_axis(r)])

    def completed(name, t):
        """The observed points and their mirror image behind the object, scaled in depth so the
        object's whole depth along the extrusion axis is ``t`` (measured from its nearest
        observed point), never into the observed surface behind it.

        The mirror plane is the depth of the silhouette's grazing points (the observed points at
        the smallest and largest lateral offset), as in the geometric backend's completion: a
        cylinder seen from the front is restored as a cylinder when ``t`` is its true depth. A
        flat front (no depth seen) is extruded to a flat back plane instead."""
        p, r = seen[name]
        d = _depth_axis(r)
        depth = p @ d
        lat_axis = np.cross([0.0, 0.0, 1.0], d)
        lat = p @ lat_axis
        k = max(3, len(p) // 50)
        order = np.argsort(lat)
        graze = 0.5 * (np.percentile(depth[order[:k]], 90) + np.percentile(depth[order[-k:]], 90))
        near = depth.min()
        back = float(np.clip(near + t, depth.max() + 0.004, depth.max() + room[name]))
        if graze - near > 0.005:  # mirror the front behind the grazing plane, scaled to fit
            alpha = (back - graze) / (graze - near)
            mirrored = graze + alpha * np.maximum(graze - depth, 0.0)
            target_depth = np.maximum(depth, mirrored)
        else:
            target_depth = np.full(len(p), back)
        return np.vstack([p, p + (target_depth - depth)[:, None] * d])

    (out / "visible.xml").write_text(scene_xml(env, hulls(shell)))
    gt_v = {o[0]: o[1] for o in gt_objs}

    def true_depth(name):  # GT extent behind the nearest observed point, along the extrusion
        p, r = seen[name]
        d = _depth_axis(r)
        return float((gt_v[name] @ d).max() - (p @ d).min())

    samples = []
    for s in range(K):
        if posterior == "calibrated":
            draws = {
                n: max(0.004, true_depth(n) * rng.uniform(1 - rel_err, 1 + rel_err)) for n in seen
            }
        else:
            draws = {n: rng.uniform(*t_range) for n in seen}
        f = out / f"sample_{s:02d}.xml"
        f.write_text(scene_xml(env, hulls(lambda n, d=draws: completed(n, d[n]))))
        samples.append(str(f))
    return {
        "gt": [str(out / "gt.xml")],
        "visible": [str(out / "visible.xml")],
        "one": samples[:1],
        "k8": samples,
    }


def make_versions(
    view: Path,
    out: Path,
    rng: np.random.Generator,
    t_range=(0.01, 0.12),
    K: int = 8,
    posterior: str = "uniform",
    rel_err: float = 0.3,
) -> dict:
    """Versions of a ``real2sim synth`` view (GT meshes, clean depth, GT instance masks)."""
    from planners.grasps import sample_grasps
    from real2sim.synth.ground_truth import load_ground_truth

    gt = load_ground_truth(view)
    sj = json.loads((view / "gt" / "scene.json").read_text())
    dens = {o["name"]: float(o.get("density", 500.0)) for o in sj["objects"]}
    rgba = {o["name"]: o.get("rgba", [0.5, 0.5, 0.5, 1]) for o in sj["objects"]}
    gt_objs = [
        (o.name, np.asarray(o.mesh.convex_hull.vertices), dens[o.name], rgba[o.name])
        for o in gt.objects
    ]
    seen = {}
    for k, o in enumerate(gt.objects):
        p, r = visible_points(gt, k)
        if len(p) >= 30:
            seen[o.name] = (p, r)
    ver = write_versions(out, sj["environment"], gt_objs, seen, rng, t_range, K, posterior, rel_err)
    targets = [
        o.name
        for o in gt.objects  # mostly visible, and some side grasp fits the jaws
        if o.name in seen
        and o.visible_fraction > 0.5
        and sample_grasps(
            np.asarray(o.mesh.convex_hull.vertices),
            gt.panda_base_pose[:3, 3],
            rng=np.random.default_rng(0),
        )
    ]
    return {**ver, "targets": targets, "view": str(view)}


def make_generated(
    index: int,
    out: Path,
    rng: np.random.Generator,
    t_range=(0.01, 0.12),
    K: int = 8,
    posterior: str = "uniform",
    rel_err: float = 0.3,
    backend: str | None = None,
) -> dict:
    """Versions of a built-in task (``shelf_tasks.make_task``: synth shelf layout, graspable objects).

    backend: also reconstruct the task's rendered capture with this backend (``make_scene``, K
        samples) for the conditions ``<backend>1`` (sample 0) and ``<backend>K`` (all K)."""
    from planners.shelf_tasks import make_task

    task = make_task(rng)
    gt_objs = [(o["name"], o["vertices"], o["density"], o["rgba"]) for o in task["objects"]]
    ver = write_versions(
        out, task["env"], gt_objs, task["observed"], rng, t_range, K, posterior, rel_err
    )
    if backend:
        ver.update(reconstructed_versions(task, out / backend, backend, K))
    return {
        **ver,
        "targets": [n for n in task["front"] if n in task["observed"]],
        "view": f"generated_{index:03d}",
    }


def reconstructed_versions(
    task: dict, out: Path, backend: str, K: int, match_m: float = 0.04
) -> dict:
    """Reconstruct the task's capture with ``backend`` (K samples, its own environment and
    segmentation): file lists for ``<backend>1`` / ``<backend>K`` and ``name_map`` (GT name ->
    reconstructed name: the object whose box centre is nearest the GT object's, within
    ``match_m`` [m]; GT objects with none are missing from the reconstruction)."""
    from planners.shelf_tasks import write_capture
    from real2sim.io import load_observation
    from real2sim.scene import make_scene

    write_capture(task, out / "capture")
    res = make_scene(
        load_observation(out / "capture"), out / "scene.xml", backend=backend, samples=K
    )
    files = [str(p) for p in res.samples]
    rec = {
        o["name"]: (np.asarray(o["bbox"]["min"]) + o["bbox"]["max"]) / 2
        for o in res.manifest["objects"]
    }
    name_map = {}
    for o in task["objects"]:
        c = (o["vertices"].min(axis=0) + o["vertices"].max(axis=0)) / 2
        best = min(rec, key=lambda n: np.linalg.norm(rec[n] - c), default=None)
        if (
            best is not None
            and np.linalg.norm(rec[best] - c) < match_m
            and best not in name_map.values()
        ):
            name_map[o["name"]] = best
    return {f"{backend}1": files[:1], f"{backend}{K}": files, "name_map": name_map}


def judge(plan, gt_xml: str, robot, composed_xml: str, gt_target: str | None = None) -> dict:
    """Dense re-check in the GT scene + MuJoCo execution; returns the verdict fields.

    gt_target: the target's name in the GT scene (default: the plan's target name)."""
    from planners.collision import CheckerConfig, CollisionChecker
    from planners.execute import execute_plan
    from planners.world import load_scene

    gt = load_scene(gt_xml)
    gt_target = gt_target or plan.target
    ck = CollisionChecker(
        robot, [gt], gt_target, CheckerConfig(attached_padding=0.0)
    )  # the true shape
    ck.attach(plan.phases[2].path[0])
    spans = plan.phase_times
    mode_of = {"transit": "free", "approach": "free", "grasp": "lift", "lift": "lift"}
    collide_phase = None
    for i in range(1, len(plan.times)):
        t = plan.times[i]
        name = next((n for n, a, b in spans if a < t <= b + 1e-9), spans[-1][0])
        ck.set_mode(mode_of.get(name, "attached"))
        a, b = plan.positions[i - 1], plan.positions[i]
        n = max(1, int(np.ceil(np.abs(b - a).max() / 0.005)))
        if any(ck.sample_collisions(a + (b - a) * k / n)[0] for k in range(1, n + 1)):
            collide_phase = name
            break
    ex = execute_plan(composed_xml, {**plan.to_dict(), "target": gt_target})
    ok = collide_phase is None and ex.extracted and ex.max_other_vs_idle < 0.01
    return {
        "gt_collision_phase": collide_phase,
        "extracted": ex.extracted,
        "in_hand": ex.target_in_hand,
        "max_other_motion": ex.max_other_motion,
        "success": bool(ok),
    }


def run(args) -> dict:
    from planners.compose import compose_robot_scene
    from planners.errors import PlanningError
    from planners.ompl_plan import MotionConfig
    from planners.retrieval import RetrievalConfig, build_retrieval, solve_retrieval
    from planners.robot import load_robot
    from planners.world import load_scene
    from real2sim.synth.ground_truth import view_dirs

    robot = load_robot("panda")
    cfg = RetrievalConfig(
        motion=MotionConfig(time_limit=args.time_limit, seed=args.seed + 1), seed=args.seed
    )
    rows, infeasible = [], []
    work = Path(args.work)
    if args.backend and args.synth:
        raise SystemExit("--backend needs the built-in tasks (no --synth)")
    conditions = CONDITIONS + ((f"{args.backend}1", f"{args.backend}8") if args.backend else ())
    if args.synth:
        jobs = [
            (
                v.name,
                lambda i=i, v=v: make_versions(
                    v,
                    work / v.name,
                    np.random.default_rng([args.seed, i]),
                    (args.t_min, args.t_max),
                    posterior=args.posterior,
                    rel_err=args.rel_err,
                ),
            )
            for i, v in enumerate(view_dirs(args.synth))
            if args.first_scene <= i < args.first_scene + args.n_scenes
        ]
    else:
        jobs = [
            (
                f"generated_{i:03d}",
                lambda i=i: make_generated(
                    i,
                    work / f"generated_{i:03d}",
                    np.random.default_rng([args.seed, i]),
                    (args.t_min, args.t_max),
                    posterior=args.posterior,
                    rel_err=args.rel_err,
                    backend=args.backend,
                ),
            )
            for i in range(args.first_scene, args.first_scene + args.n_scenes)
        ]
    for name, make in jobs:
        ver = make()
        view = Path(name)
        composed = compose_robot_scene(ver["gt"][0], work / view.name / "gt_panda.xml")
        n_feasible = 0
        for target in ver["targets"]:
            if n_feasible >= args.targets_per_scene:
                break
            for cond in conditions:
                samples = [load_scene(f) for f in ver[cond]]
                row = {"scene": view.name, "target": target, "condition": cond}
                t0 = time.perf_counter()
                name = target if cond in CONDITIONS else ver["name_map"].get(target)
                try:
                    if name is None:
                        raise PlanningError(f"target {target} was not reconstructed as an object")
                    plan = solve_retrieval(build_retrieval(robot, samples, name, cfg))
                    row.update(
                        planned=True,
                        planning_time_s=plan.stats["planning_time_s"],
                        planning_cpu_s=plan.stats["planning_cpu_s"],
                        checks_per_s=plan.stats["checks_per_s"],
                        checks_per_cpu_s=plan.stats["checks_per_cpu_s"],
                        total_time_s=time.perf_counter() - t0,
                        min_clearance=float(plan.clearance.min()),
                    )
                    row.update(judge(plan, ver["gt"][0], robot, str(composed), gt_target=target))
                except PlanningError as e:
                    row.update(
                        planned=False,
                        success=False,
                        planning_time_s=time.perf_counter() - t0,
                        reason=str(e)[:200],
                    )
                if cond == "gt" and not row["planned"]:
                    infeasible.append(row)  # no plan even with the true geometry: not a task
                    log.info("%s %s infeasible in GT: %s", view.name, target, row["reason"][:80])
                    break
                rows.append(row)
                log.info(
                    "%s %s %-7s planned=%s success=%s %.2fs %s",
                    view.name,
                    target,
                    cond,
                    row["planned"],
                    row["success"],
                    row["planning_time_s"],
                    row.get("gt_collision_phase") or row.get("reason", "")[:60],
                )
            else:
                n_feasible += 1
    return {
        "rows": rows,
        "infeasible": infeasible,
        "summary": summarize(rows),
        "config": vars(args),
    }


def summarize(rows: list[dict]) -> dict:
    out = {}
    for c in dict.fromkeys(r["condition"] for r in rows):
        r = [x for x in rows if x["condition"] == c]
        if not r:
            continue
        t = np.array([x["planning_time_s"] for x in r if x["planned"]])
        tc = np.array([x["planning_cpu_s"] for x in r if x["planned"]])
        cps = np.array([x["checks_per_cpu_s"] for x in r if x["planned"]])
        out[c] = {
            "n": len(r),
            "planned": float(np.mean([x["planned"] for x in r])),
            "success": float(np.mean([x["success"] for x in r])),
            "gt_collisions": int(sum(1 for x in r if x.get("gt_collision_phase"))),
            "median_time_s": float(np.median(t)) if len(t) else None,
            "p90_time_s": float(np.percentile(t, 90)) if len(t) else None,
            "median_cpu_s": float(np.median(tc)) if len(tc) else None,
            "p90_cpu_s": float(np.percentile(tc, 90)) if len(tc) else None,
            "checks_per_s": float(np.median(cps)) if len(cps) else None,
        }
    return out


def table(summary: dict) -> str:
    lines = [
        (
            "| planning against | n | plan found | success in GT | GT collisions | median wall [s] "
            "| p90 wall [s] | median CPU [s] | p90 CPU [s] | checks / CPU s |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c, s in summary.items():
        f = lambda v, fmt: "-" if v is None else format(v, fmt)
        lines.append(
            f"| {c} | {s['n']} | {s['planned']:.0%} | {s['success']:.0%} | {s['gt_collisions']} | "
            f"{f(s['median_time_s'], '.2f')} | {f(s['p90_time_s'], '.2f')} | {f(s['median_cpu_s'], '.2f')} | "
            f"{f(s['p90_cpu_s'], '.2f')} | {f(s['checks_per_s'], '.0f')} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--synth",
        default=None,
        help="output folder of `real2sim synth --layout shelf` (default: built-in tasks, shelf_tasks.py)",
    )
    p.add_argument("--work", default="/tmp/bench/work", help="where the scene versions are written")
    p.add_argument("--out", default=None, help="results JSON")
    p.add_argument("--n-scenes", type=int, default=24)
    p.add_argument(
        "--first-scene", type=int, default=0, help="index of the first scene (to split a run)"
    )
    p.add_argument(
        "--merge", nargs="+", default=None, help="only merge these result JSONs and print the table"
    )
    p.add_argument("--targets-per-scene", type=int, default=2)
    p.add_argument("--time-limit", type=float, default=10.0)
    p.add_argument("--t-min", type=float, default=0.01)
    p.add_argument("--t-max", type=float, default=0.12)
    p.add_argument(
        "--posterior",
        choices=["uniform", "calibrated"],
        default="uniform",
        help="stand-in completion posterior (see the module docstring)",
    )
    p.add_argument(
        "--rel-err",
        type=float,
        default=0.3,
        help="calibrated posterior: relative depth error of the stand-in completion model",
    )
    p.add_argument(
        "--backend",
        default=None,
        help="built-in tasks: also plan against this backend's reconstruction of the rendered capture "
        "(its own environment and segmentation): sample 0 and K = 8 samples",
    )
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.merge:
        parts = [json.loads(Path(f).read_text()) for f in args.merge]
        rows = [r for p_ in parts for r in p_["rows"]]
        res = {
            "rows": rows,
            "infeasible": [r for p_ in parts for r in p_["infeasible"]],
            "summary": summarize(rows),
            "config": vars(args),
        }
    else:
        res = run(args)
    print(table(res["summary"]))
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
