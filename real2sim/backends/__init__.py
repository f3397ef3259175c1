"""Reconstruction backends. Importing this package registers the built-in ones."""

from real2sim.backends.base import (  # noqa: F401
    Backend,
    EnvironmentPart,
    ReconstructedObject,
    Reconstruction,
    available_backends,
    get_backend,
    register_backend,
)
from real2sim.backends import coda, geometric  # noqa: F401,E402
from real2sim.backends import object_first, oracle, visible_only  # noqa: F401,E402
