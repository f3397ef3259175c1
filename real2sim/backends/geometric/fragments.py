"""Fragment rule of step 4: small pieces split off an object by the segmentation (a handle, a
rim seen apart) join its body; a free body of a few grams wedged against a neighbour is thrown
out of the scene by the contact solver. Meshes are trimesh, metres, world frame.
"""

from __future__ import annotations

import numpy as np
import trimesh

from real2sim.backends.geometric.config import FragmentConfig
from real2sim.reconstruction import ReconstructedObject

__all__ = ["join_fragments"]

_DEFAULT = FragmentConfig()


def join_fragments(
    objects: list[ReconstructedObject], cfg: FragmentConfig = _DEFAULT
) -> list[ReconstructedObject]:
    """Join each object smaller than ``cfg.volume`` [m^3] to the nearest larger object within
    ``cfg.gap`` [m] of its surface (its mesh added as a second component, its pixels to the
    mask; the host is changed in place); returns the objects left, in their order (names
    unchanged). An object's volume is its mesh's where watertight, else its bounding box's."""
    volume, gap = cfg.volume, cfg.gap

    def vol(o):
        return abs(o.mesh.volume) if o.mesh.is_watertight else float(np.prod(o.mesh.extents))

    big = [o for o in objects if vol(o) >= volume]
    if len(big) == len(objects) or not big:
        return objects
    keep = list(big)
    for o in objects:
        if vol(o) >= volume:
            continue
        lo, hi = o.mesh.bounds
        d = [np.inf] * len(big)
        for k, b in enumerate(big):  # surface distance, for the hosts whose box is near
            blo, bhi = b.mesh.bounds
            if (blo - gap <= hi).all() and (lo <= bhi + gap).all():
                d[k] = float(trimesh.proximity.closest_point(b.mesh, o.mesh.vertices)[1].min())
        k = int(np.argmin(d))
        if d[k] > gap:
            keep.append(o)  # on its own: a small object, not a piece
            continue
        host = big[k]
        host.mesh = trimesh.util.concatenate([host.mesh, o.mesh])
        if host.pixel_mask is not None and o.pixel_mask is not None:
            host.pixel_mask = host.pixel_mask | o.pixel_mask
    keep.sort(key=lambda o: objects.index(o))
    return keep
