"""Merge rule of the segmentation: the sheets of a bin or tray that the colour cue cut apart
join again. Labels are (H, W) int, 0 = none; points metres, world frame (+z up).
"""

from __future__ import annotations

import numpy as np

from real2sim.backends.geometric.config import ContainerConfig
from real2sim.backends.geometric.seg_graph import order_by_size

__all__ = ["keep_containers_whole"]


def keep_containers_whole(
    labels: np.ndarray, coarse, points: np.ndarray, cfg: ContainerConfig
) -> np.ndarray:
    """Join again the pieces of a bin or tray that the colour cue cut apart.

    A bin's walls meet in concave corners, each lit differently, so colour edges and creases cut
    it into sheets; each sheet alone is neither a container nor (L-shaped, with its rim) a
    structure piece, and as free bodies they fall and throw the bin's contents about. Where a
    component of the coarse graph (depth continuity and creases only: the segmentation
    without the colour cue) is a container (``structure.container_shell``: the walls and the
    floor of a box), every segment lying on its shell (``cfg.fraction`` of its pixels) joins
    one segment; the objects inside it keep theirs.

    Args:
        labels: (H, W) int32 segments, 0 = none.
        coarse: (ys, xs, comp) of ``seg_graph.pixel_components`` without the colour cue.
        points: (H, W, 3) float64 [m], world frame (+z up).

    Returns:
        (H, W) int32 labels 1..M ordered by decreasing pixel count.
    """
    from real2sim.backends.geometric.structure import container_shell

    ys, xs, comp = coarse
    if len(comp) == 0:
        return labels
    out = labels.copy()
    counts = np.bincount(comp)
    for k in np.nonzero(counts >= cfg.min_points)[0]:
        m = comp == k
        p = points[ys[m], xs[m]]
        shell = container_shell(p, float(np.percentile(p[:, 2], 1)), cfg)
        if shell is None:
            continue
        lab_k = labels[ys[m], xs[m]]
        on = np.bincount(lab_k, weights=shell, minlength=labels.max() + 1)
        tot = np.bincount(lab_k, minlength=labels.max() + 1)
        pieces = [j for j in np.nonzero(tot)[0] if j > 0 and on[j] >= cfg.fraction * tot[j]]
        if len(pieces) > 1:
            out[np.isin(out, pieces)] = pieces[0]
    return order_by_size(out)
