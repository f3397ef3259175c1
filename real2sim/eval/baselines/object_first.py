"""The ``object-first`` baseline: ground-truth 2D instance masks, each object completed alone.

The paper's "GT masks" rows: segmentation errors are removed by giving the backend the
reference visible instance masks, and every object is then completed *independently* by the
geometric backend's completion rule (footprint prism, support to top, free-space carving; see
``real2sim.backends.geometric.completion``). Independence is the object-first property: rule (4),
the Voronoi split of contested hidden space among objects, never applies, because each call
completes one object, so neighbouring completions may overlap. The environment is the geometric
backend's depth-derived one.

Masks come from ``obs.extras["ground_truth"]`` (filled in by the evaluation harness); without
them the backend raises InputError.
"""

from __future__ import annotations

import time
from dataclasses import replace

from real2sim.backends.registry import register_backend
from real2sim.errors import ReconstructionError
from real2sim.eval.reference import reference_from_extras
from real2sim.observation import Observation
from real2sim.reconstruction import Reconstruction, object_name


@register_backend("object-first")
class ObjectFirstBackend:
    """GT masks -> independent per-object geometric completion (see module docstring)."""

    name = "object-first"
    needs_ground_truth = True

    def __init__(self, config=None, min_pixels: int = 10):
        from real2sim.backends.geometric import GeometricConfig

        self.config = config or GeometricConfig()
        self.min_pixels = int(min_pixels)

    def reconstruct(
        self, obs: Observation, seed: int = 0, samples: int = 1
    ) -> list[Reconstruction]:
        from real2sim.backends.geometric import environment_model, objects_from_masks

        ref = reference_from_extras(obs, self.name)
        cfg = replace(self.config, environment=replace(self.config.environment, seed=seed))
        t0 = time.perf_counter()
        env = environment_model(obs, cfg)
        t1 = time.perf_counter()
        objects = []
        for o in ref.objects:
            if o.visible_pixels < self.min_pixels:
                continue
            got = objects_from_masks(obs, env, [o.visible_mask], cfg)  # one object at a time
            for ob in got:
                objects.append(replace(ob, name=object_name(len(objects))))
        t2 = time.perf_counter()
        if not env.parts and not objects:
            raise ReconstructionError(
                f"{obs.source}: no environment surface and no object "
                "could be completed from the ground-truth masks."
            )
        info = {"timings": {"environment": t1 - t0, "objects": t2 - t1}}
        rec = Reconstruction(
            environment=env.parts, objects=objects, backend=self.name, seed=seed, info=info
        )
        return [rec] + [
            Reconstruction(rec.environment, rec.objects, rec.backend, seed + k, info)
            for k in range(1, samples)
        ]
