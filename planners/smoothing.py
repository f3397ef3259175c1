"""Random shortcutting of joint-space polylines against a validity callable (seeded)."""

from __future__ import annotations

import numpy as np

from planners.ompl_plan import motion_valid


def shortcut(
    path: np.ndarray,
    valid,
    resolution: float,
    iterations: int = 60,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Shorten a (M, n) path by replacing sub-paths with straight valid segments.

    Each iteration picks two points on the path (at random arc-length positions), and if the
    straight segment between them is valid at ``resolution`` [rad], splices it in. Start and end
    are kept. Deterministic for a given ``rng`` state.

    Returns:
        (M', n) path, never longer than the input (joint-space L2 length).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    P = np.asarray(path, np.float64).copy()
    # first drop redundant vertices greedily
    P = _greedy(P, valid, resolution)
    for _ in range(iterations):
        if len(P) < 3:
            break
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
        cum = np.r_[0, np.cumsum(seg)]
        L = cum[-1]
        if L <= 1e-9:
            break
        a, b = np.sort(rng.uniform(0, L, 2))
        if b - a < 1e-3 * L:
            continue
        ia, ib = np.searchsorted(cum, a) - 1, np.searchsorted(cum, b) - 1
        if ia == ib:
            continue
        pa = P[ia] + (P[ia + 1] - P[ia]) * ((a - cum[ia]) / max(seg[ia], 1e-12))
        pb = P[ib] + (P[ib + 1] - P[ib]) * ((b - cum[ib]) / max(seg[ib], 1e-12))
        # the pieces of the two cut edges are checked too: checked as parts of longer edges,
        # their states fell elsewhere, and a corner of an obstacle between them was missed
        if (
            motion_valid(valid, pa, pb, resolution, check_ends=True)
            and motion_valid(valid, P[ia], pa, resolution)
            and motion_valid(valid, pb, P[ib + 1], resolution)
        ):
            P = np.vstack([P[: ia + 1], pa, pb, P[ib + 1 :]])
    return _dedup(_greedy(P, valid, resolution))


def _greedy(P: np.ndarray, valid, resolution: float) -> np.ndarray:
    out, i = [P[0]], 0
    while i < len(P) - 1:
        j = len(P) - 1
        while j > i + 1 and not motion_valid(valid, P[i], P[j], resolution):
            j -= 1
        out.append(P[j])
        i = j
    return np.array(out)


def _dedup(P: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    keep = [0] + [i for i in range(1, len(P)) if np.abs(P[i] - P[i - 1]).max() > tol]
    return P[keep]


def path_length(P: np.ndarray) -> float:
    """Joint-space L2 length [rad] of a (M, n) path."""
    return float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum()) if len(P) > 1 else 0.0
