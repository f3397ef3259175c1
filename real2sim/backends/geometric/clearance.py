"""Clearance rule of step 4: objects are cut clear of the fixed environment.

An object that starts inside a board or wall is ejected by MuJoCo's contact solver at the first
step; the volume the environment parts occupy is removed from it (manifold3d) instead.
"""

from __future__ import annotations

from real2sim.backends.geometric.config import ClearanceConfig
from real2sim.reconstruction import EnvironmentPart, ReconstructedObject, object_name

__all__ = ["clear_of_environment"]

_DEFAULT = ClearanceConfig()


def clear_of_environment(
    objects: list[ReconstructedObject],
    parts: list[EnvironmentPart],
    cfg: ClearanceConfig = _DEFAULT,
) -> None:
    """Remove from each object the volume environment parts occupy, so no object starts
    interpenetrating a board or wall (MuJoCo would eject it). In place; objects that lose more
    than ``cfg.max_lost`` of their volume are dropped, of an object cut in pieces the largest
    piece is kept (if it holds ``cfg.min_piece`` of the volume; else the object is dropped), and
    the objects are renamed ``object_00``... in their order. Objects or parts whose mesh is not
    a manifold are left as they are."""
    from real2sim.errors import ConversionError
    from real2sim.geometry.manifold import from_manifold, to_manifold

    if not parts or not objects:
        return
    try:
        env = to_manifold(parts[0].mesh)
        for p in parts[1:]:
            env = env + to_manifold(p.mesh)
    except ConversionError:
        return
    keep = []
    for o in objects:
        try:
            om = to_manifold(o.mesh)
        except ConversionError:
            keep.append(o)
            continue
        overlap = (om ^ env).volume()
        if overlap < cfg.min_overlap:
            keep.append(o)
            continue
        if overlap > cfg.max_lost * om.volume():
            continue
        # an environment part can cut an object in two (a board through a segment that
        # straddles it): keep the largest piece, as two pieces would share convex parts
        # spanning the cut (through the board)
        pieces = sorted((m for m in (om - env).decompose()), key=lambda m: -m.volume())
        if not pieces or pieces[0].volume() < cfg.min_piece * om.volume():
            continue
        o.mesh = from_manifold(pieces[0])
        keep.append(o)
    for k, o in enumerate(keep):
        o.name = object_name(k)
    objects[:] = keep
