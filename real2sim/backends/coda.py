"""The ``coda`` backend: CODA's three flows (coda_model) behind the common backend interface.

    coda_model.CodaPipeline.run(obs, K, seed) -> K samples, each a scene mesh split into
    environment and object meshes -> K Reconstructions with objects named consistently.

Objects are matched across samples to sample 0 by Hungarian assignment on the distance of their
centroids (samples share the observed surfaces, so the same physical object lands near the same
place); unmatched objects get fresh names after the matched ones. The object meshes of the
split are open where identities meet (geometry is unchanged, as in the paper); conversion
(`real2sim.sim.repair`) closes them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from real2sim.backends.base import (
    EnvironmentPart,
    ReconstructedObject,
    Reconstruction,
    register_backend,
)
from real2sim.errors import InputError
from real2sim.observation import Observation

DEFAULT_RUN = Path(__file__).resolve().parents[2] / "coda_model" / "weights" / "cpu"
REBUILD = "bash coda_model/weights/train_cpu.sh data/synth_train coda_model/weights/cpu"
STAGES = ("vae-occ", "vae-shape", "vae-id", "occ", "shape", "id")


def match_names(reference: list[np.ndarray], other: list[np.ndarray],
                max_distance: float = 0.05) -> list[int | None]:
    """For each centroid in ``other`` (M, 3) the index of its match in ``reference`` or None.

    Hungarian assignment on centroid distance [m]; pairs farther than ``max_distance`` stay
    unmatched.
    """
    if not reference or not other:
        return [None] * len(other)
    d = np.linalg.norm(np.asarray(other)[:, None] - np.asarray(reference)[None], axis=-1)
    rows, cols = linear_sum_assignment(d)
    out: list[int | None] = [None] * len(other)
    for r, c in zip(rows, cols):
        if d[r, c] <= max_distance:
            out[r] = int(c)
    return out


@register_backend("coda")
class CodaBackend:
    """CODA scene-first completion and decomposition (see module docstring).

    Args:
        run_dir: a training run with all six stages (``<run>/<stage>/``); default the shipped
            checkpoint ``coda_model/weights/cpu`` (or ``$REAL2SIM_CODA_RUN``).
        steps: ODE steps per stage (default: the config's).
        masks_path: not supported here (use ``--backend geometric --masks``).
    """

    name = "coda"

    def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
        if masks_path is not None:
            raise InputError("--masks with --backend coda needs the object-first CODA variant, "
                             "which has no shipped checkpoint; use --backend geometric --masks.")
        run = Path(run_dir or os.environ.get("REAL2SIM_CODA_RUN", DEFAULT_RUN))
        missing = [s for s in STAGES if not (run / s / "config.json").exists()]
        if missing:
            raise InputError(f"CODA checkpoint incomplete in {run}: missing stages {missing} "
                             f"({run / missing[0] / 'config.json'} not found). Rebuild it with "
                             f"`{REBUILD}`, or point REAL2SIM_CODA_RUN at a trained run.")
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
        from coda_model.pipeline import CodaPipeline

        self.pipeline = CodaPipeline.from_run(run, steps=steps)
        self.run_dir = run

    def reconstruct(self, obs: Observation, seed: int = 0, samples: int = 1) -> list[Reconstruction]:
        out = self.pipeline.run(obs, samples=samples, seed=seed)
        ref_centroids: list[np.ndarray] = []
        recs = []
        for k, s in enumerate(out):
            meshes = [m for m in s.objects if len(m.faces)]
            cents = [np.asarray(m.bounds.mean(axis=0)) for m in meshes]
            if k == 0:
                names = [f"object_{i:02d}" for i in range(len(meshes))]
                ref_centroids = cents
            else:
                match = match_names(ref_centroids, cents)
                used = {m for m in match if m is not None}
                extra = iter(i for i in range(len(ref_centroids), 10_000) if i not in used)
                names = [f"object_{m:02d}" if m is not None else f"object_{next(extra):02d}"
                         for m in match]
            objs = [ReconstructedObject(n, m) for n, m in zip(names, meshes)]
            objs.sort(key=lambda o: o.name)
            env = [EnvironmentPart(f"env_{i:02d}", m, "mesh") for i, m in enumerate(s.environment)
                   if len(m.faces)]
            recs.append(Reconstruction(env, objs, self.name, s.seed,
                                       {"timings": s.timings, "run": str(self.run_dir)}))
        return recs
