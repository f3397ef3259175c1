"""The pixel graph of the mask-free segmentation: connected components over the image grid,
the pixel pairs along the boundaries of a label image, re-attaching cut pixels, and label
bookkeeping. Pure numpy/scipy on (H, W) arrays.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from real2sim.backends.geometric.config import SegmentationConfig

__all__ = ["boundary_pairs", "order_by_size", "pixel_components", "reattach"]


def pixel_components(
    mask: np.ndarray, depth: np.ndarray, lab: np.ndarray, cfg: SegmentationConfig, diagonal: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Connected components of the pixel graph over ``mask``: neighbours (4-, or with
    ``diagonal`` 8-connected) joined where depth is continuous and, where depth changes at
    all, colour agrees (``color_split``).

    Args:
        mask: (H, W) bool nodes; depth: (H, W) float32 [m]; lab: (H, W, 3) float32 CIELAB.

    Returns:
        (ys, xs, comp): (N,) int pixel rows and columns of the mask, (N,) int64 component id
        of each.
    """
    h, w = depth.shape
    idx = np.full((h, w), -1, np.int64)
    ys, xs = np.nonzero(mask)
    idx[ys, xs] = np.arange(len(ys))
    rows, cols = [], []
    steps = ((0, 1), (1, 0), (1, 1), (1, -1)) if diagonal else ((0, 1), (1, 0))
    for dy, dx in steps:
        y0, y1 = 0, h - dy
        x0, x1 = max(0, -dx), w - max(0, dx)
        a = idx[y0:y1, x0:x1]
        b = idx[y0 + dy : y1 + dy, x0 + dx : x1 + dx]
        both = (a >= 0) & (b >= 0)
        za = depth[y0:y1, x0:x1][both]
        zb = depth[y0 + dy : y1 + dy, x0 + dx : x1 + dx][both]
        jump = np.abs(za - zb)
        thr = cfg.depth_jump_abs + cfg.depth_jump_rel * np.minimum(za, zb)
        dcol = np.linalg.norm(
            lab[y0:y1, x0:x1][both] - lab[y0 + dy : y1 + dy, x0 + dx : x1 + dx][both], axis=-1
        )
        keep = (jump < thr) & ~((dcol > cfg.color_split) & (jump > thr / 3))
        rows.append(a[both][keep])
        cols.append(b[both][keep])
    r, c, n = np.concatenate(rows), np.concatenate(cols), len(ys)
    if n == 0:
        return ys, xs, np.zeros(0, np.int64)
    g = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(n, n))
    return ys, xs, connected_components(g, directed=False)[1]


def boundary_pairs(labels: np.ndarray, depth: np.ndarray, cfg: SegmentationConfig):
    """The 4-neighbour pixel pairs along the boundaries of a label image, both orders.

    Args:
        labels: (H, W) int, 0 = none; depth: (H, W) float32 [m] (0 = invalid).

    Returns:
        (la, lb, continuous, i, j): (P,) arrays, one entry per ordered pair whose first pixel
        is labelled and whose labels differ (``lb`` may be 0); ``continuous`` where both depths
        are valid and within the depth-jump threshold; ``i``, ``j`` the flat pixel indices.
    """
    out_a, out_b, out_c, out_i, out_j = [], [], [], [], []
    h, w = labels.shape
    flat = np.arange(h * w).reshape(h, w)
    for dy, dx in ((0, 1), (1, 0)):
        for a_sl, b_sl in (
            ((slice(0, h - dy), slice(0, w - dx)), (slice(dy, h), slice(dx, w))),
            ((slice(dy, h), slice(dx, w)), (slice(0, h - dy), slice(0, w - dx))),
        ):
            la, lb = labels[a_sl], labels[b_sl]
            m = (la > 0) & (la != lb)
            za, zb = depth[a_sl][m], depth[b_sl][m]
            thr = cfg.depth_jump_abs + cfg.depth_jump_rel * np.minimum(za, zb)
            out_a.append(la[m])
            out_b.append(lb[m])
            out_c.append((za > 0) & (zb > 0) & (np.abs(za - zb) < thr))
            out_i.append(flat[a_sl][m])
            out_j.append(flat[b_sl][m])
    return (
        np.concatenate(out_a),
        np.concatenate(out_b),
        np.concatenate(out_c),
        np.concatenate(out_i),
        np.concatenate(out_j),
    )


def reattach(
    labels: np.ndarray, candidate: np.ndarray, points: np.ndarray, max_dist: float
) -> np.ndarray:
    """Give unlabelled ``candidate`` pixels the label of the nearest labelled point within
    ``max_dist`` [m] (3D distance of the (H, W, 3) ``points``); returns a new (H, W) array."""
    todo = candidate & (labels == 0)
    done = labels > 0
    if not todo.any() or not done.any():
        return labels
    tree = cKDTree(points[done])
    lab_done = labels[done]
    ty, tx = np.nonzero(todo)
    dist, nn = tree.query(points[ty, tx], k=1, distance_upper_bound=max_dist)
    ok = np.isfinite(dist)
    out = labels.copy()
    out[ty[ok], tx[ok]] = lab_done[nn[ok]]
    return out


def order_by_size(labels: np.ndarray) -> np.ndarray:
    """(H, W) int labels (0 = none) renumbered 1..M by decreasing pixel count (ties in label
    order); returns (H, W) int32."""
    ids, inv, cnt = np.unique(labels, return_inverse=True, return_counts=True)
    order = np.argsort(-np.where(ids > 0, cnt, -1), kind="stable")
    new = np.zeros(len(ids), np.int32)
    new[order[ids[order] > 0]] = np.arange(1, (ids > 0).sum() + 1)
    return new[inv.reshape(labels.shape)]
