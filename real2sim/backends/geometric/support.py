"""Support rules of step 4: what each object rests on.

An object rests on the highest support plane seen below it (``support_below``), on another
object (``rests_on_other_object``), or, where neither holds and its base floats, on a support
slab inferred under it (``inferred_support``), unless other objects fill that slab
(``occupied_fraction``). Meshes are trimesh, metres, world frame (+z up).
"""

from __future__ import annotations

import numpy as np
import trimesh

from real2sim.backends.geometric.config import GeometricConfig, SupportConfig
from real2sim.backends.geometric.planes import EnvPlane
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, env_name

__all__ = [
    "add_inferred_supports",
    "inferred_support",
    "occupied_fraction",
    "rests_on_other_object",
    "support_below",
]

_DEFAULT = SupportConfig()


def support_below(
    planes: list[EnvPlane], points: np.ndarray, clearance: float, cfg: SupportConfig = _DEFAULT
) -> tuple[float, int | None]:
    """The support under (N, 3) points [m], world frame: (top height [m], plane index or None).

    The highest support plane below the points (its height at most their 1st-percentile z plus
    ``2 * clearance + cfg.below_slack``) whose patch contains their centroid (within
    ``cfg.patch_margin``); else the highest support plane below them at all (the object
    overhangs its patch, which is then grown under it); else the points' lowest z (no support
    was seen).
    """
    zmin = float(np.percentile(points[:, 2], 1))
    cxy = points[:, :2].mean(axis=0)[None]
    below = [
        (p.height, i)
        for i, p in enumerate(planes)
        if p.kind == "support" and p.height <= zmin + 2 * clearance + cfg.below_slack
    ]
    inside = [(h, i) for h, i in below if planes[i].contains_xy(cxy, margin=cfg.patch_margin)[0]]
    if inside:
        return max(inside)
    if below:
        return max(below)
    return zmin, None


def rests_on_other_object(
    obj: ReconstructedObject, objects: list[ReconstructedObject], cfg: SupportConfig = _DEFAULT
) -> bool:
    """Whether ``obj`` rests on another object: of the vertices of its base (within
    ``cfg.base_band`` [m] of its lowest point), at least ``cfg.stack_fraction`` have another
    object's surface within ``cfg.stack_gap`` [m] of their height straight below them (a
    downward ray from ``stack_gap`` above each).

    A ray, not the other object's bounding box: an object inside a bin that was segmented as one
    free object stands on the bin's floor, far below the bin's top, and an inferred support
    there would sit inside the bin (the soak's container scenes threw bins off the table).
    """
    gap, min_fraction = cfg.stack_gap, cfg.stack_fraction
    v = np.asarray(obj.mesh.vertices)
    lo, hi = obj.mesh.bounds
    base = v[v[:, 2] < lo[2] + cfg.base_band]
    if len(base) == 0:
        return False
    origins = base + [0.0, 0.0, gap]
    down = np.tile([0.0, 0.0, -1.0], (len(origins), 1))
    for o in objects:
        if o is obj:
            continue
        olo, ohi = o.mesh.bounds
        if not ((olo[:2] < hi[:2]).all() and (ohi[:2] > lo[:2]).all() and olo[2] < lo[2] + gap):
            continue
        locs, ray_idx, _ = o.mesh.ray.intersects_location(origins, down, multiple_hits=False)
        if len(ray_idx) == 0:
            continue
        near = np.abs(locs[:, 2] - base[ray_idx, 2]) < gap
        if near.sum() >= max(1, min_fraction * len(base)):
            return True
    return False


def occupied_fraction(mesh: trimesh.Trimesh, objects: list[ReconstructedObject]) -> float:
    """Fraction of the volume of watertight ``mesh`` that ``objects`` occupy (manifold3d);
    objects whose mesh is not a manifold are left out."""
    from real2sim.errors import ConversionError
    from real2sim.geometry.manifold import to_manifold

    box = to_manifold(mesh)
    lo, hi = mesh.bounds
    taken = 0.0
    for o in objects:
        olo, ohi = o.mesh.bounds
        if (olo > hi).any() or (ohi < lo).any():
            continue
        try:
            taken += (box ^ to_manifold(o.mesh)).volume()
        except ConversionError:
            continue
    return taken / max(box.volume(), 1e-12)


def inferred_support(
    mesh: trimesh.Trimesh,
    parts: list[EnvironmentPart],
    cfg: GeometricConfig,
    others: list[ReconstructedObject] = (),
) -> EnvironmentPart | None:
    """A support slab under an object whose support was not seen (e.g. a shelf board hidden by
    its own clutter): its footprint plus ``cfg.support.footprint_pad`` (half on each side), top
    at the object's base, ``cfg.environment.wall_thickness`` thick, named after the ``parts``
    so far. Completion already put the object's base on this height, so it rests instead of
    falling through.

    None where the ``others`` (the other free objects) fill more than
    ``cfg.support.max_occupied`` of that slab (a 1 cm bin wall under a 12 cm box fills 8%): the
    object leans on them, and a fixed slab inside them would throw them off (the conversion's
    anchors hold it if it slides).
    """
    pad = cfg.support.footprint_pad
    lo, hi = mesh.bounds
    t = cfg.environment.wall_thickness
    ext = [hi[0] - lo[0] + pad, hi[1] - lo[1] + pad, t]
    centre = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] - t / 2]
    box = trimesh.creation.box(
        extents=ext, transform=trimesh.transformations.translation_matrix(centre)
    )
    if others and occupied_fraction(box, others) > cfg.support.max_occupied:
        return None
    return EnvironmentPart(
        name=env_name(len(parts)), mesh=box, kind="support", rgba=np.array([0.6, 0.6, 0.6, 1.0])
    )


def add_inferred_supports(
    objects: list[ReconstructedObject],
    parts: list[EnvironmentPart],
    unsupported: set[str],
    support_z: dict[str, float],
    cfg: GeometricConfig,
) -> None:
    """Append to ``parts`` (in place, in object order) a support inferred under each object
    that floats and rests on no other object.

    An object floats when no support was seen under it (its name in ``unsupported``), or its
    base lies more than ``cfg.support.float_gap`` above the support it was given (a board seen
    edge-on merged into its segment).

    Args:
        support_z: {object name: top height [m] of the support it was completed on}.
    """
    for o in objects:
        base, given = o.mesh.bounds[0, 2], support_z[o.name]
        floats = o.name in unsupported or base > given + cfg.support.float_gap
        if floats and not rests_on_other_object(o, objects, cfg.support):
            support = inferred_support(o.mesh, parts, cfg, [q for q in objects if q is not o])
            if support is not None:
                parts.append(support)
