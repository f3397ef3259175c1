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
from real2sim.backends import geometric  # noqa: F401,E402
