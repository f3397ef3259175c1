"""Hidden undersides reach what they rest on: the gravity prior on a decomposed sample.

A sampled object's underside is almost never seen, and the decoded solid often stops short of
what holds it up: a rounded or ragged bottom a few millimetres above the floor, touching it at
one or two cells. In simulation such a body rocks or tips over (pose retention), though the
scene it came from was at rest. The geometric backend completes every object down to its
support for this reason (``real2sim.backends.geometric.completion``, rule (2)); this is the
same prior on the fine grid of a decomposed sample:

    For every column (x, y) of object j's cells, the hidden, empty cells between its lowest
    cell and the first solid cell below it (the environment or another object) become j's,
    when that gap is at most ``reach`` and the camera did not see through any of them.

Where what it rests on is the environment, the fill also takes the top ``sink`` of it: the
decomposition's environment solid is as uncertain as a cell, and the fixed environment that
replaces it (the fitted planes; ``real2sim.backends.geometric.clear_of_environment``) then
cuts the object a flat base on its own surface instead of leaving it a few millimetres above.

A column whose gap the camera saw (free space measured under an overhang, a handle, a lid)
stays open, and so does a column with nothing solid within ``reach`` below (an object held up
elsewhere). Cells the camera saw are those whose projective TSDF is above ``seen_free``
truncation units in front of the measured surface.
"""

from __future__ import annotations

import numpy as np

from coda_model.representation import projective_tsdf_evidence
from real2sim.camera import invert_rigid

FILL_VALUE = -1.0
"""TSDF value [truncation units] given to a filled cell (deep inside)."""


def seen_empty(cells: np.ndarray, obs, r: int, truncation: float, seen_free: float) -> np.ndarray:
    """(M,) bool: which of the fine cells ``cells`` ((M, 3) int indices of an R = ``r`` grid
    over ``obs.workspace``) the camera saw empty, their projective TSDF above ``seen_free``
    [truncation units] (their centre that far in front of the depth their pixel measured)."""
    voxel = float(obs.workspace.size.max()) / r
    centres = obs.workspace.denormalize((cells + 0.5) / r - 0.5)
    T_cw = invert_rigid(obs.T_wc)
    sdf, valid = projective_tsdf_evidence(centres, obs.depth, obs.K, T_cw, voxel, truncation)
    return valid & (sdf > seen_free)


def support_gaps(labels: np.ndarray, j: int, reach: int, sink: int = 0) -> np.ndarray:
    """(M, 3) int64 fine-cell indices of the gaps under object ``j`` (module docstring), before
    the visibility test.

    Args:
        labels: (R, R, R) int, -1 outside, 0 environment, k >= 1 object k; axis 2 is world z
            (up).
        j: the object's label. reach: largest gap filled [fine cells].
        sink: where the first solid cell below is environment, also up to this many of its
            top cells (the environment solid's top is known to about a cell; the fixed
            environment the object is later cut clear of then leaves it a flat base on its
            own surface instead of a gap).
    """
    mine = labels == j
    if not mine.any():
        return np.zeros((0, 3), np.int64)
    xs, ys, _ = np.nonzero(mine)
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    m = mine[x0:x1, y0:y1]
    sub = labels[x0:x1, y0:y1]
    solid = (sub >= 0) & ~m
    r = m.shape[2]
    has = m.any(axis=2)
    k0 = np.argmax(m, axis=2)  # lowest cell of j per column
    # the highest solid cell at or below each k, per column (-1: none)
    below = np.maximum.accumulate(np.where(solid, np.arange(r), -1), axis=2)
    kb = np.take_along_axis(below, np.maximum(k0 - 1, 0)[..., None], axis=2)[..., 0]
    kb = np.where(k0 > 0, kb, -1)
    gap = k0 - 1 - kb
    # environment cells to take under the gap: consecutive from kb down, at most ``sink``
    env = np.zeros(kb.shape, np.int64)
    still = has & (kb >= 0)
    for d in range(sink):
        k = kb - d
        still &= k >= 0
        still &= np.take_along_axis(sub, np.clip(k, 0, r - 1)[..., None], axis=2)[..., 0] == 0
        env += still
    ok = has & (kb >= 0) & (gap <= reach) & (gap + env > 0)
    cx, cy = np.nonzero(ok)
    if not len(cx):
        return np.zeros((0, 3), np.int64)
    lo, n = kb[cx, cy] + 1 - env[cx, cy], gap[cx, cy] + env[cx, cy]
    col = np.repeat(np.arange(len(cx)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    k = np.repeat(lo, n) + np.arange(int(n.sum())) - start
    return np.stack([cx[col] + x0, cy[col] + y0, k], axis=1).astype(np.int64)


def rest_on_support(
    field: np.ndarray,
    labels: np.ndarray,
    obs,
    truncation: float,
    reach: float = 0.03,
    sink: float = 0.01,
    seen_free: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Fill the hidden gaps under every object of a decomposed sample (module docstring).

    Args:
        field: (R, R, R) float32 fused TSDF (< 0 inside), truncation units.
        labels: (R, R, R) int16 identity of ``field``'s cells (:func:`fusion.lifted_identity`).
        obs: the real2sim Observation (depth, K, T_wc, workspace: the grid spans
            ``workspace.size.max()`` on every axis).
        truncation: the grid's TSDF truncation [fine voxels].
        reach: largest gap filled [m].
        sink: depth of the environment's top taken under an object that rests on it [m]
            (:func:`support_gaps`).
        seen_free: a cell whose projective TSDF exceeds this [truncation units] was seen
            empty and is never filled.

    Returns:
        ``(field, labels, n_filled)``: new arrays (the inputs are unchanged) and the number of
        cells filled.
    """
    r = labels.shape[0]
    voxel = float(obs.workspace.size.max()) / r
    reach_cells, sink_cells = round(reach / voxel), round(sink / voxel)
    field, labels = field.copy(), labels.copy()
    filled = 0
    for j in np.unique(labels[labels > 0]).tolist():
        cells = support_gaps(labels, j, reach_cells, sink_cells)
        if not len(cells):
            continue
        seen = seen_empty(cells, obs, r, truncation, seen_free)
        # a column the camera saw into anywhere stays open as a whole
        col = cells[:, 0] * r + cells[:, 1]
        open_cols = np.unique(col[seen])
        keep = ~np.isin(col, open_cols)
        c = cells[keep]
        labels[c[:, 0], c[:, 1], c[:, 2]] = j
        field[c[:, 0], c[:, 1], c[:, 2]] = np.minimum(field[c[:, 0], c[:, 1], c[:, 2]], FILL_VALUE)
        filled += len(c)
    return field, labels, filled
