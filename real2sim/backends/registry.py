"""The backend registry: ``get_backend(name)`` and ``--backend name``.

A backend maps an :class:`~real2sim.observation.Observation` to ``samples``
:class:`~real2sim.reconstruction.Reconstruction` s. The product's backends register when
``real2sim.backends`` is imported; the evaluation-only baselines register when
``real2sim.eval.baselines`` is imported.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from real2sim.errors import InputError
from real2sim.observation import Observation
from real2sim.reconstruction import Reconstruction


class Backend(Protocol):
    """A reconstruction backend: ``reconstruct(obs, seed, samples) -> [Reconstruction] * samples``."""

    name: str

    def reconstruct(
        self, obs: Observation, seed: int = 0, samples: int = 1
    ) -> list[Reconstruction]: ...


_REGISTRY: dict[str, Callable[..., Backend]] = {}


def register_backend(name: str):
    """Class decorator: make a backend available as ``get_backend(name)`` and ``--backend name``."""

    def deco(factory):
        _REGISTRY[name] = factory
        return factory

    return deco


def available_backends() -> list[str]:
    """The registered names, sorted. Importing this module runs ``real2sim.backends`` first
    (its package), which registers the product's backends."""
    return sorted(_REGISTRY)


def get_backend(name: str, **kwargs) -> Backend:
    """Instantiate the backend registered under ``name``; unknown names list the valid ones."""
    names = available_backends()
    if name not in _REGISTRY:
        raise InputError(f"Unknown backend {name!r}. Available backends: {names}.")
    return _REGISTRY[name](**kwargs)
