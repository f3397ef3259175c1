"""Fragment rule of step 4: small pieces split off an object by the segmentation (a handle, a
rim seen apart; a bag's light top edge or a toy brick's lit stud, cut off by the colour cue)
join its body; a free body of a few grams wedged against a neighbour or balanced on it is thrown
out of the scene by the contact solver or topples. Meshes are trimesh, metres, world frame
(+z up).
"""

from __future__ import annotations

import numpy as np
import trimesh

from real2sim.backends.geometric.config import FragmentConfig
from real2sim.reconstruction import ReconstructedObject

__all__ = ["join_fragments"]

_DEFAULT = FragmentConfig()


def _volume(o: ReconstructedObject) -> float:
    """[m^3] the mesh's volume where watertight, else its bounding box's."""
    return abs(o.mesh.volume) if o.mesh.is_watertight else float(np.prod(o.mesh.extents))


def _join(host: ReconstructedObject, piece: ReconstructedObject) -> None:
    """``piece``'s mesh becomes a second component of ``host``'s, its pixels ``host``'s."""
    host.mesh = trimesh.util.concatenate([host.mesh, piece.mesh])
    if host.pixel_mask is not None and piece.pixel_mask is not None:
        host.pixel_mask = host.pixel_mask | piece.pixel_mask


def join_fragments(
    objects: list[ReconstructedObject],
    cfg: FragmentConfig = _DEFAULT,
    support_z: dict[str, float] | None = None,
) -> list[ReconstructedObject]:
    """Join each piece to the nearest larger object within its gap of its surface (its mesh
    added as a second component, its pixels to the mask; the host is changed in place);
    returns the objects left, in their order (names unchanged).

    A piece is an object smaller than ``cfg.volume`` [m^3] (gap ``cfg.gap`` [m]), or a rider:
    smaller than ``cfg.rider_volume``, with its base more than ``cfg.rider_height`` [m] above
    the support it was completed on (``support_z``: {object name: that support's top height
    [m]}; None: no riders), gap ``cfg.rider_gap``: what stands on no support of its own leans
    on or sits on its host, whose completion leaves room where the piece's pixels were cut
    out. An object's volume is its mesh's where watertight, else its bounding box's."""
    vol = _volume

    def piece_gap(o) -> float | None:
        v = vol(o)
        if v < cfg.volume:
            return cfg.gap
        if support_z is None or v >= cfg.rider_volume or o.name not in support_z:
            return None
        rider = o.mesh.bounds[0, 2] > support_z[o.name] + cfg.rider_height
        return cfg.rider_gap if rider else None

    gaps = [piece_gap(o) for o in objects]
    big = [o for o, g in zip(objects, gaps) if g is None]
    if len(big) == len(objects) or not big:
        return objects
    keep = list(big)
    for o, gap in zip(objects, gaps):
        if gap is None:
            continue
        lo, hi, v = *o.mesh.bounds, vol(o)
        d = [np.inf] * len(big)
        for k, b in enumerate(big):  # surface distance, for the larger hosts whose box is near
            blo, bhi = b.mesh.bounds
            if (blo - gap <= hi).all() and (lo <= bhi + gap).all() and vol(b) > v:
                d[k] = float(trimesh.proximity.closest_point(b.mesh, o.mesh.vertices)[1].min())
        k = int(np.argmin(d))
        if d[k] > gap:
            keep.append(o)  # on its own: a small object, not a piece
            continue
        _join(big[k], o)
    keep.sort(key=lambda o: objects.index(o))
    return keep
