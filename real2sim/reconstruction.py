"""The data contract every backend returns and every later stage reads.

Every backend maps an :class:`~real2sim.observation.Observation` to one or more
:class:`Reconstruction` samples with the same layout, so conversion, evaluation and planning never
know which backend ran. This module sits at the bottom of the package: it imports nothing of the
backends, the conversion or the evaluation (docs/CONTRACTS.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh


def object_name(k: int) -> str:
    """The stable name of the ``k``-th movable object: ``object_00``, ``object_01``, ..."""
    return f"object_{k:02d}"


def env_name(k: int) -> str:
    """The stable name of the ``k``-th fixed environment part: ``env_00``, ``env_01``, ..."""
    return f"env_{k:02d}"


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
