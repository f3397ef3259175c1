"""``real2sim synth``: generate physically settled synthetic RGB-D scenes with ground truth.

Example::

    real2sim synth --layout mixed --n 1000 --seed 0 --out data/synth --views 8
    real2sim synth --layout shelf --n 10000 --seed 0 --out data/synth --shard 2/4   # machine 3 of 4
    real2sim synth --layout table --n 200 --seed 1 --split test --out data/synth_test
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import time
from pathlib import Path

from real2sim.errors import InputError

log = logging.getLogger(__name__)


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected WIDTHxHEIGHT, e.g. 640x480")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``real2sim synth`` (one per field of SynthConfig, plus run control)."""
    from real2sim.synth.families import FAMILIES

    p = parser
    p.add_argument("--layout", default="table", help="table | shelf | container | mixed")
    p.add_argument("--n", type=int, required=True, help="number of scenes in the whole run")
    p.add_argument("--seed", type=int, default=0, help="run seed (scene i depends on seed, i)")
    p.add_argument("--out", required=True, help="output folder (resumes if it holds scenes)")
    p.add_argument("--shard", default=None, help="i/n: make only scenes with index %% n == i")
    p.add_argument(
        "--objects",
        default=None,
        help="folder of OBJ/STL/PLY/GLB meshes mixed with the procedural families",
    )
    p.add_argument(
        "--mesh-fraction",
        type=float,
        default=0.5,
        help="with --objects: fraction of objects taken from the folder",
    )
    p.add_argument("--views", type=int, default=8, help="RGB-D views per scene")
    p.add_argument("--resolution", type=_resolution, default=(640, 480), help="WxH [px]")
    p.add_argument("--min-objects", type=int, default=5)
    p.add_argument("--max-objects", type=int, default=12)
    p.add_argument(
        "--families",
        default=",".join(FAMILIES),
        help=f"comma list of procedural families: {','.join(FAMILIES)}",
    )
    p.add_argument("--split", default="all", help="all | train | test (held-out shapes)")
    p.add_argument(
        "--holdout-families", default="torus,t_block", help="families reserved for --split test"
    )
    p.add_argument(
        "--holdout-u0",
        type=float,
        default=0.8,
        help="test band [u0, 1] of each family's main shape parameter",
    )
    p.add_argument("--no-sensor-noise", action="store_true", help="write exact depth")
    p.add_argument("--workspace-size", type=float, default=1.0, help="edge of cube B [m]")
    p.add_argument("--occupancy-resolution", type=int, default=64, help="R of the GT occupancy")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument(
        "--flat",
        action="store_true",
        help="with --views 1: view files and gt/ in one folder per scene",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def config_from_args(args) -> SynthConfig:  # noqa: F821
    from real2sim.synth.config import SensorConfig, SynthConfig
    from real2sim.synth.splits import Split

    fams = tuple(f.strip() for f in args.families.split(",") if f.strip())
    held = tuple(f.strip() for f in args.holdout_families.split(",") if f.strip())
    if not 0.0 <= args.mesh_fraction <= 1.0:
        raise InputError(f"--mesh-fraction {args.mesh_fraction}: expected 0..1.")
    w, h = args.resolution
    return SynthConfig(
        layout=args.layout,
        width=w,
        height=h,
        views=args.views,
        min_objects=args.min_objects,
        max_objects=args.max_objects,
        families=fams,
        mesh_fraction=args.mesh_fraction,
        split=Split(args.split, held, args.holdout_u0),
        workspace_size=args.workspace_size,
        occupancy_resolution=args.occupancy_resolution,
        sensor=SensorConfig(enabled=not args.no_sensor_noise),
    )


def _write_manifest(out: Path, shard, args, config, counts, library, seconds) -> None:
    cfg = dataclasses.asdict(config)
    path = out / f"synth_shard_{shard[0]}of{shard[1]}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(
        json.dumps(
            {
                "format_version": 1,
                "n": args.n,
                "seed": args.seed,
                "shard": list(shard),
                "config": cfg,
                "objects": args.objects,
                "counts": counts,
                "seconds": seconds,
                "skipped_meshes": [list(s) for s in (library.skipped if library else [])],
            },
            indent=1,
            sort_keys=True,
            default=str,
        )
    )
    os.replace(tmp, path)


def run(args) -> int:
    """Run ``real2sim synth``; returns the exit status (0 ok, 1 some scenes rejected)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from tqdm import tqdm

    from real2sim.synth.dataset import parse_shard, run_synth, shard_indices
    from real2sim.synth.mesh_library import MeshLibrary

    config = config_from_args(args)
    shard = parse_shard(args.shard)
    if args.n < 1:
        raise InputError(f"--n {args.n}: expected a positive number of scenes.")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder; choose a folder path.")
    library = MeshLibrary.from_folder(args.objects) if args.objects else None
    if library is not None:
        log.info(
            "--objects: %d meshes usable, %d skipped (listed in the shard manifest)",
            len(library.meshes),
            len(library.skipped),
        )
    total = len(shard_indices(args.n, shard))
    counts = {"written": 0, "skipped": 0, "rejected": 0, "failed": 0, "views": 0}
    t0 = time.perf_counter()
    bar = tqdm(total=total, unit="scene", disable=args.no_progress, dynamic_ncols=True)
    for res in run_synth(config, out, args.n, args.seed, shard, args.workers, library, args.flat):
        counts[res.status] += 1
        counts["views"] += res.views
        el = max(time.perf_counter() - t0, 1e-9)
        bar.set_postfix(
            views_per_min=f"{60 * counts['views'] / el:.1f}",
            rejected=counts["rejected"] + counts["failed"],
        )
        bar.update(1)
    bar.close()
    secs = time.perf_counter() - t0
    _write_manifest(out, shard, args, config, counts, library, secs)
    log.info("synth: %s in %.1f s", counts, secs)
    if counts["rejected"] or counts["failed"]:
        log.error(
            "%d scene(s) rejected after all attempts and %d failed (see the log above); "
            "the rest are written. Rerun the same command to retry only those, or relax "
            "--max-objects",
            counts["rejected"],
            counts["failed"],
        )
        return 1
    return 0
