"""The ``oracle`` backend: ground-truth meshes through the same pipeline (harness sanity check).

It returns the reference objects' meshes (world frame) and the reference environment as a
:class:`~real2sim.reconstruction.Reconstruction`, so conversion, association, F-scores and
retention run exactly as for a real backend. Expected on synthetic data: F near 1 and retention
near 1; anything less is a bug in the harness or the conversion.

Ground truth comes from ``obs.extras["ground_truth"]`` (read by
:func:`~real2sim.eval.reference.reference_from_extras`): a
:class:`real2sim.eval.reference.ReferenceScene` (the evaluation harness fills it in) or a synthetic
``real2sim.synth.ground_truth.GroundTruth``. Where the reference has no environment (BOP
datasets), the geometric backend's depth-derived support slabs are used, as the paper shares
depth-derived supports between methods.
"""

from __future__ import annotations

import numpy as np

from real2sim.backends.registry import register_backend
from real2sim.eval.reference import reference_from_extras
from real2sim.observation import Observation
from real2sim.reconstruction import (
    EnvironmentPart,
    ReconstructedObject,
    Reconstruction,
    env_name,
    median_rgba,
    object_name,
)


@register_backend("oracle")
class OracleBackend:
    """Ground-truth meshes as a Reconstruction (see module docstring).

    Every reference object becomes ``object_NN`` (reference order, fully occluded ones included:
    objects resting on them need them in the simulation). Deterministic; ``samples`` copies.
    """

    name = "oracle"
    needs_ground_truth = True
    keeps_observed_surface = False  # the reference itself: not snapped to the noisy depth

    def reconstruct(
        self, obs: Observation, seed: int = 0, samples: int = 1
    ) -> list[Reconstruction]:
        ref = reference_from_extras(obs, self.name)
        objects = [
            ReconstructedObject(
                name=object_name(i),
                mesh=o.mesh.copy(),
                rgba=median_rgba(obs.rgb, o.visible_mask),
                pixel_mask=np.asarray(o.visible_mask, bool),
            )
            for i, o in enumerate(ref.objects)
        ]
        if ref.environment:
            env = [
                EnvironmentPart(name=env_name(j), mesh=m.copy(), kind="mesh")
                for j, m in enumerate(ref.environment)
            ]
        else:
            from real2sim.backends.geometric import environment_model

            env = environment_model(obs).parts
        info = {"reference_objects": [o.name for o in ref.objects]}
        return [
            Reconstruction(
                environment=env, objects=objects, backend=self.name, seed=seed + k, info=info
            )
            for k in range(samples)
        ]
