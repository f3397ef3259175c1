"""CODA model benchmark on this machine: inference time per stage (1 and K samples) and training
throughput per stage, for a config preset (default ``cpu``) and its default step counts.

    python benchmarks/bench_coda.py --config cpu --samples 1 8 --train-steps 5

Weights are random (heads included, so every operation runs); stages 2-3 run on the active
sites of a primitive scene's ground-truth occupancy, so N (tokens) is that of a real table
scene, not of a random stage-1 output. Runtime does not depend on the weights' values otherwise.
Prints a JSON summary; ``--json PATH`` also writes it.
"""

from __future__ import annotations

import os

# two OpenMP threads that spin-wait on a shared, loaded 2-core machine run ~8x slower (measured)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import tempfile
import time

import torch

from coda_model.configs import get_config
from coda_model.data import build_example
from coda_model.models import count_parameters
from coda_model.observe import prepare_observation
from coda_model.pipeline import CodaPipeline
from coda_model.synthetic import primitive_scene
from coda_model.synthetic import random_pipeline as _random_pipeline
from coda_model.train import Trainer


def random_pipeline(cfg) -> CodaPipeline:
    return _random_pipeline(cfg, std=0.02)


class Clock:
    """Wall and process-CPU seconds per named step (CPU time ~ wall time on an idle machine
    for one thread; on a shared machine it is the better estimate of the compute)."""

    def __init__(self):
        self.wall, self.cpu = {}, {}
        self._w, self._c = time.perf_counter(), time.process_time()

    def tick(self, name):
        w, c = time.perf_counter(), time.process_time()
        self.wall[name], self.cpu[name] = w - self._w, c - self._c
        self._w, self._c = w, c


@torch.no_grad()
def time_inference(pipe: CodaPipeline, gt, ex, k: int, repeats: int) -> dict:
    obs = gt.observation
    seeds = list(range(k))
    best = None
    for rep in range(repeats + 1):  # first round is warm-up
        clk = Clock()
        arrays = prepare_observation(obs, pipe.cfg)
        batch = pipe.observation_batch(arrays)  # shared by the k samples
        clk.tick("prepare")
        pipe.sample_occupancy(batch, arrays, seeds)
        clk.tick("occupancy")
        omega = torch.from_numpy(ex.omega)[None].repeat(k, 1, 1, 1)
        sites = pipe.active_sites(omega)
        z = pipe.sample_shape(batch, sites, obs, seeds)
        clk.tick("shape")
        a = pipe.sample_identity(batch, sites, z, seeds)
        clk.tick("identity")
        n = len(ex.coords)
        for i in range(k):
            coords = sites["coords"][i, :n].numpy()
            mesh = pipe.decode_shape(coords, z[i, :n], obs.workspace)
            pipe.decompose(mesh, coords, a[i, :n], obs.workspace)
        clk.tick("decode")
        clk.wall["total"], clk.cpu["total"] = sum(clk.wall.values()), sum(clk.cpu.values())
        if rep and (best is None or clk.wall["total"] < best.wall["total"]):
            best = clk
    return {
        "wall_s": {key: round(v, 3) for key, v in best.wall.items()},
        "cpu_s": {key: round(v, 3) for key, v in best.cpu.items()},
    }


def time_training(cfg, examples, steps: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as run:
        vaes = {}
        for stage in ("vae-occ", "vae-shape", "vae-id", "occ", "shape", "id"):
            tr = Trainer(stage, cfg, examples, run, steps=steps + 1, vaes=vaes or None)
            tr.train_step()  # warm-up
            c, p = time.perf_counter(), time.process_time()
            for _ in range(steps):
                tr.train_step()
            dt, dp = time.perf_counter() - c, time.process_time() - p
            out[stage] = {
                "samples_per_s": round(steps * tr.tc.batch_size / dt, 3),
                "samples_per_cpu_s": round(steps * tr.tc.batch_size / dp, 3),
                "step_s": round(dt / steps, 4),
                "batch": tr.tc.batch_size,
                "params": count_parameters(tr.model),
            }
            if stage.startswith("vae"):
                vaes[stage] = tr.model.eval()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="cpu")
    ap.add_argument("--samples", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--train-steps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = get_config(args.config)
    gt = primitive_scene(0, n_objects=5, width=320, height=240)
    ex = build_example(gt, cfg)
    pipe = random_pipeline(cfg)
    result = {
        "config": cfg.name,
        "threads": args.threads,
        "load_avg": os.getloadavg(),
        "tokens": {"occ": cfg.latent_resolution**3, "shape/id": len(ex.coords)},
        "steps": {s: cfg.flow(s).steps for s in ("occ", "shape", "id")},
        "solver": {s: cfg.flow(s).solver for s in ("occ", "shape", "id")},
        "inference": {},
    }
    for k in args.samples:
        result["inference"][str(k)] = time_inference(pipe, gt, ex, k, args.repeats)
    if args.train_steps > 0:
        exs = [ex] + [
            build_example(primitive_scene(s, n_objects=5, width=320, height=240), cfg)
            for s in (1, 2, 3)
        ]
        result["training"] = time_training(cfg, exs, args.train_steps)
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
