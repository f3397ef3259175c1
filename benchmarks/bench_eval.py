"""Timing of the evaluation metrics on this machine (a figure, not a test).

    python benchmarks/bench_eval.py

Prints seconds per call of: surface sampling + complete F-score for a 10 cm object at the default
density, rasterising a 10-object scene at 640x480, and D_vis/D_hid of 8 samples.
"""

from __future__ import annotations

import time

import numpy as np
import trimesh

from real2sim.camera import intrinsics_matrix, look_at
from real2sim.eval.diversity import sample_diversity
from real2sim.eval.fscore import SamplingConfig, surface_fscores
from real2sim.eval.raster import rasterize


def _time(fn, n=3):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main() -> None:
    K = intrinsics_matrix(615.0, 615.0, 319.5, 239.5)
    T = look_at([0.0, -0.6, 0.5], [0.0, 0.0, 0.05])
    a = trimesh.creation.icosphere(4, radius=0.05).apply_translation([0, 0, 0.05])
    b = trimesh.creation.box((0.1, 0.1, 0.1)).apply_translation([0.003, 0, 0.05])
    for dens in (2.5e5, 1e6, 4e6):
        cfg = SamplingConfig(density=dens)
        f = surface_fscores(b, a, (0.005, 0.01), cfg)
        s = _time(lambda cfg=cfg: surface_fscores(b, a, (0.005, 0.01), cfg))
        print(
            f"complete F (box vs sphere, density {dens:.1e}/m^2): F@5 {f[0].f:.4f} "
            f"F@10 {f[1].f:.4f}  {s * 1e3:.1f} ms"
        )
    rng = np.random.default_rng(0)
    objs = [
        trimesh.creation.icosphere(3, radius=0.04).apply_translation(
            [rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 0.04]
        )
        for _ in range(10)
    ]
    table = trimesh.creation.box((1.0, 1.0, 0.04)).apply_translation([0, 0, -0.02])
    s = _time(lambda: rasterize(objs + [table], list(range(11)), K, T, 640, 480))
    print(f"rasterize 10 objects + table at 640x480: {s * 1e3:.1f} ms")
    depth = rasterize(objs + [table], list(range(11)), K, T, 640, 480).depth
    samples = [objs[0].copy().apply_scale(1 + 0.05 * k) for k in range(8)]
    s = _time(lambda: sample_diversity(samples, depth, K, T), n=1)
    print(f"D_vis/D_hid of 8 samples (1/64 m voxels): {s * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
