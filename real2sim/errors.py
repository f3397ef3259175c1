"""One exception base for the package. Messages say what was expected, what was found, and the fix."""


class Real2SimError(Exception):
    """Base class of every error real2sim raises on purpose. The CLI prints it and exits 2."""


class InputError(Real2SimError):
    """The user's input (files, flags, parameters) is unusable as given."""


class ReconstructionError(Real2SimError):
    """A backend could not produce a reconstruction from a valid observation."""


class ConversionError(Real2SimError):
    """Mesh repair, convex decomposition or MJCF compilation failed."""


class OutputError(Real2SimError):
    """The output location cannot be written (exists and is locked, not writable, ...)."""
