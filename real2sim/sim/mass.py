"""Mass and inertia of watertight meshes from a uniform density."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from real2sim.errors import ConversionError


@dataclass(frozen=True)
class MassProperties:
    """Attributes:
    mass: [kg].  volume: [m^3].
    com: (3,) centre of mass [m], mesh frame.
    inertia: (3, 3) inertia tensor about the COM [kg m^2], mesh-frame axes.
    """

    mass: float
    volume: float
    com: np.ndarray
    inertia: np.ndarray


def mass_properties(
    mesh: trimesh.Trimesh, density: float, name: str = "mesh", min_mass: float = 1e-3
) -> MassProperties:
    """Uniform-density mass properties of a watertight mesh.

    Args:
        mesh: watertight, outward-oriented, metres.
        density: [kg/m^3] (water = 1000).
        min_mass: lower bound [kg] so tiny slivers stay simulable.
    """
    if density <= 0:
        raise ConversionError(f"{name}: density must be positive kg/m^3, got {density}.")
    vol = float(mesh.volume)
    if not np.isfinite(vol) or vol <= 0:
        raise ConversionError(f"{name}: mesh volume {vol} is not positive; is it watertight?")
    mass = max(density * vol, min_mass)
    scale = mass / vol  # effective density after the floor
    I = np.asarray(mesh.moment_inertia, np.float64) * scale
    I = (I + I.T) / 2
    # guard against round-off making the tensor violate the triangle inequality that MuJoCo
    # checks (principal moments a <= b <= c need a + b >= c): a flat object (a pen lying down,
    # 3 mm thick) has c = a + b up to round-off, and the MJCF's 9 digits round again. Adding the
    # same delta to every moment keeps the axes and leaves a 1e-5 relative margin.
    a, b, c = np.linalg.eigvalsh(I)
    floor = 1e-9 * max(mass, 1e-6)
    delta = max(floor - a, (1 + 1e-5) * c - a - b, 0.0)
    if delta > 0:
        I = I + np.eye(3) * delta
    return MassProperties(
        mass=mass, volume=vol, com=np.asarray(mesh.center_mass, np.float64), inertia=I
    )
