"""The oracle ladder of CODA: each stage scored with the others at ground truth.

Every rung is an evaluation backend ``coda-rung-<name>`` (needs ground truth) that runs the coda
pipeline with some stages replaced by the truth (:meth:`coda_model.pipeline.CodaPipeline.run`,
``from_truth``); the harness scores it like any backend, so the rungs, ``coda`` and
``geometric`` are comparable figure by figure. ``benchmarks/coda_ladder.py`` runs the ladder
and prints the table. A change to one stage is judged by the rung that isolates it.

=============== ========== ========== ============== ======== =====================================
rung            stage 1    stage 2    identity       fused    isolates
=============== ========== ========== ============== ======== =====================================
``gt``          truth      truth      truth codes    no       the representation (grids, meshing)
``gt-split``    truth      truth      truth -> split no       the split of stage 3's codes
``s1``          sampled    truth      truth codes    no       stage 1
``s2``          truth      sampled    truth codes    no       stage 2 (the shape flow)
``s2-fused``    truth      sampled    truth codes    yes      stage 2 with the seen surface kept
``s12-fused``   sampled    sampled    truth codes    yes      the geometry of the whole pipeline
``s3``          truth      truth      sampled        no       stage 3 and the split
``lifted-gt``   sampled    sampled    lifted GT mask yes      lifting an image labelling (true
                                                              visible masks) into the solid
=============== ========== ========== ============== ======== =====================================

Every rung keeps the decomposition's own environment solid (``environment="solid"``), so a rung
measures the model alone. ``coda-stage3`` (everything sampled, fused), ``coda-solid-env`` (stages
1 and 2 sampled, the identity lifted from the image's mask-free segmentation, fused) and
``coda`` (the same on the geometric backend's planes) are the ladder's top rungs.
"""

from __future__ import annotations

import numpy as np

from real2sim.backends.coda import CodaBackend, labels_from_masks
from real2sim.backends.registry import register_backend
from real2sim.errors import InputError
from real2sim.eval.reference import reference_from_extras
from real2sim.observation import Observation

#: rung -> (stages taken from the truth, observed surface fused); ``lifted-gt`` also takes the
#: identity from the true visible masks (see :data:`LIFTED_FROM_GT`)
RUNGS: dict[str, tuple[tuple[str, ...], bool]] = {
    "gt": (("occ", "shape", "id"), False),
    "gt-split": (("occ", "shape", "id-split"), False),
    "s1": (("shape", "id"), False),
    "s2": (("occ", "id"), False),
    "s2-fused": (("occ", "id"), True),
    "s12-fused": (("id",), True),
    "s3": (("occ", "shape"), False),
    "lifted-gt": ((), True),
}
LIFTED_FROM_GT = {"lifted-gt"}


class CodaRungBackend(CodaBackend):
    """One rung of the ladder: the coda pipeline with ``from_truth`` stages at ground truth."""

    needs_ground_truth = True
    keeps_observed_surface = False  # a rung scores the model's stages, not the shared pass
    rung = ""

    def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
        from_truth, fuse = RUNGS[self.rung]
        super().__init__(run_dir, steps, masks_path, fuse=fuse, environment="solid")
        self.name = f"coda-rung-{self.rung}"
        self.from_truth = from_truth

    def run_options(self, obs: Observation, samples: int = 1, seed: int = 0) -> dict:
        from coda_model.data import truth_grids
        from coda_model.representation import object_order

        ref = reference_from_extras(obs, self.name)
        if not ref.environment:
            raise InputError(
                f"{self.name} needs the reference environment (synthetic views have it; "
                f"BOP datasets do not): evaluate the ladder on `--data fixed-small`."
            )
        if self.rung in LIFTED_FROM_GT:  # identity from the true visible masks
            return {
                "pixel_labels": labels_from_masks(obs.depth, [o.visible_mask for o in ref.objects])
            }
        cents = np.array([o.mesh.centroid for o in ref.objects]).reshape(-1, 3)
        order = object_order(cents, obs.T_wc[:3, 3]) if len(cents) else []
        truth = truth_grids(
            ref.environment, [ref.objects[i].mesh for i in order], obs.workspace, self.pipeline.cfg
        )
        return {"truth": truth, "from_truth": self.from_truth}


def _register(rung: str) -> None:
    name = f"coda-rung-{rung}"

    @register_backend(name)
    class _Rung(CodaRungBackend):
        __doc__ = f"``{name}``: the ladder rung {rung!r} (stages from truth: {RUNGS[rung][0]})."

    _Rung.rung = rung
    _Rung.name = name
    _Rung.__name__ = _Rung.__qualname__ = f"CodaRung_{rung.replace('-', '_')}"


for _r in RUNGS:
    _register(_r)
