"""Time per stage of `real2sim scene` (cold and warm CoACD cache), wall and CPU seconds.

    python benchmarks/bench_scene.py [--repeat 3] [--scale 2] [--backend coda|geometric] [INPUT ...]

INPUT: RGB-D folders or capture folders (anything ``real2sim eval --data`` finds, e.g. the UCN
frames in ../shared/real_rgbd/ucn_demo/data/demo); default: the shipped examples. ``--scale 2``
resizes every input first (colour bilinear, depth nearest, intrinsics scaled): a 640x480 real
frame becomes a 1280x960 one, for the HD figures. ``--limit N`` keeps the first N captures.
Prints a table; the targets (issue 17) are <= 8 s for 1280x720 and <= 5 s for 640x480 on this
2-core CPU, cold cache. "cpu" is the process's own CPU time: on a machine shared with other work
the wall time grows, the CPU time much less.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def scaled(obs, s: float):
    """``obs`` resized by ``s`` (colour bilinear, depth nearest, K scaled about pixel centres)."""
    import dataclasses

    import cv2

    if s == 1:
        return obs
    h, w = obs.depth.shape
    size = (round(w * s), round(h * s))
    K = obs.K.copy()
    K[:2] *= s
    K[:2, 2] += (s - 1) / 2
    return dataclasses.replace(
        obs,
        rgb=cv2.resize(obs.rgb, size, interpolation=cv2.INTER_LINEAR),
        depth=cv2.resize(obs.depth, size, interpolation=cv2.INTER_NEAREST),
        K=K,
    )


def run_once(load, out_dir: Path, scale: float, backend: str) -> dict:
    from real2sim.scene import make_scene

    t0, c0 = time.perf_counter(), time.process_time()
    obs = scaled(load(), scale)
    t_load = time.perf_counter() - t0
    res = make_scene(obs, out_dir / "scene.xml", backend=backend)
    t = {
        "load": t_load,
        **{k: res.timings[k] for k in ("reconstruct", "repair", "decompose", "write")},
    }
    t["total"] = time.perf_counter() - t0
    t["cpu"] = time.process_time() - c0  # this process; CoACD workers add their own
    t["objects"] = len(res.manifest["objects"])
    t["size"] = f"{obs.depth.shape[1]}x{obs.depth.shape[0]}"
    return t


def inputs(paths: list[Path], limit: int | None) -> list[tuple[str, object]]:
    """(name, zero-argument loader) per input: an RGB-D folder, or every capture in a folder."""
    from real2sim.eval.captures import list_captures

    out = []
    for p in paths:
        caps = list_captures(p)
        out += [(c.capture_id if len(caps) > 1 else p.name, c.load) for c in caps]
    return out[:limit] if limit else out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "examples",
        nargs="*",
        type=Path,
        default=[ROOT / "examples/data/table_example", ROOT / "examples/data/shelf_example"],
    )
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scale", type=float, default=1.0, help="resize every input first")
    ap.add_argument("--backend", default="coda", help="default: real2sim scene's (coda)")
    ap.add_argument("--limit", type=int, default=None, help="first N captures only")
    ap.add_argument("--cold-only", action="store_true", help="skip the warm-cache rows")
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}, backend {args.backend}, scale {args.scale}")
    print(
        "| input | size | cache | load | reconstruct | repair | decompose | write | total [s] "
        "| cpu [s] | objects |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, load in inputs(args.examples, args.limit):
        for cache in ("cold",) if args.cold_only else ("cold", "warm"):
            rows = []
            with tempfile.TemporaryDirectory() as cdir:
                os.environ["REAL2SIM_CACHE"] = cdir
                if cache == "warm":
                    run_once(load, Path(tempfile.mkdtemp()), args.scale, args.backend)
                for _ in range(args.repeat):
                    if cache == "cold":
                        for f in Path(cdir).rglob("*.npz"):
                            f.unlink()
                    rows.append(run_once(load, Path(tempfile.mkdtemp()), args.scale, args.backend))
            med = {k: statistics.median(r[k] for r in rows) for k in rows[0] if k != "size"}
            print(
                f"| {name} | {rows[0]['size']} | {cache} | {med['load']:.2f} | "
                f"{med['reconstruct']:.2f} | {med['repair']:.2f} | {med['decompose']:.2f} | "
                f"{med['write']:.2f} | {med['total']:.2f} | {med['cpu']:.2f} | "
                f"{int(med['objects'])} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
