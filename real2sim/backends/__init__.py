"""Reconstruction backends. Importing this package registers the product's backends."""

from real2sim.backends.registry import (  # noqa: F401
    Backend,
    available_backends,
    get_backend,
    register_backend,
)
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, Reconstruction  # noqa: F401
from real2sim.backends import coda, geometric  # noqa: F401,E402
from real2sim.backends import object_first, oracle, visible_only  # noqa: F401,E402
