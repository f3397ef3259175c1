"""What every backend returns, and the backend registry.

Every backend maps an :class:`~real2sim.observation.Observation` to one or more
:class:`Reconstruction` samples with the same layout, so conversion, evaluation and planning never
know which backend ran.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
import trimesh

from real2sim.errors import InputError
from real2sim.observation import Observation


@dataclass
class ReconstructedObject:
    """One movable object.

    Attributes:
        name: stable name, ``object_00``, ``object_01``, ... (same physical object, same name
            across samples).
        mesh: watertight triangle mesh, metres, world frame.
        rgba: (4,) float colour in [0, 1] for the visual geom (from the RGB image).
        pixel_mask: (H, W) bool, the input pixels this object explains (None if unknown).
        uncertainty: optional per-object summary of hidden-geometry variation across samples.
    """

    name: str
    mesh: trimesh.Trimesh
    rgba: np.ndarray = field(default_factory=lambda: np.array([0.6, 0.6, 0.6, 1.0]))
    pixel_mask: np.ndarray | None = None
    uncertainty: dict | None = None

    @property
    def pixels(self) -> int:
        return 0 if self.pixel_mask is None else int(self.pixel_mask.sum())


@dataclass
class EnvironmentPart:
    """One fixed environment piece (table top, shelf board, wall, bin floor).

    Attributes:
        name: stable name, ``env_00``, ...
        mesh: watertight mesh, metres, world frame.
        kind: "support" | "wall" | "mesh" (free-form label).
        rgba: (4,) float colour in [0, 1].
        collision: optional convex meshes (world frame) the backend already decomposed the part
            into (e.g. boxes from a voxel grid); conversion then uses them as the collision
            geometry instead of running CoACD on ``mesh``, which stays the visual.
    """

    name: str
    mesh: trimesh.Trimesh
    kind: str = "mesh"
    rgba: np.ndarray = field(default_factory=lambda: np.array([0.55, 0.5, 0.45, 1.0]))
    collision: list[trimesh.Trimesh] | None = None


@dataclass
class Reconstruction:
    """One reconstructed scene sample: fixed environment plus movable objects, world frame."""

    environment: list[EnvironmentPart]
    objects: list[ReconstructedObject]
    backend: str
    seed: int
    info: dict = field(default_factory=dict)


def median_rgba(rgb: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """(4,) colour in [0, 1]: median of ``rgb`` (H, W, 3) uint8 over ``mask``, grey if empty."""
    if mask is None or not np.any(mask):
        return np.array([0.6, 0.6, 0.6, 1.0])
    return np.append(np.median(rgb[mask], axis=0) / 255.0, 1.0)


class Backend(Protocol):
    """A reconstruction backend: ``reconstruct(obs, seed, samples) -> [Reconstruction] * samples``."""

    name: str

    def reconstruct(self, obs: Observation, seed: int = 0, samples: int = 1) -> list[Reconstruction]:
        ...


_REGISTRY: dict[str, Callable[..., Backend]] = {}


def register_backend(name: str):
    """Class decorator: make a backend available as ``get_backend(name)`` and ``--backend name``."""

    def deco(factory):
        _REGISTRY[name] = factory
        return factory

    return deco


def available_backends() -> list[str]:
    from real2sim import backends  # noqa: F401  (imports register the built-ins)

    return sorted(_REGISTRY)


def get_backend(name: str, **kwargs) -> Backend:
    """Instantiate the backend registered under ``name``; unknown names list the valid ones."""
    names = available_backends()
    if name not in _REGISTRY:
        raise InputError(f"Unknown backend {name!r}. Available backends: {names}.")
    return _REGISTRY[name](**kwargs)
