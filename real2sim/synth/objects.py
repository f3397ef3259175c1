"""Drawing the objects of one scene: family, shape, scale, colour and material."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from real2sim.synth.families import make_object
from real2sim.synth.mesh_library import MeshLibrary, scale_to_size
from real2sim.synth.splits import Split


@dataclass(frozen=True)
class ObjectSpec:
    """One object before placement.

    Attributes:
        family: procedural family name or ``mesh:<relpath>`` for a library mesh.
        params: (4,) shape vector u (procedural) or (1,) scale factor (library).
        mesh: watertight trimesh, metres, object frame (origin = centre of mass).
        parts: convex collision parts, tuple of (V, 3) float64 point sets, object frame.
        rgba: (4,) colour in [0, 1].
        specular, shininess: MuJoCo material parameters in [0, 1].
        density: [kg/m^3].
    """

    family: str
    params: tuple
    mesh: trimesh.Trimesh
    parts: tuple
    rgba: tuple
    specular: float
    shininess: float
    density: float


_PALETTE = np.array(
    [
        [0.85, 0.1, 0.1],
        [0.1, 0.45, 0.85],
        [0.95, 0.8, 0.1],
        [0.15, 0.65, 0.2],
        [0.95, 0.5, 0.1],
        [0.55, 0.2, 0.7],
        [0.9, 0.9, 0.88],
        [0.08, 0.08, 0.08],
        [0.6, 0.4, 0.25],
        [0.9, 0.4, 0.6],
        [0.3, 0.75, 0.75],
        [0.5, 0.5, 0.55],
    ]
)


def _colour(rng: np.random.Generator) -> tuple:
    if rng.random() < 0.6:
        c = _PALETTE[rng.integers(len(_PALETTE))] * rng.uniform(0.75, 1.1) + rng.normal(0, 0.04, 3)
    else:
        c = rng.random(3)
    return tuple(float(x) for x in np.clip(c, 0.02, 1.0)) + (1.0,)


def sample_objects(
    n: int,
    families: tuple,
    split: Split,
    rng: np.random.Generator,
    library: MeshLibrary | None = None,
    mesh_fraction: float = 0.5,
    max_extent: float = float("inf"),
) -> list[ObjectSpec]:
    """Draw ``n`` objects.

    Args:
        n: number of objects.
        families: procedural families allowed (before the split filter).
        split: held-out split.
        rng: the scene's generator.
        library: optional user meshes; each object comes from it with prob. ``mesh_fraction``.
        max_extent: objects larger than this [m] are scaled down to fit (e.g. a shelf gap).
    """
    fams = split.families(families)
    lib_names = sorted(library.meshes) if library is not None else []
    out = []
    for _ in range(n):
        if lib_names and (rng.random() < mesh_fraction or not fams):
            fam = lib_names[int(rng.integers(len(lib_names)))]
            mesh = scale_to_size(library.meshes[fam], rng)
            parts = [np.asarray(mesh.convex_hull.vertices)]
            params = (float(mesh.extents.max()),)
        else:
            fam = fams[int(rng.integers(len(fams)))]
            u = split.sample_u(fam, rng)
            mesh, parts = make_object(fam, u, rng)
            params = tuple(float(x) for x in u)
        ext = float(mesh.extents.max())
        if ext > max_extent:  # scale about the centre of mass (the origin): parts stay aligned
            mesh = mesh.copy()
            mesh.apply_scale(max_extent / ext)
            parts = [p * (max_extent / ext) for p in parts]
        out.append(
            ObjectSpec(
                fam,
                params,
                mesh,
                tuple(parts),
                _colour(rng),
                float(rng.uniform(0.0, 0.8)),
                float(rng.uniform(0.0, 0.9)),
                float(rng.uniform(250, 900)),
            )
        )
    return out
