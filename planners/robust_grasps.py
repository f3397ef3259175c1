"""Grasp candidates for a target whose K scene samples disagree about its unseen shape.

``sample_grasps`` on the hull of all samples' target points (the conservative union) gives the
jaws room for the largest plausible extent; where the samples disagree by more than the jaws
allow (one sample's hidden side wider than the opening), the union has no grasp or only grasps
that fit few samples. Then grasps are also sampled on the intersection of the samples' hulls
(the part every sample agrees on: the seen front and the least hidden depth), and every
candidate is ranked by its support, the fraction of samples in which it is a grasp
(``grasps.fits_hull``: inside the object, antipodal, a width the gripper holds), best first,
the union's order kept among equals. The planner still checks every chosen grasp in all K
samples; the ranking only tries first what can work in all of them.

A sample in which the target is wider than the gripper opens in every direction (``graspable``)
is a hypothesis under which the task cannot succeed at all; ``build_retrieval`` plans for the
other samples then (``RetrievalConfig.drop_ungraspable``) and says so in the plan's stats.
"""

from __future__ import annotations

import numpy as np

from planners.errors import PlanningError
from planners.grasps import Grasp, GraspConfig, fits_hull_each, hull_of, sample_grasps


def graspable(points: np.ndarray, base_position: np.ndarray, config: GraspConfig) -> bool:
    """False when the object of (N, 3) world points [m] is at least ``max_width`` wide along
    every direction the jaws of a ``sample_grasps`` grasp can close along (all but those within
    about 17 degrees of the horizontal direction from the robot base at ``base_position`` (3,):
    the jaws never close along the approach): a shape no grasp of this gripper can hold."""
    try:
        h = hull_of(points)
    except PlanningError:  # a flat or empty hull: nothing to hold
        return False
    v = h.vertices
    front = v.mean(0) - np.asarray(base_position, np.float64)
    front[2] = 0.0
    front /= max(float(np.linalg.norm(front)), 1e-9)
    a = np.deg2rad(np.arange(180.0))
    dirs = np.vstack([h.face_normals, np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1)])
    dirs = dirs[np.abs(dirs @ front) <= 0.954]  # sample_grasps: |approach| >= 0.3 of front
    if not len(dirs):
        return False
    proj = v @ dirs.T
    return bool((proj.max(0) - proj.min(0)).min() < config.max_width)


def distinct_samples(per_sample: list[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """The distinct (N_k, 3) point sets of ``per_sample`` (to 0.1 mm) and (D,) how many
    samples each stands for."""
    keys: dict[bytes, int] = {}
    out, counts = [], []
    for v in per_sample:
        k = np.round(np.asarray(v, np.float64), 4).tobytes()
        if k in keys:
            counts[keys[k]] += 1
            continue
        keys[k] = len(out)
        out.append(np.asarray(v, np.float64))
        counts.append(1)
    return out, np.array(counts)


def hull_intersection(
    point_sets: list[np.ndarray], min_radius: float = 0.003, hulls: list | None = None
):
    """(M, 3) vertices [m] of the intersection of the convex hulls of ``point_sets`` (each
    (N_k, 3), world), or None when it holds no ball of ``min_radius`` [m] (empty or flat).
    ``hulls``: their ``hull_of`` hulls, when already at hand."""
    from scipy.optimize import linprog
    from scipy.spatial import HalfspaceIntersection

    rows = []
    for h in hulls if hulls is not None else [hull_of(v) for v in point_sets]:
        n = h.face_normals  # (F, 3) outward
        rows.append(np.c_[n, -np.einsum("fi,fi->f", n, h.triangles[:, 0])])  # n x - d <= 0
    H = np.vstack(rows)
    A, b = H[:, :3], -H[:, 3]
    # Chebyshev centre: the deepest interior point (max r with A x + r |A| <= b)
    res = linprog(
        np.r_[0.0, 0.0, 0.0, -1.0],
        A_ub=np.c_[A, np.linalg.norm(A, axis=1)],
        b_ub=b,
        bounds=[(None, None)] * 3 + [(0, None)],
        method="highs",
    )
    if not res.success or res.x[3] < min_radius:
        return None
    return HalfspaceIntersection(H, res.x[:3]).intersections


def grasp_support(
    grasps: list[Grasp], hulls: list, weights: np.ndarray, config: GraspConfig
) -> np.ndarray:
    """(G,) fraction of samples in which each grasp is a grasp (``fits_hull``): ``hulls`` of
    the distinct samples, ``weights`` (D,) the samples each stands for."""
    if not grasps:
        return np.array([])
    w = np.asarray(weights, np.float64) / float(np.sum(weights))
    poses = np.stack([g.pose for g in grasps])
    fits = np.array([fits_hull_each(h, poses, config) for h in hulls]).T  # (G, D)
    return np.array([sum(wk for wk, ok in zip(w, row) if ok) for row in fits])


def sample_robust_grasps(
    per_sample: list[np.ndarray],
    base_position: np.ndarray,
    config: GraspConfig | None = None,
    rng: np.random.Generator | None = None,
    rejected: dict | None = None,
    enough: int = 8,
) -> tuple[list[Grasp], np.ndarray]:
    """Grasps of a target seen as ``per_sample`` (K arrays (N_k, 3) of world vertices [m]),
    best first, and (G,) their support (fraction of samples each is a grasp in).

    The union's grasps (``sample_grasps`` on all points; ``rejected`` says why contacts were
    dropped there) come first; when fewer than ``enough`` of them fit every sample, grasps on
    the hulls' intersection are added and all are ranked by support (stable: the union's order
    among equals). With one distinct sample this is ``sample_grasps`` (support 1).
    """
    config = config if config is not None else GraspConfig()
    rng = rng if rng is not None else np.random.default_rng(0)
    grasps = sample_grasps(np.vstack(per_sample), base_position, config, rng, rejected)
    distinct, counts = distinct_samples(per_sample)
    if len(distinct) == 1:
        return grasps, np.ones(len(grasps))
    hulls = [hull_of(v) for v in distinct]
    support = grasp_support(grasps, hulls, counts, config)
    if int(np.sum(support >= 1.0 - 1e-9)) >= enough:
        return _ranked(grasps, support, config.max_candidates)
    try:
        inner = hull_intersection(distinct, hulls=hulls)
    except (ValueError, RuntimeError):  # a qhull failure
        inner = None
    extra = []
    if inner is not None and len(inner) >= 4:
        seen = {_key(g) for g in grasps}
        try:
            extra = [
                g for g in sample_grasps(inner, base_position, config, rng) if _key(g) not in seen
            ]
        except PlanningError:
            extra = []
    cands = grasps + extra
    support = np.r_[support, grasp_support(extra, hulls, counts, config)]
    return _ranked(cands, support, config.max_candidates)


def _key(g: Grasp) -> tuple:
    """Grasps closer than 1 cm with about the same axes count as one."""
    return tuple(
        np.round(np.r_[g.pose[:3, 3] / 0.01, g.pose[:3, 1] * 4, g.pose[:3, 2] * 4]).astype(int)
    )


def _ranked(grasps: list[Grasp], support: np.ndarray, n: int) -> tuple[list[Grasp], np.ndarray]:
    """The first ``n`` grasps by support, highest first (stable), with their support."""
    order = sorted(range(len(grasps)), key=lambda i: -support[i])[:n]
    return [grasps[i] for i in order], support[order]
