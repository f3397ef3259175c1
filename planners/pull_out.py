"""How far, and along what, a grasped target is pulled straight out of a shelf: pure numpy.

The pull axis is the horizontal part of the grasp's approach (``pull_axis``); the target is
pulled back against it until its back has passed the front of everything that overlaps it across
the axis (boards, neighbours, front-row objects), plus a margin (``retreat_distance``).

The target's back is where the camera did not see: a reconstruction (or every one of K samples
of it) can put it short of the truth. ``hidden_back`` hedges: the back is taken as far as the
free space behind the believed back reaches (up to the first surface behind it in its footprint,
a back wall or a second-row object), at most ``max_hidden`` beyond the believed back. Pulling
that much further costs a few centimetres of straight motion; pulling too little leaves the
true back of a deep target inside the shelf for the transfer to swing into.

All points are (N, 3) world coordinates [m]; axes are (3,) unit vectors, world frame.
"""

from __future__ import annotations

import numpy as np


def pull_axis(approach: np.ndarray, snap_deg: float = 30.0) -> np.ndarray:
    """Horizontal unit axis the target is pulled back against (the horizontal part of the
    (3,) approach direction), snapped to the nearest world axis when within ``snap_deg``
    (shelves are usually axis aligned, which keeps ``retreat_distance`` tight)."""
    a = np.array([approach[0], approach[1], 0.0])
    a /= max(np.linalg.norm(a), 1e-9)
    k = int(np.argmax(np.abs(a[:2])))
    if abs(a[k]) > np.cos(np.deg2rad(snap_deg)):
        a = np.zeros(3)
        a[k] = np.sign(approach[k])
    return a


def _across(a: np.ndarray) -> np.ndarray:
    """(3,) bool: the world axes across the pull axis ``a``."""
    return np.abs(a) < 0.7


def _overlaps(v: np.ndarray, lo: np.ndarray, hi: np.ndarray, across: np.ndarray) -> bool:
    """True when the AABB of points ``v`` overlaps the box [lo, hi] on the ``across`` axes."""
    glo, ghi = v.min(0), v.max(0)
    return bool(np.all((glo[across] <= hi[across]) & (ghi[across] >= lo[across])))


def hedged_depths(targets: list[np.ndarray], a: np.ndarray, depth: float) -> np.ndarray:
    """(K,) unseen depth [m] allowed behind each sample's target so that all of them reach
    one far plane: sample 0's believed back plus ``depth`` along ``a`` (a sample already
    deeper gets 0). ``targets``: one (M, 3) world vertex array per sample.

    With one sample this is ``depth``. With K, the samples already spread the hidden back
    (the geometric posterior's deepest sample reaches 3 mm past the truth's back at the
    median): hedging ``depth`` behind every sample put the far plane behind the deepest one
    and made the carried target so long that its transfers failed (hidden family, 44 tasks
    per seed, seeds 0 / 1, geometric K = 8: 73 % / 59 % before ``carry_short_pull``, 55 % /
    50 % with it and a hedge behind every sample, 73 % / 73 % with one far plane)."""
    backs = np.array([float((np.asarray(t) @ a).max()) for t in targets])
    if not len(backs):
        return backs
    return np.maximum(0.0, backs[0] + max(0.0, depth) - backs)


def hidden_back(
    target: np.ndarray, others: list[np.ndarray], a: np.ndarray, max_hidden: float
) -> float:
    """The farthest the target's back may reach along ``a`` [m, coordinate along a]: the
    believed back ``max(target @ a)`` moved on to the nearest surface behind it (the smallest
    ``min(v @ a)`` of the ``others`` that overlap the target across ``a`` and lie wholly behind
    its believed back), at most ``max_hidden`` [m] further (also when nothing is behind)."""
    far = float((target @ a).max())
    lo, hi = target.min(0) - 0.01, target.max(0) + 0.01
    across = _across(a)
    limit = far + max(0.0, max_hidden)
    for v in others:
        if len(v) == 0 or not _overlaps(v, lo, hi, across):
            continue
        front = float((v @ a).min())
        if front >= far - 1e-6:
            limit = min(limit, front)
    return max(far, limit)


def retreat_distance(
    target: np.ndarray,
    others: list[np.ndarray],
    a: np.ndarray,
    margin: float,
    min_retreat: float,
    max_hidden: float = 0.0,
) -> float:
    """Pull-out distance [m] along -``a`` so the target's back (``hidden_back``, with
    ``max_hidden`` [m] of unseen depth allowed) passes the front of every geometry (``others``)
    that overlaps it across ``a`` and starts before that back, plus ``margin``; at least
    ``min_retreat``."""
    far = hidden_back(target, others, a, max_hidden)
    lo, hi = target.min(0) - 0.01, target.max(0) + 0.01
    across = _across(a)
    best = min_retreat
    for v in others:
        if len(v) == 0 or not _overlaps(v, lo, hi, across):
            continue
        front = float((v @ a).min())
        if front < far:
            best = max(best, far - front + margin)
    return best


def hidden_extent(
    target: np.ndarray,
    others: list[np.ndarray],
    a: np.ndarray,
    max_hidden: float,
    inset: float = 0.005,
) -> np.ndarray | None:
    """(M, 3) points whose convex hull is the target's hidden extent: the target swept along
    ``a`` from its believed back to ``hidden_back(target, others, a, max_hidden)`` less
    ``inset`` [m], shrunk by ``inset`` across ``a`` on every side, so that at the grasp it
    touches neither what the target stands on or beside nor what stands behind it; None when
    the sweep would be shorter than ``inset`` (a back against a wall, or ``max_hidden`` 0).

    A planner that carries the target with this extent attached keeps the transfer clear for
    a target up to ``max_hidden`` deeper than believed (``RetrievalConfig.carry_hidden``): the
    samples of a reconstruction can all put the back short of the truth, and a transfer
    planned for them swings the true back into the board or wall it is still under."""
    far = float((target @ a).max())
    ext = hidden_back(target, others, a, max_hidden) - inset - far
    if ext < inset:
        return None
    pts = np.vstack([target, target + ext * a])
    # shrink across a: clip the coordinates along two axes orthogonal to a
    u = np.cross(a, [0.0, 0.0, 1.0] if abs(a[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(a, u)
    basis = np.stack([a, u, w])
    c = pts @ basis.T
    lo, hi = c[:, 1:].min(0) + inset, c[:, 1:].max(0) - inset
    if np.any(hi <= lo):
        return None
    c[:, 1:] = np.clip(c[:, 1:], lo, hi)
    return c @ basis
