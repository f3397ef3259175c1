"""Shelf boards seen edge-on (step 1): a board inferred from its front edge alone.

A camera at (nearly) a board's height sees only the board's front edge, its top hidden by the
objects on it; ``planes.detect_planes`` tries each weak height peak as such an edge.
"""

from __future__ import annotations

import numpy as np

from real2sim.backends.geometric.config import EnvironmentConfig

__all__ = ["edge_board"]


def edge_board(
    edge: np.ndarray,
    camera_pos: np.ndarray,
    points: np.ndarray,
    cfg: EnvironmentConfig,
    seen_fraction,
    seed: int = 0,
    line_tolerance: float = 0.01,
    max_gap: float = 0.1,
    min_coverage: float = 0.6,
) -> np.ndarray | None:
    """A support board inferred from its front edge alone, or None.

    A shelf board seen from (nearly) its own height shows only its front edge: a long, straight,
    horizontal line of points, while its top is hidden by the objects on it. The dominant 2-D
    line of the ``edge`` points (RANSAC, ``line_tolerance`` [m]) is taken; its longest run with
    gaps of at most ``max_gap`` [m] (objects standing in front of the edge) must be at least
    ``cfg.min_length`` long and ``min_coverage`` covered (a continuous edge, not the bases of a
    few objects at one height), and the line must not go on 3-8 cm above (a horizontal cut
    through a vertical panel). The board then extends from the line away from the camera to the
    far side of the observed points (the back wall), shortened until the camera did not see
    through it.

    Args:
        edge: (M, 3) points of one height band, world frame. points: (N, 3) all points in B.
        seen_fraction: rectangle corners (4, 3) -> share of it the camera saw past.

    Returns:
        ((4, 3) rectangle corners at the edge's top height, world frame; (M,) bool, the edge's
        points among ``edge``), or None.
    """
    if len(edge) < 20:
        return None
    xy = edge[:, :2]
    rng = np.random.default_rng(seed)
    pairs = rng.integers(0, len(xy), size=(200, 2))
    best, best_n = None, 0
    for i, j in pairs:
        d = xy[j] - xy[i]
        norm = np.linalg.norm(d)
        if norm < 0.05:
            continue
        along = d / norm
        normal = np.array([-along[1], along[0]])
        n_in = int((np.abs((xy - xy[i]) @ normal) < line_tolerance).sum())
        if n_in > best_n:
            best, best_n = (xy[i], along, normal), n_in
    if best is None:
        return None
    origin, along, normal = best
    on = np.abs((xy - origin) @ normal) < line_tolerance
    s = (xy[on] - origin) @ along
    cells = np.unique(np.floor(s / cfg.cell).astype(np.int64))
    # the longest run of occupied cells with gaps <= max_gap
    breaks = np.nonzero(np.diff(cells) * cfg.cell > max_gap)[0]
    starts, ends = np.r_[0, breaks + 1], np.r_[breaks, len(cells) - 1]
    k = int(np.argmax(cells[ends] - cells[starts]))
    c0, c1 = cells[starts[k]], cells[ends[k]]
    length = (c1 - c0 + 1) * cfg.cell
    if length < cfg.min_length or (ends[k] - starts[k] + 1) < min_coverage * (c1 - c0 + 1):
        return None
    run = on.copy()
    run[on] = (s >= c0 * cfg.cell) & (s < (c1 + 1) * cfg.cell)
    offset = float(np.median((xy[run] - origin) @ normal))
    z = float(np.percentile(edge[run, 2], 90))
    # a board's front face is a few cm tall; a line that goes on above it is a horizontal cut
    # through a vertical panel (a cabinet front, a box side), not an edge
    near_line = np.abs((points[:, :2] - origin) @ normal - offset) < line_tolerance
    above = near_line & (points[:, 2] > z + 0.03) & (points[:, 2] < z + 0.08)
    sa = (points[above, :2] - origin) @ along
    sa = sa[(sa >= c0 * cfg.cell) & (sa < (c1 + 1) * cfg.cell)]
    if len(np.unique(np.floor(sa / cfg.cell))) > 0.5 * (c1 - c0 + 1):
        return None
    mid = origin + normal * offset + along * (c0 + c1 + 1) * cfg.cell / 2
    away = normal if normal @ (mid - camera_pos[:2]) > 0 else -normal
    depth = float(np.max((points[:, :2] - mid) @ away))
    half = along * length / 2
    for d in (depth, 0.75 * depth, 0.5 * depth, 0.3 * depth):
        if d < cfg.min_extent:
            break
        c2 = np.array([mid - half, mid + half, mid + half + away * d, mid - half + away * d])
        corners = np.column_stack([c2, np.full(4, z)])
        # test the part behind the edge (the edge itself is seen, not seen through)
        inner = corners.copy()
        inner[[0, 1], :2] += away * min(0.03, d / 4)
        if seen_fraction(inner) <= cfg.max_seen_through:
            return corners, run
    return None
