"""The evaluation-only baselines; importing this package registers them into
:mod:`real2sim.backends.registry` beside the product's backends.

    oracle          ground-truth meshes through the same pipeline (harness sanity check)
    visible-only    the observed surfaces, thinly thickened (no completion)
    object-first    ground-truth masks, each object completed alone by the geometric rule
    coda-object-first, coda-{no-matching,genrecon,points3d,neither}
                    the CODA comparisons of the paper (coda_variants)
    coda-rung-*     the oracle ladder: coda with some stages at ground truth (coda_ladder)

:mod:`real2sim.eval.harness` imports this package; ``real2sim scene --backend NAME`` reaches
these names because the CLI imports it too. Importing it needs no torch (the coda variants
load their networks when instantiated, like ``coda``).
"""

from real2sim.eval.baselines import (  # noqa: F401
    coda_ladder,
    coda_variants,
    object_first,
    oracle,
    visible_only,
)
