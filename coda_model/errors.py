"""Errors raised by coda_model, all subclasses of :class:`real2sim.errors.Real2SimError`."""

from real2sim.errors import InputError, Real2SimError


class CodaError(Real2SimError):
    """Base class of every error coda_model raises on purpose."""


class ConfigError(CodaError, InputError):
    """An unknown config name or an inconsistent config value."""


class CheckpointError(CodaError):
    """A checkpoint is missing, corrupt, or was written for another model or config."""


class DataError(CodaError, InputError):
    """A dataset directory or a scene in it cannot be used for training."""
