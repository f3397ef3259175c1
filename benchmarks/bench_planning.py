"""Benchmark: retrieval planning under hidden-geometry uncertainty, judged in the ground truth.

Tasks come in families (``--family hidden open``, both by default; ``planners.shelf_tasks``):

* ``hidden``: targets where what the camera did not see decides: deep boxes in a second row,
  between two deep neighbours, or reaching back to the wall, seen by a low camera that sees no
  top face (so no depth along the view); the pull-out must be as long as the unseen depth and the
  held target's unseen back swings past the neighbours' unseen backs (``make_hidden_task``);
* ``open``: front-row targets seen from above (``make_task``; the family before 2026-12-21,
  same seeds).

For each scene and each target (up to ``--targets-per-scene`` that the planner can serve with
the true geometry), plan a retrieval against these versions of the scene and judge the plan in
the ground-truth scene:

* ``gt``:      the ground-truth objects (convex hull of each GT mesh);
* ``visible``: the visible surface only (each object's observed points, 4 mm thick);
* with ``--backend NAME [NAME:N ...]``: the whole pipeline, the main rows: ``NAME1`` and
  ``NAME8``, sample 0 and all 8 samples (robust) of ``real2sim scene --backend NAME --samples 8``
  on the task's rendered capture, with its own environment, segmentation and hidden-geometry
  posterior (the target is the reconstructed object whose box holds most of the GT target's
  observed points, as a user pointing at it would pick; ``NAME:N`` reconstructs only the first
  N scenes with a task, per family, for a slow backend); ``NAME8`` plans as ``real2sim plan``
  does (when no plan fits all 8 samples, one outlier sample may be left out:
  ``RetrievalConfig.outlier_samples``, ``planners.retrieval.plan_retrieval``), ``NAME8s``
  (strict) against every sample always;
* ``one`` / ``k8``: one / K = 8 samples of a stand-in posterior (a reference, below).

The tables print success per family and condition, GT collisions, plan times (build + solve +
dense re-check, as a caller waits; and every try, a failure counting until it gave up), the
planning stages' mean seconds (``plan.stats["stage_s"]``) and the reconstruction times.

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

    python benchmarks/bench_planning.py --n-scenes 36 --posterior calibrated --backend geometric \\
        coda:4 --out /tmp/bench/results.json          # both families, whole pipeline rows
    python benchmarks/bench_planning.py --merge a.json b.json   # shards (--first-scene) merged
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
    family: str = "open",
) -> dict:
    """Versions of a built-in task of ``family`` (``shelf_tasks.FAMILIES``: ``open`` front-row
    targets seen from above, ``hidden`` targets where the unseen side decides); ``task`` is the
    task itself (``reconstructed_versions`` adds the whole-pipeline conditions)."""
    from planners.shelf_tasks import make_family_task

    task = make_family_task(family, rng)
    gt_objs = [(o["name"], o["vertices"], o["density"], o["rgba"]) for o in task["objects"]]
    ver = write_versions(
        out, task["env"], gt_objs, task["observed"], rng, t_range, K, posterior, rel_err
    )
    return {
        **ver,
        "targets": [n for n in task["front"] if n in task["observed"]],
        "kinds": task.get("kinds", {}),
        "view": f"{family}_{index:03d}",
        "task": task,
    }


def match_reconstructed(task: dict, manifest: dict, min_share: float = 0.3) -> dict:
    """GT name -> reconstructed name: the reconstructed object whose box (grown by 1 cm) holds
    the largest share of the GT object's observed points (what a user pointing at the object in
    the image would pick), when that share is at least ``min_share``; GT objects with none are
    missing from the reconstruction. One reconstructed object serves one GT object (the one
    with the larger share)."""
    boxes = {
        o["name"]: (np.asarray(o["bbox"]["min"]) - 0.01, np.asarray(o["bbox"]["max"]) + 0.01)
        for o in manifest["objects"]
    }
    best: dict[str, tuple[str, float]] = {}
    for name, (pts, _) in task["observed"].items():
        shares = {
            n: float(np.mean(np.all((pts >= lo) & (pts <= hi), axis=1)))
            for n, (lo, hi) in boxes.items()
        }
        if shares and max(shares.values()) >= min_share:
            best[name] = max(shares.items(), key=lambda kv: kv[1])
    out = {}
    for name, (rec, share) in sorted(best.items(), key=lambda kv: -kv[1][1]):
        if rec not in out.values():
            out[name] = rec
    return out


def reconstructed_versions(
    task: dict, out: Path, backend: str, K: int, reuse: bool = False
) -> dict:
    """Reconstruct the task's capture with ``backend`` (K samples, its own environment and
    segmentation): ``files`` (the K sample MJCFs), ``name_map`` (``match_reconstructed``) and
    ``seconds`` (wall time of the reconstruction), also written to ``reconstruction.json``;
    with ``reuse``, an existing ``reconstruction.json`` is returned instead (the same task's
    reconstruction, to compare planners on identical scenes)."""
    from planners.shelf_tasks import write_capture
    from real2sim.io import load_observation
    from real2sim.scene import make_scene

    record = out / "reconstruction.json"
    if reuse and record.exists():  # an earlier run's reconstruction of the same task
        return json.loads(record.read_text())
    write_capture(task, out / "capture")
    t0 = time.perf_counter()
    res = make_scene(
        load_observation(out / "capture"), out / "scene.xml", backend=backend, samples=K
    )
    rec = {
        "files": [str(p) for p in res.samples],
        "name_map": match_reconstructed(task, res.manifest),
        "seconds": time.perf_counter() - t0,
    }
    record.write_text(json.dumps(rec))
    return rec


def judge(plan, gt_xml: str, robot, composed_xml: str, gt_target: str | None = None) -> dict:
    """Dense re-check in the GT scene + MuJoCo execution; returns the verdict fields.

    gt_target: the target's name in the GT scene (default: the plan's target name)."""
    from planners.collision import CheckerConfig, CollisionChecker
    from planners.execute import execute_plan
    from planners.world import load_scene

    gt = load_scene(gt_xml)
    gt_target = gt_target or plan.target
    ck = CollisionChecker(
        robot, [gt], gt_target, CheckerConfig(attached_padding=0.0, object_padding=0.0)
    )  # the true shapes
    ck.attach(plan.phases[2].path[0])
    spans = plan.phase_times
    mode_of = {"transit": "free", "approach": "free", "grasp": "lift", "lift": "lift"}
    collide_phase, collided = None, []
    for i in range(1, len(plan.times)):
        t = plan.times[i]
        name = next((n for n, a, b in spans if a < t <= b + 1e-9), spans[-1][0])
        ck.set_mode(mode_of.get(name, "attached"))
        a, b = plan.positions[i - 1], plan.positions[i]
        n = max(1, int(np.ceil(np.abs(b - a).max() / 0.005)))
        hit = next(
            (
                q
                for q in a + (b - a) * (np.arange(1, n + 1) / n)[:, None]
                if ck.sample_collisions(q)[0]
            ),
            None,
        )
        if hit is not None:
            collide_phase = name
            collided = [f"{c['robot']}-{c['obstacle']}" for c in ck.collisions(hit)]
            break
    ex = execute_plan(composed_xml, {**plan.to_dict(), "target": gt_target})
    ok = collide_phase is None and ex.extracted and ex.max_other_vs_idle < 0.01
    return {
        "gt_collision_phase": collide_phase,
        "gt_collision_with": collided,  # robot part - obstacle, at the first colliding state
        "extracted": ex.extracted,
        "in_hand": ex.target_in_hand,
        "max_other_motion": ex.max_other_motion,
        "success": bool(ok),
    }


def parse_backends(specs: list[str] | None) -> dict[str, int | None]:
    """``--backend`` values ``NAME`` or ``NAME:N`` -> {name: scenes per family (None: all)}."""
    out = {}
    for sp in specs or ():
        name, _, n = sp.partition(":")
        if not name or (n and not n.isdigit()):
            raise SystemExit(f"--backend {sp!r}: expected NAME or NAME:N (N scenes per family)")
        out[name] = int(n) if n else None
    return out


def _jobs(args, work: Path) -> list[tuple[str, str, callable]]:
    """(family, scene name, make()) per scene: ``--synth`` views, or built-in tasks of each
    ``--family`` (scene i of a family drawn from the seed sequence [seed, i, family index])."""
    from planners.shelf_tasks import FAMILIES
    from real2sim.synth.ground_truth import view_dirs

    common = {
        "t_range": (args.t_min, args.t_max),
        "posterior": args.posterior,
        "rel_err": args.rel_err,
    }
    if args.synth:
        return [
            (
                "synth",
                v.name,
                lambda i=i, v=v: make_versions(
                    v, work / v.name, np.random.default_rng([args.seed, i]), **common
                ),
            )
            for i, v in enumerate(view_dirs(args.synth))
            if args.first_scene <= i < args.first_scene + args.n_scenes
        ]
    fam_index = {f: k for k, f in enumerate(FAMILIES)}
    jobs = []
    for fam in args.family:
        if fam not in FAMILIES:
            raise SystemExit(f"--family {fam!r}: families are {sorted(FAMILIES)}")
        # the open family keeps its seed sequence [seed, i] (the figures before families)
        seq = (
            (lambda i: [args.seed, i])
            if fam == "open"
            else (lambda i, k=fam_index[fam]: [args.seed, i, k])
        )
        for i in range(args.first_scene, args.first_scene + args.n_scenes):
            name = f"{fam}_{i:03d}"
            jobs.append(
                (
                    fam,
                    name,
                    lambda i=i, fam=fam, name=name, seq=seq: make_generated(
                        i, work / name, np.random.default_rng(seq(i)), family=fam, **common
                    ),
                )
            )
    return jobs


def plan_row(robot, cfg, ver, cond, name, target, composed) -> dict:
    """Plan ``name`` against the scene files of ``cond`` and judge it in ground truth (a
    ``NAME8s`` row: ``NAME8``'s files, robust in every sample: no outlier left out)."""
    import dataclasses

    from planners.errors import PlanningError
    from planners.retrieval import plan_retrieval
    from planners.world import load_scene

    if cond.endswith("8s"):
        cond, cfg = cond[:-1], dataclasses.replace(cfg, outlier_samples=0)

    row = {}
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        if not ver[cond]:
            raise PlanningError(f"no scene for {cond}: the reconstruction failed")
        samples = [load_scene(f) for f in ver[cond]]
        if name is None:
            raise PlanningError(f"target {target} was not reconstructed as an object")
        plan = plan_retrieval(robot, samples, name, cfg)
        row.update(
            planned=True,
            outlier_samples=plan.stats.get("outlier_samples", []),
            planning_time_s=plan.stats["planning_time_s"],
            planning_cpu_s=plan.stats["planning_cpu_s"],
            checks_per_s=plan.stats["checks_per_s"],
            checks_per_cpu_s=plan.stats["checks_per_cpu_s"],
            total_time_s=time.perf_counter() - t0,
            total_cpu_s=time.process_time() - c0,
            min_clearance=float(plan.clearance.min()),
            stage_s=plan.stats.get("stage_s", {}),
            stage_checks=plan.stats.get("stage_checks", {}),
            grasp=plan.grasp.to_dict(),
            grasp_support=plan.stats.get("grasp_support"),
        )
        t1 = time.perf_counter()
        row.update(judge(plan, ver["gt"][0], robot, str(composed), gt_target=target))
        row["judge_s"] = time.perf_counter() - t1
    except PlanningError as e:
        row.update(
            planned=False,
            success=False,
            planning_time_s=time.perf_counter() - t0,
            reason=str(e)[:200],
        )
        why = getattr(e, "reason", None)  # planners.reasons.Unreachable, when the planner says
        if why is not None:
            row.update(
                reason_stage=why.primary.stage,
                reason_code=why.primary.code,
                stage_grasps={f"{f.stage}/{f.code}": f.grasps for f in why.stages},
            )
    row["failure"] = failure_class(row)
    return row


#: failure classes of ``failure_class``, in table order
FAILURES = (
    "reconstruction_failed",
    "not_reconstructed",
    "no_grasp",
    "ik",
    "grasp_or_approach_collides",
    "lift",
    "place",
    "ompl",
    "recheck",
    "time",
    "other_planning",
    "gt_collision",
    "mujoco_dropped",
    "mujoco_not_pulled_back",
    "mujoco_moved_others",
)
_STAGE_CLASS = {
    "grasp": "no_grasp",
    "ik": "ik",
    "grasp_pose": "grasp_or_approach_collides",
    "approach": "grasp_or_approach_collides",
    "lift": "lift",
    "place": "place",
    "motion": "ompl",
    "transfer": "ompl",
    "transit": "ompl",
    "recheck": "recheck",
    "time": "time",
}


def failure_class(row: dict) -> str | None:
    """Why a row failed, as one of :data:`FAILURES` (None: it succeeded): the planner's reason
    (``planners.reasons``: its main stage) when no plan was found, else the judge's: a GT
    collision of the timed path, or the MuJoCo execution dropping the target, leaving it held
    but not moved back by 70 % of the pull-out (``execute_plan``'s ``extracted``), or moving
    another object."""
    if row.get("success"):
        return None
    if not row.get("planned"):
        if "was not reconstructed" in row.get("reason", ""):
            return "not_reconstructed"
        if "the reconstruction failed" in row.get("reason", ""):
            return "reconstruction_failed"
        return _STAGE_CLASS.get(row.get("reason_stage"), "other_planning")
    if row.get("gt_collision_phase"):
        return "gt_collision"
    if not row.get("extracted"):  # dropped, or held but not moved back 70 % of the pull-out
        return "mujoco_dropped" if not row.get("in_hand") else "mujoco_not_pulled_back"
    return "mujoco_moved_others"


def failure_table(rows: list[dict]) -> str:
    """Per family and condition, how many tasks failed for each reason (``failure_class``), as a
    markdown table (only the classes that occur)."""
    for r in rows:
        r.setdefault("failure", failure_class(r))
    used = [f for f in FAILURES if any(r["failure"] == f for r in rows)]
    lines = [
        "| family | planning against | n | success | " + " | ".join(used) + " |",
        "|---|---|---|---|" + "---|" * len(used),
    ]
    for fam in dict.fromkeys(r.get("family", "open") for r in rows):
        rf = [r for r in rows if r.get("family", "open") == fam]
        for c in _ordered({r["condition"] for r in rf}):
            rc = [r for r in rf if r["condition"] == c]
            n_ok = sum(bool(r["success"]) for r in rc)
            cells = [str(sum(r["failure"] == f for r in rc)) for f in used]
            lines.append(
                f"| {fam} | {c} | {len(rc)} | {n_ok} ({n_ok / len(rc):.0%}) | "
                + " | ".join(cells)
                + " |"
            )
    return "\n".join(lines)


def run(args) -> dict:
    from planners.compose import compose_robot_scene
    from planners.ompl_plan import MotionConfig
    from planners.retrieval import RetrievalConfig
    from planners.robot import load_robot

    robot = load_robot("panda")
    cfg = RetrievalConfig(
        motion=MotionConfig(time_limit=args.time_limit, seed=args.seed + 1), seed=args.seed
    )
    rows, infeasible, recon = [], [], []
    work = Path(args.work)
    backends = parse_backends(args.backend)
    if backends and args.synth:
        raise SystemExit("--backend needs the built-in tasks (no --synth)")
    known = [*CONDITIONS[1:], *(f"{b}{k}" for b in backends for k in ("1", "8", "8s"))]
    if args.rows and set(args.rows) - set(known):
        raise SystemExit(f"--rows {sorted(set(args.rows) - set(known))}: no such row ({known})")
    done = {}  # (family, backend) -> scenes reconstructed
    for fam, view, make in _jobs(args, work):
        ver = make()
        composed = compose_robot_scene(ver["gt"][0], work / view / "gt_panda.xml")
        n_feasible = 0
        for target in ver["targets"]:
            if n_feasible >= args.targets_per_scene:
                break
            base = {"family": fam, "scene": view, "target": target}
            base["kind"] = ver["kinds"].get(target)
            row = {**base, "condition": "gt"}
            row.update(plan_row(robot, cfg, ver, "gt", target, target, composed))
            if not row["planned"]:
                infeasible.append(row)  # no plan even with the true geometry: not a task
                log.info("%s %s infeasible in GT: %s", view, target, row["reason"][:80])
                continue
            rows.append(row)
            n_feasible += 1
            conds = [(c, target) for c in CONDITIONS[1:]]
            for b, limit in backends.items():
                if f"{b}1" not in ver:
                    if limit is not None and done.get((fam, b), 0) >= limit:
                        continue
                    try:
                        rec = reconstructed_versions(
                            ver["task"], work / view / b, b, 8, reuse=args.reuse
                        )
                    except Exception as e:  # noqa: BLE001 - a failed reconstruction is a result
                        log.warning("%s: %s reconstruction failed: %s", view, b, e)
                        rec = {"files": [], "name_map": {}, "seconds": float("nan")}
                    ver[f"{b}1"], ver[f"{b}8"] = rec["files"][:1], rec["files"]
                    ver[f"{b}_map"] = rec["name_map"]
                    done[(fam, b)] = done.get((fam, b), 0) + 1
                    recon.append({"family": fam, "scene": view, "backend": b, "s": rec["seconds"]})
                name = ver[f"{b}_map"].get(target)
                conds += [(f"{b}1", name), (f"{b}8", name), (f"{b}8s", name)]
            if args.rows:  # only the rows asked for (gt always: it decides what is a task)
                conds = [(c, n) for c, n in conds if c in args.rows]
            for cond, name in [(("gt", target))] + conds:
                if cond != "gt":
                    row = {**base, "condition": cond}
                    row.update(plan_row(robot, cfg, ver, cond, name, target, composed))
                    rows.append(row)
                log.info(
                    "%s %s %-11s planned=%s success=%s %.2fs %s",
                    view,
                    target,
                    cond,
                    row["planned"],
                    row["success"],
                    row.get("total_time_s", row["planning_time_s"]),
                    row.get("gt_collision_phase") or row.get("reason", "")[:60],
                )
        if args.out:  # what is done so far, so a stopped run keeps its rows
            part = {"rows": rows, "infeasible": infeasible, "reconstructions": recon}
            Path(args.out).write_text(json.dumps({**part, "config": vars(args), "partial": True}))
    return {
        "rows": rows,
        "infeasible": infeasible,
        "reconstructions": recon,
        "summary": summarize(rows),
        "config": vars(args),
    }


def summarize(rows: list[dict]) -> dict:
    """Per condition: n, share planned, success, GT collisions, plan times [s] (``total``:
    build + solve + dense re-check, of the found plans; ``attempt``: of every try, a failed one
    counting the time until it gave up), planning-only CPU time and checks per CPU second."""
    out = {}
    for fam in dict.fromkeys(r.get("family", "open") for r in rows):
        out[fam] = {}
        for c in _ordered({r["condition"] for r in rows if r.get("family", "open") == fam}):
            r = [x for x in rows if x["condition"] == c and x.get("family", "open") == fam]
            out[fam][c] = _summary(r)
    return out


def _rank(c: str) -> tuple[int, str]:
    """Table order: ground truth, visible, the whole pipeline, the stand-in posterior."""
    return (0 if c == "gt" else 1 if c == "visible" else 3 if c in ("one", "k8") else 2), c


def _ordered(conds) -> list[str]:
    """Conditions in table order (``_rank``)."""
    return sorted(conds, key=_rank)


def label(c: str) -> str:
    """The table's name of a condition."""
    fixed = {
        "gt": "ground truth",
        "visible": "visible surface only",
        "one": "stand-in posterior, K = 1 (reference)",
        "k8": "stand-in posterior, K = 8 robust (reference)",
    }
    if c in fixed:
        return fixed[c]
    if c.endswith("8s"):  # K = 8, every sample always (no outlier left out)
        return f"**whole pipeline: {c[:-2]}, K = 8 robust in every sample**"
    name, k = c[:-1], c[-1]  # "<backend>1" / "<backend>8"
    return f"**whole pipeline: {name}, K = {k}{' robust' if k != '1' else ''}**"


def _summary(r: list[dict]) -> dict:
    """The summary figures of one condition's rows."""
    tot = np.array([x.get("total_time_s", x["planning_time_s"]) for x in r if x["planned"]])
    att = np.array([x.get("total_time_s", x["planning_time_s"]) for x in r])
    tc = np.array([x["planning_cpu_s"] for x in r if x["planned"]])
    cps = np.array([x["checks_per_cpu_s"] for x in r if x["planned"]])
    q = lambda a, p: float(np.percentile(a, p)) if len(a) else None
    missing = [x for x in r if "was not reconstructed" in x.get("reason", "")]
    found = [x for x in r if x not in missing]
    return {
        "n": len(r),
        "planned": float(np.mean([x["planned"] for x in r])),
        "success": float(np.mean([x["success"] for x in r])),
        "gt_collisions": int(sum(1 for x in r if x.get("gt_collision_phase"))),
        "not_reconstructed": len(missing),
        "success_if_reconstructed": (
            float(np.mean([x["success"] for x in found])) if found else None
        ),
        "median_time_s": q(tot, 50),
        "p90_time_s": q(tot, 90),
        "median_attempt_s": q(att, 50),
        "p90_attempt_s": q(att, 90),
        "median_cpu_s": q(tc, 50),
        "p90_cpu_s": q(tc, 90),
        "checks_per_s": q(cps, 50),
    }


def table(summary: dict) -> str:
    """The summary as a markdown table."""
    lines = [
        (
            "| family | planning against | n | plan found | success in GT | GT collisions "
            "| target not reconstructed | success, reconstructed targets | median plan [s] "
            "| p90 plan [s] | median / p90 every try [s] | median / p90 planning CPU [s] "
            "| checks / CPU s |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for fam, conds in summary.items():
        for c, s in conds.items():
            lines.append(_table_line(fam, c, s))
    return "\n".join(lines)


def _table_line(fam: str, c: str, s: dict) -> str:
    """One table row: family ``fam``, condition ``c``, its summary ``s``."""
    f = lambda v, fmt: "-" if v is None else format(v, fmt)
    return (
        f"| {fam} | {label(c)} | {s['n']} | {s['planned']:.0%} | {s['success']:.0%} | "
        f"{s['gt_collisions']} | {s.get('not_reconstructed', 0)} | "
        f"{f(s.get('success_if_reconstructed'), '.0%')} | "
        f"{f(s['median_time_s'], '.2f')} | {f(s['p90_time_s'], '.2f')} | "
        f"{f(s['median_attempt_s'], '.2f')} / {f(s['p90_attempt_s'], '.2f')} | "
        f"{f(s['median_cpu_s'], '.2f')} / {f(s.get('p90_cpu_s'), '.2f')} | "
        f"{f(s['checks_per_s'], '.0f')} |"
    )


STAGES = (
    "checker",
    "grasps",
    "hand_check",
    "ik",
    "approach",
    "lift_retreat",
    "place",
    "transfer_ompl",
    "transit_ompl",
    "smoothing",
    "timing",
    "dense_check",
    "collision_checks",
)


def stage_table(rows: list[dict]) -> str:
    """Mean wall seconds per planning stage over the found plans of each family and condition
    (a stage's time includes the collision checks made inside it; ``collision_checks`` is their
    total across stages), the plan time measured outside (``total``: build + solve + dense
    re-check) and the judge's (GT re-check and MuJoCo execution, not part of the plan), as a
    markdown table."""
    cols = list(
        dict.fromkeys((r.get("family", "open"), r["condition"]) for r in rows if r.get("stage_s"))
    )
    cols.sort(key=lambda fc: (fc[0], _rank(fc[1])))
    lines = [
        "| stage [s, mean per plan] | " + " | ".join(f"{f}: {c}" for f, c in cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for st in (*STAGES, "total", "judge (GT check + MuJoCo)"):
        cells = []
        for fam, c in cols:
            r = [
                x
                for x in rows
                if x["condition"] == c and x.get("family", "open") == fam and x.get("stage_s")
            ]
            if st == "total":
                v = [x["total_time_s"] for x in r]
            elif st.startswith("judge"):
                v = [x.get("judge_s", np.nan) for x in r]
            else:
                v = [x["stage_s"].get(st, 0.0) for x in r]
            cells.append(f"{np.nanmean(v):.3f}" if len(v) else "-")
        lines.append(f"| {st} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def reconstruction_table(recon: list[dict]) -> str:
    """Seconds per scene of each backend's reconstruction (``--samples 8``)."""
    if not recon:
        return ""
    lines = ["| backend | family | scenes | median s / scene |", "|---|---|---|---|"]
    for b, fam in dict.fromkeys((x["backend"], x["family"]) for x in recon):
        t = [x["s"] for x in recon if x["backend"] == b and x["family"] == fam]
        lines.append(f"| {b} | {fam} | {len(t)} | {np.median(t):.1f} |")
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
        nargs="+",
        default=None,
        help="built-in tasks: also plan against these backends' reconstructions of the rendered "
        "capture (`real2sim scene --backend NAME --samples 8`: its own environment and "
        "segmentation): sample 0 and K = 8 samples; NAME:N reconstructs only the first N scenes "
        "with a feasible target per family (for a slow backend, e.g. coda:8)",
    )
    p.add_argument(
        "--family",
        nargs="+",
        default=["hidden", "open"],
        help="built-in task families (planners.shelf_tasks.FAMILIES): hidden (targets where the "
        "unseen side decides: second row, behind a gap, deep to the back wall; low camera) and "
        "open (front-row targets seen from above, the family before 2026-12-21); default both",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--rows",
        nargs="+",
        default=None,
        help="plan only these rows besides gt (which decides the tasks): visible, one, k8, "
        "NAME1, NAME8, NAME8s (e.g. --rows geometric8 to compare planners on K = 8 alone)",
    )
    p.add_argument(
        "--reuse",
        action="store_true",
        help="reuse the whole-pipeline reconstructions an earlier run left in --work (the same "
        "tasks: same seed, family and scene index), to compare planners on identical scenes",
    )
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.merge:
        parts = [json.loads(Path(f).read_text()) for f in args.merge]
        rows = [r for p_ in parts for r in p_["rows"]]
        res = {
            "rows": rows,
            "infeasible": [r for p_ in parts for r in p_["infeasible"]],
            "reconstructions": [r for p_ in parts for r in p_.get("reconstructions", [])],
            "summary": summarize(rows),
            "config": vars(args),
        }
    else:
        res = run(args)
    print(table(res["summary"]))
    print()
    print(stage_table(res["rows"]))
    print()
    print(failure_table(res["rows"]))
    if res.get("reconstructions"):
        print()
        print(reconstruction_table(res["reconstructions"]))
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
