"""Reconstruction backends. Importing this package registers the product's backends
(``geometric``, ``coda``); the evaluation-only baselines (``oracle``, ``visible-only``,
``object-first``, the ``coda-*`` variants) register when :mod:`real2sim.eval.baselines` is
imported. Importing it loads neither torch nor coda_model's networks."""

from real2sim.backends import coda, geometric  # noqa: F401
from real2sim.backends.registry import (  # noqa: F401
    Backend,
    available_backends,
    get_backend,
    register_backend,
)
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, Reconstruction  # noqa: F401
