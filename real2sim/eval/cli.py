"""``real2sim eval``: the paper's metrics and tables for one or more backends on one dataset.

Examples::

    real2sim eval --data fixed-small --backend oracle visible-only geometric object-first
    real2sim eval --data real2sim/eval/specs/fixed_small.json --backend geometric --out results/
    real2sim eval --data /datasets/hb --backend geometric --bop-split test --limit 40
    real2sim eval --data fixed-small --backend coda --samples 8      # adds Table III
    real2sim eval --data fixed-small --backend geometric --backend coda  # = --backend geometric coda
    real2sim eval --data my_captures/ --backend geometric --intrinsics 612.9,613.2,322.5,248.2
    real2sim eval --data /tmp/fixed-small --backend geometric --captures   # ignore the GT

``--data`` is a benchmark spec (a shipped name or a .json path: its views are generated once
into ``<out>/data/<name>``), a folder of synthetic views, a BOP dataset, or a folder of RGB-D
captures without ground truth. The markdown table is printed and written to ``<out>/table.md``;
per-view, per-object and aggregate JSON go to ``<out>/<backend>/`` (see
:mod:`real2sim.eval.harness`). A stopped run resumes.

Captures (RGB-D folders, or loose ``NNNNNN-color.png`` + ``NNNNNN-depth.png`` frames with
``--intrinsics`` or a camera_params.json; :mod:`real2sim.eval.captures`) are evaluated without
ground truth (:mod:`real2sim.eval.capture_eval`): each scene is built and written as
``real2sim scene`` writes it, rendered into the input camera and compared with the observed
depth (scene-level F@5 / F@10, coverage, depth error), and settled (pose retention). A folder
with captures and no ground truth is evaluated that way by itself; ``--captures`` does it for
synthetic views too (their ground truth ignored), so both evaluations can be set side by side.
"""

from __future__ import annotations

import argparse
import logging
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco (headless rendering)

from pathlib import Path

from real2sim.errors import InputError

log = logging.getLogger(__name__)

BASELINES = ("oracle", "visible-only", "geometric", "object-first")


def register_eval_backends() -> None:
    """Register the evaluation-only baselines (``import real2sim.eval.baselines``)."""
    import real2sim.eval.baselines  # noqa: F401


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``real2sim eval``."""
    parser.add_argument(
        "--data",
        required=True,
        help="benchmark spec (fixed-small, fixed-large or a .json path), a folder "
        "of synthetic views, a BOP dataset folder, or a folder of RGB-D captures (no ground "
        "truth: see --captures)",
    )
    parser.add_argument(
        "--backend",
        nargs="+",
        action="extend",
        required=True,
        metavar="NAME",
        help="one or more backends (space or comma separated, or the flag "
        "repeated); 'baselines' = " + ", ".join(BASELINES),
    )
    parser.add_argument(
        "--samples",
        type=int,
        default=1,
        metavar="K",
        help="reconstructions per view; K >= 2 adds best/visible F@10 and "
        "D_vis/D_hid by occlusion group (the paper uses 8)",
    )
    parser.add_argument("--out", default="results", help="results folder (default: results/)")
    parser.add_argument("--seed", type=int, default=0, help="base seed (backends and sampling)")
    parser.add_argument(
        "--limit",
        type=int,
        default=None,
        metavar="N",
        help="evaluate only the first N views (sorted by view id)",
    )
    parser.add_argument(
        "--no-resume", action="store_true", help="recompute every view even if its result exists"
    )
    parser.add_argument(
        "--no-retention",
        action="store_true",
        help="skip the 2 s gravity simulation (pose retention)",
    )
    parser.add_argument(
        "--density",
        type=float,
        default=None,
        help="surface sampling density for F-scores [points/m^2] (default 1e6)",
    )
    parser.add_argument(
        "--cache",
        default=None,
        help="where a spec's views are generated (default <out>/data/<spec>)",
    )
    parser.add_argument(
        "--captures",
        action="store_true",
        help="evaluate the views as captures without ground truth (scene-level input-view "
        "F, coverage, depth error, retention of the written scene), ignoring any ground truth; "
        "the default for a folder of captures that has none",
    )
    parser.add_argument(
        "--intrinsics",
        default=None,
        metavar="FX,FY,CX,CY",
        help="captures: intrinsics [px] of loose NNNNNN-color.png/NNNNNN-depth.png frames "
        "(default: a camera_params.json, camera.json or intrinsics.txt beside them)",
    )
    parser.add_argument(
        "--depth-scale",
        type=float,
        default=None,
        help="captures: metres per unit of loose 16-bit depth frames (default: the camera "
        "file's depth_scale, else 0.001)",
    )
    parser.add_argument(
        "--no-anchor",
        action="store_true",
        help="captures: build the scenes as `real2sim scene --no-anchor` (every object free)",
    )
    parser.add_argument(
        "--no-keep-observed",
        action="store_true",
        help="score the backends' surfaces as completed, without the pass that moves the seen "
        "surface onto the measured depth (as `real2sim scene --no-keep-observed`)",
    )
    parser.add_argument("--bop-split", default=None, help="BOP split folder, e.g. test")
    parser.add_argument("--bop-models", default="models", help="BOP models folder name")
    parser.add_argument(
        "--bop-frame-step", type=int, default=1, help="keep every n-th annotated BOP frame"
    )


def _backends(values: list[str]) -> list[str]:
    names = []
    for v in values:
        for n in v.split(","):
            n = n.strip()
            if n == "baselines":
                names.extend(BASELINES)
            elif n:
                names.append(n)
    from real2sim.backends.registry import available_backends

    avail = available_backends()
    bad = [n for n in names if n not in avail]
    if bad:
        raise InputError(f"Unknown backend(s) {bad}. Available backends: {avail}.")
    return list(dict.fromkeys(names))


def run(args: argparse.Namespace) -> int:
    """Run ``real2sim eval``; returns the exit code (0)."""
    from dataclasses import replace

    from tqdm import tqdm

    from real2sim.eval.dataset import list_views
    from real2sim.eval.fscore import SamplingConfig
    from real2sim.eval.harness import (
        HarnessConfig,
        evaluate_backend,
        write_backend_summary,
        write_json_atomic,
        write_text_atomic,
    )
    from real2sim.eval.metrics import EvalConfig
    from real2sim.eval.specs import load_spec, materialize, resolve_spec
    from real2sim.eval.tables import full_report
    from real2sim.observed import ObservedSurfaceConfig

    register_eval_backends()
    names = _backends(args.backend)
    if args.samples < 1:
        raise InputError(f"--samples {args.samples}: expected K >= 1.")
    out = Path(args.out)
    spec_path = resolve_spec(args.data)
    if spec_path is not None:
        spec = load_spec(spec_path)
        cache = Path(args.cache) if args.cache else out / "data" / spec.name
        bar = tqdm(total=sum(s.n for s in spec.sets), desc=f"generate {spec.name}", unit="scene")
        materialize(spec, cache, progress=lambda *a: bar.update(1))
        bar.close()
        data_root, label = cache, spec.name
    else:
        data_root, label = Path(args.data), Path(args.data).name
    if args.captures or _captures_only(data_root):
        return run_captures(args, names, data_root, label, out)
    if args.intrinsics is not None or args.depth_scale is not None or args.no_anchor:
        raise InputError(
            f"--intrinsics, --depth-scale and --no-anchor apply to captures; {data_root} has "
            "ground truth. Add --captures to evaluate it as captures, or drop them."
        )
    bop_kw = {"split": args.bop_split, "models": args.bop_models, "frame_step": args.bop_frame_step}
    from real2sim.eval.dataset import is_bop_dataset

    views = list_views(data_root, **(bop_kw if is_bop_dataset(data_root) else {}))
    if args.limit:
        views = views[: args.limit]
    ecfg = EvalConfig(retention=not args.no_retention, seed=args.seed)
    if args.density:
        ecfg = replace(ecfg, sampling=SamplingConfig(density=args.density))
    hcfg = HarnessConfig(
        samples=args.samples,
        seed=args.seed,
        resume=not args.no_resume,
        eval=ecfg,
        observed=ObservedSurfaceConfig(enabled=not args.no_keep_observed),
    )
    aggs = []
    for name in names:
        bar = tqdm(total=len(views), desc=name, unit="view")
        res = evaluate_backend(
            name,
            views,
            out,
            hcfg,
            progress=lambda b, v, bar=bar: (bar.set_postfix_str(v[-28:]), bar.update(1)),
        )
        bar.close()
        aggs.append(write_backend_summary(name, res, out, hcfg))
    report = full_report(aggs, f"{label} ({len(views)} views)")
    write_text_atomic(out / "table.md", report)
    write_json_atomic(
        out / "summary.json",
        {
            "data": str(args.data),
            "views": len(views),
            "samples": args.samples,
            "seed": args.seed,
            "aggregates": [a.to_dict() for a in aggs],
        },
    )
    print(report)  # the CLI's output (library code logs instead)
    return 0


def _captures_only(root: Path) -> bool:
    """Whether ``root`` is a folder with captures and no ground truth (no BOP dataset, no
    synthetic view). A folder with neither is left to the view readers, whose error says what
    they look for."""
    from real2sim.eval.captures import has_captures
    from real2sim.eval.dataset import find_synth_views, is_bop_dataset

    root = Path(root)
    if not root.is_dir() or is_bop_dataset(root) or find_synth_views(root):
        return False
    return has_captures(root)


def run_captures(args: argparse.Namespace, names: list[str], root: Path, label: str, out: Path):
    """``real2sim eval`` on captures without ground truth (:mod:`real2sim.eval.capture_eval`);
    writes ``<out>/table.md`` and ``<out>/summary.json``, prints the table, returns 0."""
    from tqdm import tqdm

    from real2sim.eval.capture_eval import (
        CaptureRunConfig,
        capture_backend,
        captures_report,
        evaluate_captures,
        write_capture_summary,
    )
    from real2sim.eval.captures import list_captures
    from real2sim.eval.dataset import is_bop_dataset
    from real2sim.eval.harness import write_json_atomic, write_text_atomic
    from real2sim.io.loaders import parse_intrinsics
    from real2sim.observed import ObservedSurfaceConfig
    from real2sim.scene import SceneConfig
    from real2sim.sim.config import AnchorConfig, SimConfig

    if is_bop_dataset(root):
        raise InputError(
            f"--captures reads RGB-D folders and loose frames; {root} is a BOP dataset. "
            "Evaluate it with its ground truth (drop --captures)."
        )
    K = parse_intrinsics(args.intrinsics) if args.intrinsics is not None else None
    if args.depth_scale is not None and not args.depth_scale > 0:
        raise InputError(f"--depth-scale must be positive metres per unit, got {args.depth_scale}.")
    captures = list_captures(root, K, args.depth_scale, seed=args.seed)
    if args.limit:
        captures = captures[: args.limit]
    scene = SceneConfig(
        seed=args.seed,
        samples=args.samples,
        sim=SimConfig(anchor=AnchorConfig(enabled=not args.no_anchor)),
        observed=ObservedSurfaceConfig(enabled=not args.no_keep_observed),
    )
    run = CaptureRunConfig(scene=scene, resume=not args.no_resume)
    if args.no_retention:
        from dataclasses import replace

        run = replace(run, eval=replace(run.eval, retention=False))
    backends = {name: capture_backend(name, run) for name in names}  # refuse GT backends first
    per_backend = []
    for name in names:
        bar = tqdm(total=len(captures), desc=name, unit="capture")
        res = evaluate_captures(
            name,
            captures,
            out,
            run,
            progress=lambda b, c, bar=bar: (bar.set_postfix_str(c[-28:]), bar.update(1)),
            backend=backends[name],
        )
        bar.close()
        per_backend.append((write_capture_summary(name, res, out, args.samples, run), res))
    report = captures_report(
        per_backend,
        f"{label} ({len(captures)} capture{'s' * (len(captures) != 1)})",
        run.eval.workspace_only,
    )
    write_text_atomic(out / "table.md", report)
    write_json_atomic(
        out / "summary.json",
        {
            "data": str(args.data),
            "mode": "captures",
            "captures": len(captures),
            "samples": args.samples,
            "seed": args.seed,
            "protocol": run.eval.to_dict(),
            "aggregates": [a for a, _ in per_backend],
            "per_capture": {a["backend"]: [r.to_dict() for r in res] for a, res in per_backend},
        },
    )
    print(report)  # the CLI's output (library code logs instead)
    return 0
