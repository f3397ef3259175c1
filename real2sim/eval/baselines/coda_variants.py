"""The evaluation-only CODA variants, on :class:`real2sim.backends.coda.CodaBackend`.

- ``coda-object-first``: the paper's object-first comparison with ground-truth visible masks.
  One unmasked run gives the environment; then every mask gets its own run with stage 1
  grounded in that mask's pixels only, and the sampled object that best explains the mask's
  observed points is kept. The shipped model is the scene model (no mask-trained object
  model), so this isolates "one object at a time" from "one scene at once", not the paper's
  separately trained object-first network.
- ``coda-<variant>`` for the Table II variants (``no-matching``, ``genrecon``, ``points3d``,
  ``neither``): the same weights with the grounding switched off *at inference* (observed
  initialisation and/or depth-guided feature matching); see :meth:`CodaPipeline.ablate`.
- ``coda-no-fusion``: the samples as decoded, without the observed surface fused in
  (``coda_model/fusion.py``), to measure what the fusion moves.
- ``coda-stage3``: the identity from stage 3's codes (``identity="stage3"``) instead of the lifted
  segmentation that ``coda`` uses, on the decomposition's own environment
  (``environment="solid"``): the ladder's measure of the identity flow.
- ``coda-solid-env``: ``coda`` with the decomposition's own environment solid (its collision
  geometry boxes from the voxel labels) instead of the geometric backend's planes, walls and
  boxes: what the learned environment costs in retention.
- ``coda-nearest``: every hidden cell of the lifted identity goes to the nearest seen instance,
  not to the instance whose geometric completion holds it (``hidden="nearest"``).
- ``coda-unbounded``: hidden cells to the instance whose geometric completion holds them, else to
  the nearest seen instance however far (``hidden="unbounded"``): no cell is left out of the
  objects for lying outside every completion.
- ``coda-no-rest``: the objects' hidden undersides as decomposed, not filled down to what they
  rest on (``rest=False``, ``coda_model/support.py``).
- ``coda-hollow``: the objects' interiors as decomposed, not filled between the seen surface and
  the completed back (``solid=False``, ``coda_model/solidity.py``).
"""

from __future__ import annotations

from coda_model.configs import ABLATIONS
from real2sim.backends.coda import CodaBackend
from real2sim.backends.registry import register_backend
from real2sim.eval.reference import reference_from_extras
from real2sim.observation import Observation
from real2sim.reconstruction import Reconstruction


@register_backend("coda-object-first")
class CodaObjectFirstBackend(CodaBackend):
    """``coda-object-first``: object-first CODA with ground-truth visible masks (evaluation)."""

    name = "coda-object-first"
    needs_ground_truth = True

    def __init__(self, run_dir=None, steps: int | None = None, min_pixels: int = 10):
        super().__init__(run_dir, steps)
        self.min_pixels = int(min_pixels)

    def reconstruct(
        self, obs: Observation, seed: int = 0, samples: int = 1
    ) -> list[Reconstruction]:
        ref = reference_from_extras(obs, self.name)
        masks = [o.visible_mask for o in ref.objects if o.visible_pixels >= self.min_pixels]
        return self.reconstruct_object_first(obs, masks, seed, samples, self.min_pixels)


@register_backend("coda-no-fusion")
class CodaNoFusionBackend(CodaBackend):
    """``coda-no-fusion``: the coda samples as decoded, the observed surface not fused in."""

    name = "coda-no-fusion"

    def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
        super().__init__(run_dir, steps, masks_path, fuse=False)


@register_backend("coda-stage3")
class CodaStage3Backend(CodaBackend):
    """``coda-stage3``: the identity from stage 3's codes instead of the lifted segmentation."""

    name = "coda-stage3"

    def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
        super().__init__(run_dir, steps, masks_path, identity="stage3", environment="solid")


@register_backend("coda-solid-env")
class CodaSolidEnvBackend(CodaBackend):
    """``coda-solid-env``: ``coda`` with the decomposition's own environment solid instead of
    the geometric backend's planes."""

    name = "coda-solid-env"

    def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
        super().__init__(run_dir, steps, masks_path, environment="solid")


@register_backend("coda-nearest")
class CodaNearestBackend(CodaBackend):
    """``coda-nearest``: hidden cells to the nearest seen instance (no completion prior)."""

    name = "coda-nearest"

    def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
        super().__init__(run_dir, steps, masks_path, hidden="nearest")


@register_backend("coda-unbounded")
class CodaUnboundedBackend(CodaBackend):
    """``coda-unbounded``: hidden cells not bounded by the instances' completions."""

    name = "coda-unbounded"

    def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
        super().__init__(run_dir, steps, masks_path, hidden="unbounded")


@register_backend("coda-no-rest")
class CodaNoRestBackend(CodaBackend):
    """``coda-no-rest``: undersides as decomposed, not filled down to their support."""

    name = "coda-no-rest"

    def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
        super().__init__(run_dir, steps, masks_path, rest=False)


@register_backend("coda-hollow")
class CodaHollowBackend(CodaBackend):
    """``coda-hollow``: interiors as decomposed, not filled behind the seen surface."""

    name = "coda-hollow"

    def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
        super().__init__(run_dir, steps, masks_path, solid=False)


def _register_ablation(variant: str) -> None:
    @register_backend(f"coda-{variant}")
    class _Ablated(CodaBackend):
        __doc__ = f"``coda-{variant}``: the coda weights with Table II's {variant!r} grounding."
        name = f"coda-{variant}"

        def __init__(self, run_dir=None, steps: int | None = None, masks_path=None):
            super().__init__(run_dir, steps, masks_path, ablation=variant)

    _Ablated.__name__ = _Ablated.__qualname__ = f"Coda_{variant.replace('-', '_')}"


for _v in ABLATIONS:
    _register_ablation(_v)
