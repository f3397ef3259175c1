"""Merge rule of the segmentation: a segment that another encloses (a label, a logo, a shaded
face cut off by the colour cue) or whose cavity it is (the inside of a bowl or a cup cut off by
its creases) joins it. Labels are (H, W) int, 0 = none; points metres, world frame (+z up).
"""

from __future__ import annotations

import numpy as np

from real2sim.backends.geometric.config import SegmentationConfig
from real2sim.backends.geometric.seg_graph import boundary_pairs, order_by_size

__all__ = ["inside_cavity", "merge_enclosed"]

_DEFAULT = SegmentationConfig()


def inside_cavity(a: np.ndarray, b: np.ndarray, share: float = 0.9) -> bool:
    """Whether (Na, 3) points ``a`` [m, world frame, +z up] lie below the rim of (Nb, 3) points
    ``b`` (their 95th-percentile height under b's 98th) and, for ``share`` of them, over b's
    footprint (the convex hull of b's xy): the inside of a bowl or a cup seen from above."""
    from scipy.spatial import Delaunay, QhullError

    if np.percentile(a[:, 2], 95) >= np.percentile(b[:, 2], 98):
        return False
    bxy = b[:: max(1, len(b) // 2000), :2]
    try:
        tri = Delaunay(bxy)
    except QhullError:
        return False
    axy = a[:: max(1, len(a) // 2000), :2]
    return bool((tri.find_simplex(axy) >= 0).mean() >= share)


def merge_enclosed(
    labels: np.ndarray,
    depth: np.ndarray,
    crease: np.ndarray,
    cfg: SegmentationConfig = _DEFAULT,
    points: np.ndarray | None = None,
) -> np.ndarray:
    """Merge each segment that another one encloses into it (a label, a logo, a shaded face
    split off by the colour cue; the inside of a bowl or a cup split off by its creases).

    A segment is enclosed by a neighbour when at least ``cfg.enclosed`` of its boundary (4-
    neighbour pixel pairs to other labels, to unlabelled pixels and across depth jumps) is a
    smooth, depth-continuous contact with that neighbour: neither pixel in a concave crease
    (an object standing in a bowl or on a box meets it in a crease). Two objects side by side
    each show the camera most of their outline against other things, so neither is enclosed.
    Smallest segments first, repeated until none is enclosed.

    The inside of an open container meets its rim in creases and across depth jumps: a segment
    whose boundary is at least ``cfg.cavity`` contact of any kind with one larger neighbour,
    lying below that neighbour's rim and over its footprint (``inside_cavity``), is that
    neighbour's inside and merges too (an object standing in a bowl rises above its rim).

    Args:
        labels: (H, W) int32, 0 = none; depth: (H, W) float32 [m]; crease: (H, W) bool.
        points: (H, W, 3) float64 [m], world frame (+z up); enables the cavity rule.

    Returns:
        (H, W) int32 labels 1..M ordered by decreasing pixel count.
    """
    labels = labels.copy()
    cflat = crease.ravel()
    for _ in range(cfg.enclosed_rounds):
        la, lb, cont, i, j = boundary_pairs(labels, depth, cfg)
        if len(la) == 0:
            break
        n = int(labels.max()) + 1
        boundary = np.bincount(la, minlength=n).astype(float)
        smooth = (lb > 0) & cont & ~cflat[i] & ~cflat[j]
        code = la[smooth].astype(np.int64) * n + lb[smooth]
        pairs, cnt = np.unique(code, return_counts=True)
        sizes = np.bincount(labels.ravel(), minlength=n)
        remap = np.arange(n)
        merged = False
        for k in np.argsort(cnt / boundary[pairs // n])[::-1]:
            a, b = int(pairs[k] // n), int(pairs[k] % n)
            if cnt[k] < cfg.enclosed * boundary[a] or sizes[a] > sizes[b]:
                continue
            if remap[a] != a or remap[b] != b:  # one merge per segment per round
                continue
            remap[a] = b
            merged = True
        if points is not None and cfg.cavity < 1:
            code = la[lb > 0].astype(np.int64) * n + lb[lb > 0]
            pairs, cnt = np.unique(code, return_counts=True)
            for k in np.argsort(cnt / boundary[pairs // n])[::-1]:
                a, b = int(pairs[k] // n), int(pairs[k] % n)
                if cnt[k] < cfg.cavity * boundary[a] or sizes[a] > sizes[b]:
                    continue
                if remap[a] != a or remap[b] != b or (remap == a).sum() > 1:
                    continue
                if inside_cavity(points[labels == a], points[labels == b]):
                    remap[a] = b
                    merged = True
        if not merged:
            break
        labels = remap[labels]
    return order_by_size(labels)
