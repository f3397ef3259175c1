"""Throughput of ``real2sim synth``: views per minute at 320x240 and 640x480.

Runs the real generator (settling, rendering, amodal masks, sensor model, GT writing) on
``--scenes`` mixed-layout scenes with ``--views`` views each (8, as in the paper's 28K scenes /
224K frames), using all cores, in a temporary folder. Also times one scene's stages in-process.

    MUJOCO_GL=egl python benchmarks/bench_synth.py --scenes 8 --views 8
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from real2sim.synth.config import SynthConfig
from real2sim.synth.dataset import run_synth
from real2sim.synth.scene import generate_scene
from real2sim.synth.views import render_views
from real2sim.synth.writer import write_scene


def stage_times(cfg: SynthConfig, seed: int, tmp: str) -> dict:
    t0 = time.perf_counter()
    scene = generate_scene(cfg, 0, seed)
    t1 = time.perf_counter()
    views = render_views(scene, cfg, np.random.default_rng(0))
    t2 = time.perf_counter()
    write_scene(scene, views, os.path.join(tmp, "stage"), cfg.occupancy_resolution)
    t3 = time.perf_counter()
    return {
        "settle_s": t1 - t0,
        "render_s_per_view": (t2 - t1) / cfg.views,
        "write_s": t3 - t2,
        "objects": len(scene.objects),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seed", type=int, default=100)
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}, scenes: {args.scenes}, views/scene: {args.views}")
    for w, h in ((320, 240), (640, 480)):
        cfg = SynthConfig(layout="mixed", width=w, height=h, views=args.views)
        with tempfile.TemporaryDirectory() as tmp:
            st = stage_times(cfg, args.seed, tmp)
            t0 = time.perf_counter()
            res = list(
                run_synth(
                    cfg, os.path.join(tmp, "run"), args.scenes, args.seed, workers=args.workers
                )
            )
            dt = time.perf_counter() - t0
        views = sum(r.views for r in res)
        rejected = sum(r.status == "rejected" for r in res)
        print(
            f"{w}x{h}: {views} views in {dt:.1f} s -> {60 * views / dt:.1f} views/min "
            f"({rejected} scenes rejected); one scene in-process: settle {st['settle_s']:.2f} s "
            f"({st['objects']} objects), render {st['render_s_per_view'] * 1000:.0f} ms/view "
            f"(RGB, depth, ids, amodal masks, sensor), write {st['write_s']:.2f} s"
        )


if __name__ == "__main__":
    main()
