"""Soak: N generated scenes of every layout through ``real2sim scene`` with each backend.

Per (layout, scene, backend) it runs the installed CLI in a child process, then loads the written
``scene.xml`` with MuJoCo, simulates 2 s of gravity and records:

* ``ok`` (exit 0 and the MJCF compiles), the exit code and the last stderr line otherwise;
* ``max_disp_m``: the largest centre-of-mass displacement of any free body at any time during the
  2 s (checked every 10 steps), ``nan``: any non-finite state, ``explode``: max_disp > 0.5 m;
* ``anchored``: objects the conversion held by a weld because they left their place in its own
  2 s check (``real2sim.sim.anchor``; the scene is simulated as written, anchors active), and
  ``anchored_max_moved_m``, the largest displacement one had before it was anchored; the
  summary's ``exploded_without_anchors`` counts the scenes that would fail the criterion
  without them;
* ``penetration_env_mm`` / ``penetration_objects_mm``: the deepest contact of a free body in
  the scene as written with the fixed environment (an object inside a support is pushed out at
  once; the summary counts scenes over 5 mm) and with another free body (overlapping convex
  parts of neighbours) [mm];
* ``rss_mb``: the peak resident memory (``VmHWM``) of the ``real2sim scene`` process (its CoACD
  worker processes are not included), ``seconds``: its wall time.

Scenes come from the generator (``real2sim synth``; one 320x240 view per scene by
default). Work is ordered round-robin (scene i of every layout and backend before scene i + 1),
appended to ``OUT/results.jsonl`` as it is done, and a rerun skips what is recorded, so a stopped
soak resumes. ``OUT/summary.json`` and the printed table hold the figures.

    python benchmarks/soak.py --n 100 --out /tmp/soak                       # geometric, all layouts
    python benchmarks/soak.py --n 100 --backends geometric,visible-only --out /tmp/soak

Backends other than those ``real2sim scene`` registers itself (``visible-only``) are reached
through the same CLI entry point after importing the evaluation baselines
(``real2sim.eval.cli.register_eval_backends``). ``oracle`` and ``object-first`` need ground truth
in ``obs.extras`` that ``real2sim scene`` does not load, so they are not soaked here.

Last runs (2026-12-18, MuJoCo 4.1.0, manifold3d 4.0.0, ``--n 100``, 320x240; the 2 cores shared
by two soaks and an evaluation throughout, so times are upper bounds).

geometric, fifth session (code ce3f3e5: the stacking test looks down from an object's base, no
support is inferred inside other objects, slabs continue under objects past B's edge):
300/300 exit 0 and compile, 0 NaN, no body moving > 0.5 m in 2 s (largest 0.098 m; median
0.003 / 0.002 / 0.031 m table / shelf / container). Anchored: 6 / 13 / 24 of 703 / 686 / 641
objects, in 6 / 11 / 17 scenes; without anchors 0 / 3 / 2 scenes would fail (shelf 25, 52, 83;
container 10, 94), against 0 / 3 / 3 for the fourth session's code on the same scenes (shelf 39,
52, 83; container 10, 14, 80; 6 / 10 / 16 objects anchored in 6 / 9 / 11 scenes). Fixed: shelf 39,
container 14 and 80; new: shelf 25 (an object split into an upper and a lower segment, which a
support inferred under the upper one used to trim) and container 94. Every remaining container
failure is a bin merged with its contents into one free segment (6-9 litres). Peak RSS 274 / 524
/ 896 MB (median 236 / 251 / 376), median 17.2 / 18.4 / 25.0 s per scene (10.5 / 12.2 / 16.1 s
for the fourth session's run, which shared the cores with one job less). Deepest start contact
of a free body with the environment: 6.0 / 39.1 / 69.1 mm (scenes over 5 mm: 1 / 14 / 52), with
another free body 1.3 / 1.8 / 72.2 mm; those scenes still hold still.

visible-only (fourth session, code 8f501eb; its path is unchanged since): 300/300 compile, 0 NaN,
none over 0.5 m (largest 0.100 m), but its 4 mm visible-surface shells need anchors: 73 / 281 /
272 of 700 / 880 / 694 objects, in 46 / 92 / 81 scenes, and without them 2 / 78 / 23 scenes
would fail; peak RSS 214 / 209 / 247 MB, median 5.9 / 6.1 / 6.4 s.

coda (``--backends coda``; code 8f501eb, whose coda path is unchanged since; 115 scenes in the
fourth session, the other 185 resumed in the fifth): 300/300 compile, 0 NaN, none over 0.5 m
(largest 0.066 m; median 0.012 / 0.014 / 0.013 m). Anchored: 0 / 5 / 1 of 308 / 780 / 332
objects, in 0 / 5 / 1 scenes; without anchors 0 / 2 / 1 scenes would fail (shelf 40 and 99,
container 26: 19.6, 1.3, 19.6 m). Peak RSS 663 / 846 / 686 MB (median 592 / 725 / 618), median
32 / 49 / 35 s per scene.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

LAYOUTS = ("table", "shelf", "container")
EXPLODE_M = 0.5
CLI_WITH_EVAL_BACKENDS = (
    "import sys; from real2sim.eval.cli import register_eval_backends; "
    "register_eval_backends(); from real2sim.cli import main; "
    "sys.exit(main())"
)


def scene_command(backend: str) -> list[str]:
    """The command that runs ``real2sim scene`` able to use ``backend``."""
    exe = shutil.which("real2sim")
    if backend == "geometric" and exe:
        return [exe]
    return [sys.executable, "-c", CLI_WITH_EVAL_BACKENDS]


def generate(layout: str, n: int, seed: int, out: Path, resolution: str, log) -> list[Path]:
    """Generate (or resume) ``n`` one-view scenes of ``layout``; returns their folders."""
    cmd = [
        sys.executable,
        "-m",
        "real2sim.cli",
        "synth",
        "--layout",
        layout,
        "--n",
        str(n),
        "--seed",
        str(seed),
        "--views",
        "1",
        "--flat",
        "--resolution",
        resolution,
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-progress",
    ]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    log(f"synth {layout}: exit {p.returncode} in {time.perf_counter() - t0:.1f} s")
    if p.returncode not in (0, 1):
        raise SystemExit(f"generator failed: {' '.join(cmd)}\n{p.stderr[-2000:]}")
    return sorted(d for d in out.glob("scene_*") if (d / "camera.json").exists())


def _vm_hwm_mb(pid: int) -> float | None:
    """Peak resident memory [MB] of process ``pid`` so far (``VmHWM``), None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        return None
    return None


def run_scene(view: Path, backend: str, out_xml: Path, cache: Path) -> dict:
    """One ``real2sim scene`` in a child process: exit code, wall time, peak RSS.

    Peak RSS is the child's ``VmHWM`` polled every 50 ms: ``wait4``'s ``ru_maxrss`` would
    include this (large, long-running) parent's resident set, which a forked child inherits
    until it execs.
    """
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), REAL2SIM_CACHE=str(cache))
    cmd = scene_command(backend) + ["scene", str(view), "--out", str(out_xml), "--backend", backend]
    errf = out_xml.parent.with_name(out_xml.parent.name + ".stderr")
    out_xml.parent.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    peak = 0.0
    with open(errf, "w") as fe:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=fe, env=env)
        while proc.poll() is None:
            hwm = _vm_hwm_mb(proc.pid)
            if hwm is not None:
                peak = max(peak, hwm)
            time.sleep(0.05)
    secs = time.perf_counter() - t0
    err = errf.read_text().strip()
    errf.unlink(missing_ok=True)
    return {
        "rc": proc.returncode,
        "seconds": round(secs, 3),
        "rss_mb": round(peak, 1),
        "rss_source": "VmHWM",
        "stderr": err[-400:],
    }


def simulate(xml: Path, duration: float = 2.0) -> dict:
    """Compile ``xml`` and run ``duration`` s of gravity: max COM displacement of free bodies."""
    import mujoco

    from real2sim.sim.settle import free_bodies

    try:
        model = mujoco.MjModel.from_xml_path(str(xml))
    except Exception as e:  # noqa: BLE001 - a compile failure is a soak result
        return {"compiles": False, "compile_error": str(e)[:300]}
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ids = free_bodies(model)
    p0 = data.xipos[ids].copy()
    # deepest contact of a free body as written, with the fixed environment (a support inside an
    # object) and with another free body (convex parts of neighbours overlapping)
    free = set(ids)
    depth = {1: [0.0], 2: [0.0]}
    for c in data.contact[: data.ncon]:
        n_free = (model.geom_bodyid[c.geom1] in free) + (model.geom_bodyid[c.geom2] in free)
        if n_free:
            depth[n_free].append(-c.dist)
    pen_env, pen_obj = (round(1000 * max(depth[k]), 1) for k in (1, 2))
    max_disp, nan = 0.0, False
    steps = round(duration / model.opt.timestep)
    for k in range(steps):
        mujoco.mj_step(model, data)
        if k % 10 == 9 or k == steps - 1:
            if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
                nan = True
                break
            if ids:
                max_disp = max(max_disp, float(np.linalg.norm(data.xipos[ids] - p0, axis=1).max()))
    row = {
        "compiles": True,
        "objects": len(ids),
        "max_disp_m": None if nan else round(max_disp, 5),
        "nan": nan,
        "explode": bool(nan or max_disp > EXPLODE_M),
        "penetration_env_mm": pen_env,
        "penetration_objects_mm": pen_obj,
    }
    if ids and not nan:
        # diagnosis: a body that ends below every environment body fell off or through its support
        disp = np.linalg.norm(data.xipos[ids] - p0, axis=1)
        worst = int(np.argmax(disp))
        row["worst_body"] = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, ids[worst])
        env = [b for b in range(1, model.nbody) if b not in ids]
        env_low = min((float(data.xipos[b, 2]) for b in env), default=None)
        row["environment_bodies"] = len(env)
        row["fell_below_environment"] = int(
            sum(
                1
                for k in range(len(ids))
                if disp[k] > EXPLODE_M
                and (env_low is None or data.xipos[ids[k], 2] < env_low - 0.05)
            )
        )
        row["max_speed_mps"] = round(float(np.abs(data.cvel[ids, 3:]).max()), 3)
    return row


def anchors(manifest: Path) -> dict:
    """From the scene's ``scene.json``: how many objects the conversion anchored
    (``real2sim.sim.anchor``) and the largest displacement one had unanchored [m]."""
    try:
        objs = json.loads(manifest.read_text())["objects"]
    except (OSError, ValueError, KeyError):
        return {}
    held = [o["anchored"]["moved_unanchored_m"] for o in objs if o.get("anchored")]
    return {"anchored": len(held), "anchored_max_moved_m": max(held, default=None)}


def summarize(rows: list[dict]) -> dict:
    out = {}
    for key in sorted({(r["layout"], r["backend"]) for r in rows}):
        rs = [r for r in rows if (r["layout"], r["backend"]) == key]
        ok = [r for r in rs if r.get("compiles")]
        disp = [r["max_disp_m"] for r in ok if r.get("max_disp_m") is not None]
        secs = [r["seconds"] for r in rs]
        rss = [r["rss_mb"] for r in rs if r.get("rss_mb") and r.get("rss_source") == "VmHWM"]
        out[f"{key[0]}/{key[1]}"] = {
            "scenes": len(rs),
            "compiled": len(ok),
            "compile_rate": len(ok) / max(len(rs), 1),
            "nan": sum(bool(r.get("nan")) for r in ok),
            "exploded": sum(bool(r.get("explode")) for r in ok),
            "scenes_with_body_below_environment": sum(
                bool(r.get("fell_below_environment")) for r in ok
            ),
            "scenes_without_environment": sum(r.get("environment_bodies") == 0 for r in ok),
            "objects": sum(r.get("objects", 0) for r in ok),
            "anchored_objects": sum(r.get("anchored", 0) for r in ok),
            "scenes_with_anchor": sum(bool(r.get("anchored")) for r in ok),
            # what the soak criterion would have found without anchors (the conversion's own
            # check: each anchored object's displacement before it was anchored)
            "exploded_without_anchors": sum(
                bool(r.get("explode")) or (r.get("anchored_max_moved_m") or 0) > EXPLODE_M
                for r in ok
            ),
            "max_penetration_env_mm": max(
                (r.get("penetration_env_mm", 0) for r in ok), default=None
            ),
            "scenes_env_penetration_over_5mm": sum(r.get("penetration_env_mm", 0) > 5 for r in ok),
            "max_penetration_objects_mm": max(
                (r.get("penetration_objects_mm", 0) for r in ok), default=None
            ),
            "max_disp_m": max(disp, default=None),
            "median_max_disp_m": float(np.median(disp)) if disp else None,
            "peak_rss_mb": max(rss, default=None),
            "median_rss_mb": float(np.median(rss)) if rss else None,
            "mean_s": float(np.mean(secs)) if secs else None,
            "median_s": float(np.median(secs)) if secs else None,
            "p95_s": float(np.percentile(secs, 95)) if secs else None,
            "failures": [
                {
                    "scene": r["scene"],
                    "rc": r["rc"],
                    "stderr": r.get("stderr", "")[-200:],
                    "compile_error": r.get("compile_error"),
                }
                for r in rs
                if not r.get("compiles") or r.get("explode")
            ],
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=100, help="scenes per layout")
    ap.add_argument("--layouts", default=",".join(LAYOUTS))
    ap.add_argument("--backends", default="geometric", help="comma list")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--out", type=Path, default=Path("/tmp/real2sim_soak"))
    ap.add_argument("--keep", action="store_true", help="keep every written scene")
    ap.add_argument(
        "--summarize",
        action="store_true",
        help="only print the figures of OUT/results.jsonl (e.g. of a stopped soak)",
    )
    args = ap.parse_args(argv)
    if args.summarize:
        rows = [json.loads(x) for x in (args.out / "results.jsonl").read_text().splitlines() if x]
        return report(rows, args.out)
    os.environ.setdefault("MUJOCO_GL", "egl")
    layouts = [s for s in args.layouts.split(",") if s]
    backends = [s for s in args.backends.split(",") if s]
    args.out.mkdir(parents=True, exist_ok=True)
    logf = open(args.out / "soak.log", "a")  # noqa: SIM115 - open for the whole run

    def log(msg):
        line = f"{time.strftime('%H:%M:%S')} {msg}"
        print(line, flush=True)
        logf.write(line + "\n")
        logf.flush()

    views = {
        L: generate(L, args.n, args.seed, args.out / "data" / L, args.resolution, log)
        for L in layouts
    }
    results = args.out / "results.jsonl"
    rows = (
        [json.loads(x) for x in results.read_text().splitlines() if x.strip()]
        if results.exists()
        else []
    )
    done = {(r["layout"], r["scene"], r["backend"]) for r in rows}
    cache = args.out / "coacd_cache"
    with open(results, "a") as fres:
        for i in range(args.n):
            for L in layouts:
                if i >= len(views[L]):
                    continue
                v = views[L][i]
                for b in backends:
                    if (L, v.name, b) in done:
                        continue
                    out_xml = args.out / "scenes" / L / b / v.name / "scene.xml"
                    r = run_scene(v, b, out_xml, cache)
                    row = {"layout": L, "scene": v.name, "backend": b, **r}
                    if r["rc"] == 0:
                        row.update(simulate(out_xml))
                        row.update(anchors(out_xml.with_suffix(".json")))
                    else:
                        row["compiles"] = False
                    fres.write(json.dumps(row) + "\n")
                    fres.flush()
                    rows.append(row)
                    log(
                        f"{L}/{b}/{v.name}: rc {r['rc']} {r['seconds']:.1f} s "
                        f"{r['rss_mb']} MB disp {row.get('max_disp_m')} "
                        f"{'' if row.get('compiles') else 'FAIL ' + r['stderr'][-160:]}"
                    )
                    if row.get("compiles") and not row.get("explode") and not args.keep:
                        shutil.rmtree(out_xml.parent, ignore_errors=True)
    return report(rows, args.out)


def report(rows: list[dict], out: Path) -> int:
    """Write OUT/summary.json, print the table; 1 if any scene failed to compile or moved."""
    summary = summarize(rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(
        f"{'layout/backend':<26}{'scenes':>7}{'compile':>9}{'nan':>5}{'expl':>6}"
        f"{'max disp m':>12}{'anchored':>10}{'expl w/o':>9}{'peak MB':>9}{'mean s':>8}"
        f"{'p95 s':>7}{'env pen':>8}{'obj pen':>8}"
    )
    for k, s in summary.items():
        print(
            f"{k:<26}{s['scenes']:>7}{s['compile_rate']:>9.1%}{s['nan']:>5}{s['exploded']:>6}"
            f"{s['max_disp_m'] if s['max_disp_m'] is not None else float('nan'):>12.4f}"
            f"{s['anchored_objects']:>5}/{s['objects']:<4}{s['exploded_without_anchors']:>9}"
            f"{s['peak_rss_mb'] or 0:>9.0f}{s['mean_s']:>8.2f}{s['p95_s']:>7.2f}"
            f"{s['max_penetration_env_mm'] or 0:>8.1f}"
            f"{s['max_penetration_objects_mm'] or 0:>8.1f}"
        )
    bad = sum(s["scenes"] - s["compiled"] + s["exploded"] for s in summary.values())
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
