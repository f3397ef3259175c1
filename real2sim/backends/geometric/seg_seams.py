"""Merge rule of the segmentation: two segments that continue one smooth, convex surface across
their seam are one object cut by a colour edge or by sensor-noise creases (a bottle's label
edge, a bag's print, the head and the body of a toy) and merge.

Touching objects meet in a concave valley or across a depth step, and the valley between two
bodies lies deep inside their union's convex hull; one object's pieces meet where the surface
runs on, curved away from the camera, and their union lies on its hull as each piece does.
(The hulls' volumes tell less: a seen shell is thin, and the two halves of a half-cylinder cut
along its axis fill a third of their union's hull.) A seam on a flat face is left alone: two
boxes standing flush, front to front, differ there by colour alone. Labels are (H, W) int,
0 = none; points metres, world frame.
"""

from __future__ import annotations

import numpy as np

from real2sim.backends.geometric.config import SegmentationConfig
from real2sim.backends.geometric.seg_graph import boundary_pairs, order_by_size

__all__ = ["hull_depth", "merge_smooth_seams", "seam_folds"]

_DEFAULT = SegmentationConfig()


def hull_depth(points: np.ndarray, q: float = 90.0, max_points: int = 1500) -> float:
    """How far (N, 3) points [m] lie inside their own convex hull: the ``q``-th percentile of
    each point's distance to the hull's boundary [m] (every ``N // max_points``-th point).

    A convex surface seen from one side lies on its hull (0 up to the sensor's noise); two
    bodies side by side leave the valley between them inside their union's hull. 0 where
    the points span no volume.
    """
    from scipy.spatial import ConvexHull, QhullError

    p = points[:: max(1, len(points) // max_points)]
    if len(p) < 5:
        return 0.0
    try:
        eq = ConvexHull(p).equations  # (F, 4): n . x + d <= 0 inside, |n| = 1
    except QhullError:
        return 0.0
    inside = -(p @ eq[:, :3].T + eq[:, 3])  # (N, F) >= 0
    return float(np.percentile(inside.min(axis=1), q))


def seam_folds(
    fold: np.ndarray,
    i: np.ndarray,
    j: np.ndarray,
    defined: np.ndarray | None = None,
    q: float = 50.0,
) -> tuple[float, float]:
    """How much a seam bends away along (half of) its length, and its median concavity.

    Args:
        fold: (H, W, 2) fold measure (``seg_cues.fold_measure``; > 0 convex, < 0 concave,
            0 where undefined).
        i, j: (P,) flat pixel indices of the seam's pixel pairs, one on each side.
        defined: (H, W) bool, where the fold is defined (the normals are); None: where it is
            not 0 on both axes (a flat face then counts as undefined).

    Returns:
        (convex, concave) over the seam's pixels, where defined: the ``q``-th percentile of
        the larger fold (how much the surface bends away in its more curved direction along
        all but ``q`` % of the seam; a seam over two flat faces that crosses the convex edge
        between them bends away only there) and the median of minus the smaller fold (how much
        it folds towards the camera); (0, 0) where none is defined.
    """
    idx = np.concatenate([i, j])
    f = fold.reshape(-1, 2)[idx]
    f = f[(f != 0).any(axis=1) if defined is None else defined.ravel()[idx]]
    if len(f) == 0:
        return 0.0, 0.0
    return float(np.percentile(f.max(axis=1), q)), float(np.median(-f.min(axis=1)))


def merge_smooth_seams(
    labels: np.ndarray,
    depth: np.ndarray,
    points: np.ndarray,
    fold: np.ndarray,
    cfg: SegmentationConfig = _DEFAULT,
    defined: np.ndarray | None = None,
    fine_fold: np.ndarray | None = None,
) -> np.ndarray:
    """Merge segments joined by a smooth, convex seam into one convex piece.

    Two segments merge when their depth-continuous seam (4-neighbour pixel pairs) is at least
    ``cfg.seam_share`` of the smaller one's boundary and ``cfg.seam_min_pixels`` long, the
    surface along it bends away from the camera by at least ``cfg.seam_convex`` (and by
    ``cfg.seam_convex_fine`` over the crease cue's baseline) and folds
    towards it by less than ``cfg.seam_concave`` (``seam_folds``), and their union lies inside
    its convex hull at most ``cfg.seam_hull_depth`` deeper than the less convex of the two
    alone (``hull_depth``). Longest seams (as a share) first, one merge per segment per round,
    at most ``cfg.seam_rounds`` rounds.

    Args:
        labels: (H, W) int, 0 = none; depth: (H, W) float32 [m].
        points: (H, W, 3) float64 [m]; fold: (H, W, 2) over ``cfg.seam_step`` pixels.
        defined: (H, W) bool, where ``fold`` is defined (see ``seam_folds``).
        fine_fold: (H, W, 2) the fold over fewer pixels (the crease cue's), or None: the
            seam must also bend away at that scale by ``cfg.seam_convex_fine`` (over
            ``seam_step`` pixels the convex edge between two flat faces seen small spreads
            along the whole seam; over fewer, the faces are flat on most of it).

    Returns:
        (H, W) int32 labels 1..M ordered by decreasing pixel count.
    """
    labels = labels.copy()
    if cfg.seam_share >= 1:
        return labels
    depths: dict[int, float] = {}
    for _ in range(cfg.seam_rounds):
        la, lb, cont, i, j = boundary_pairs(labels, depth, cfg)
        n = int(labels.max()) + 1
        boundary = np.bincount(la, minlength=n).astype(float)
        seam = (lb > 0) & cont & (la < lb)  # each unordered pair once
        code = la[seam].astype(np.int64) * n + lb[seam]
        pairs, inv, cnt = np.unique(code, return_inverse=True, return_counts=True)
        share = cnt / np.maximum(np.minimum(boundary[pairs // n], boundary[pairs % n]), 1)
        remap = np.arange(n)
        merged = False
        si, sj = i[seam], j[seam]
        for k in np.argsort(-share, kind="stable"):
            a, b = int(pairs[k] // n), int(pairs[k] % n)
            if share[k] < cfg.seam_share or cnt[k] < cfg.seam_min_pixels:
                continue
            if remap[a] != a or remap[b] != b:
                continue
            convex, concave = seam_folds(fold, si[inv == k], sj[inv == k], defined)
            if convex < cfg.seam_convex or concave >= cfg.seam_concave:
                continue
            if fine_fold is not None:
                fine = seam_folds(fine_fold, si[inv == k], sj[inv == k], defined)[0]
                if fine < cfg.seam_convex_fine:
                    continue
            pa, pb = points[labels == a], points[labels == b]
            for lbl, p in ((a, pa), (b, pb)):
                if lbl not in depths:
                    depths[lbl] = hull_depth(p)
            union = hull_depth(np.concatenate([pa, pb]))
            if union > max(depths[a], depths[b]) + cfg.seam_hull_depth:
                continue
            remap[b] = a
            merged = True
        if not merged:
            break
        labels = remap[labels]
        depths = {k: v for k, v in depths.items() if (remap == k).sum() == 1}
    return order_by_size(labels)
