"""Surface F1-score at a distance threshold (Tatarchenko et al. 2019), the paper's F@5 / F@10.

Protocol (paper, "Reconstruction Accuracy"): points are sampled uniformly on the predicted and the
reference surface; precision is the fraction of predicted points within ``tau`` of the reference
points, recall the fraction of reference points within ``tau`` of the predicted points, and
``F = 2 P R / (P + R)`` (0 when both are 0).

Choices where the paper is silent (tested in tests/test_eval_fscore.py):
- Sampling is area-weighted and at a *fixed density* [points / m^2] (default 1e6, i.e. a mean
  nearest-neighbour spacing of ~0.5 mm, one tenth of the 5 mm threshold), so the score does not
  depend on how finely a mesh is tessellated and a large object is sampled as densely as a small
  one. Counts are clamped to ``[min_points, max_points]``: the default cap of 250,000 points is
  reached only by surfaces above 0.25 m^2 (a 20 cm cube has 0.24 m^2), i.e. by predictions that
  swallowed part of the environment; their precision stays an unbiased estimate and their
  spacing (<= 2 mm for 1 m^2) stays well below tau, while the KD-tree cost stays bounded.
- Distances are point-to-sampled-point (KD-tree), not point-to-triangle: the bias is the sampling
  spacing, far below tau.
- Sampling is seeded: the same mesh, density and seed give the same points and the same score.

All points are (N, 3) float64 in metres in one common frame (the world frame in the harness).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from real2sim.errors import InputError

DEFAULT_DENSITY = 1.0e6
"""Default sampling density [points / m^2]."""


@dataclass(frozen=True)
class SamplingConfig:
    """How surfaces are turned into point sets.

    Attributes:
        density: points per square metre of surface [1 / m^2].
        min_points: lower clamp of the per-mesh count (tiny meshes still get a usable sample).
        max_points: upper clamp (cost guard; reached by surfaces above 0.25 m^2 at the default
            density, far larger than any tabletop object).
    """

    density: float = DEFAULT_DENSITY
    min_points: int = 2000
    max_points: int = 250_000

    def __post_init__(self):
        if not self.density > 0:
            raise InputError(f"SamplingConfig.density must be > 0 points/m^2, got {self.density}.")
        if self.min_points < 1 or self.max_points < self.min_points:
            raise InputError(
                f"SamplingConfig needs 1 <= min_points <= max_points, got {self.min_points}, "
                f"{self.max_points}."
            )

    def count(self, area: float) -> int:
        """Number of points for a surface of ``area`` [m^2]."""
        return int(np.clip(round(area * self.density), self.min_points, self.max_points))


@dataclass(frozen=True)
class FScore:
    """Precision, recall and F1 at one threshold.

    Attributes:
        tau: threshold [m].
        precision: fraction of predicted points within tau of the reference, in [0, 1].
        recall: fraction of reference points within tau of the prediction, in [0, 1].
        f: harmonic mean of precision and recall (0 if both are 0).
        n_pred: number of predicted points; n_ref: number of reference points.
    """

    tau: float
    precision: float
    recall: float
    f: float
    n_pred: int
    n_ref: int

    def to_dict(self) -> dict:
        return {
            "tau": self.tau,
            "precision": self.precision,
            "recall": self.recall,
            "f": self.f,
            "n_pred": self.n_pred,
            "n_ref": self.n_ref,
        }


def sample_triangles(triangles: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform area-weighted points on a triangle soup.

    Args:
        triangles: (F, 3, 3) float vertex positions [m].
        n: number of points.
        rng: numpy Generator (seeded by the caller).

    Returns:
        (n, 3) float64 points [m], same frame as ``triangles``.
    """
    tri = np.asarray(triangles, np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise InputError(f"triangles must be (F, 3, 3), got {tri.shape}.")
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = areas.sum()
    if len(tri) == 0 or not total > 0:
        raise InputError(
            "Cannot sample points on a surface of zero area (empty or degenerate "
            "mesh); check the mesh passed to the F-score."
        )
    cdf = np.cumsum(areas) / total
    idx = np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right")
    idx = np.minimum(idx, len(tri) - 1)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    a, b, c = tri[idx, 0], tri[idx, 1], tri[idx, 2]
    return (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c


def sample_surface(
    mesh: trimesh.Trimesh, config: SamplingConfig = SamplingConfig(), seed: int = 0
) -> np.ndarray:
    """Sample ``config.count(mesh.area)`` points uniformly on ``mesh``.

    Args:
        mesh: triangle mesh [m] (any frame; the points are in the same frame).
        config: density and clamps.
        seed: RNG seed; the same (mesh, config, seed) gives the same points.

    Returns:
        (N, 3) float64 points [m].
    """
    if mesh is None or len(mesh.faces) == 0:
        raise InputError("Cannot sample an empty mesh for the F-score.")
    tri = np.asarray(mesh.triangles, np.float64)
    n = config.count(float(mesh.area))
    return sample_triangles(tri, n, np.random.default_rng(seed))


def nearest_distances(
    query: np.ndarray, points: np.ndarray, tree: cKDTree | None = None, upper_bound: float = np.inf
) -> np.ndarray:
    """(Q,) float64 distance [m] from each query point to its nearest neighbour in ``points``.

    Distances above ``upper_bound`` [m] are returned as ``inf`` (the KD-tree search stops
    there, which makes far-off predictions cheap to score).
    """
    q = np.asarray(query, np.float64).reshape(-1, 3)
    if len(q) == 0:
        return np.zeros(0)
    if tree is None:
        p = np.asarray(points, np.float64).reshape(-1, 3)
        if len(p) == 0:
            return np.full(len(q), np.inf)
        tree = cKDTree(p)
    d, _ = tree.query(q, k=1, distance_upper_bound=upper_bound)
    return np.asarray(d, np.float64)


def fscore_from_distances(
    d_pred_to_ref: np.ndarray, d_ref_to_pred: np.ndarray, tau: float
) -> FScore:
    """F-score from precomputed nearest-neighbour distances [m] at threshold ``tau`` [m].

    An empty prediction scores precision 0, recall 0, F 0.
    """
    if not tau > 0:
        raise InputError(f"F-score threshold tau must be > 0 m, got {tau}.")
    dp = np.asarray(d_pred_to_ref)
    dr = np.asarray(d_ref_to_pred)
    p = float(np.mean(dp <= tau)) if len(dp) else 0.0
    r = float(np.mean(dr <= tau)) if len(dr) else 0.0
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return FScore(tau=float(tau), precision=p, recall=r, f=float(f), n_pred=len(dp), n_ref=len(dr))


def point_fscores(
    pred: np.ndarray, ref: np.ndarray, taus: tuple[float, ...] = (0.005, 0.01)
) -> list[FScore]:
    """F-scores of two point sets, one per threshold.

    Args:
        pred: (N, 3) predicted points [m]; ref: (M, 3) reference points [m], same frame.
        taus: thresholds [m].

    Returns:
        One :class:`FScore` per ``tau``. With an empty ``ref`` the scores are all 0 (the target
        is unobservable and the caller should give it zero weight).
    """
    pred = np.asarray(pred, np.float64).reshape(-1, 3)
    ref = np.asarray(ref, np.float64).reshape(-1, 3)
    if len(pred) == 0 or len(ref) == 0:
        return [FScore(float(t), 0.0, 0.0, 0.0, len(pred), len(ref)) for t in taus]
    bound = float(max(taus)) * (1 + 1e-9)  # only "within tau" matters
    d_pr = nearest_distances(pred, ref, upper_bound=bound)
    d_rp = nearest_distances(ref, pred, upper_bound=bound)
    return [fscore_from_distances(d_pr, d_rp, t) for t in taus]


def point_fscore(pred: np.ndarray, ref: np.ndarray, tau: float) -> FScore:
    """F-score of two (N, 3) / (M, 3) point sets [m] at one threshold ``tau`` [m]."""
    return point_fscores(pred, ref, (tau,))[0]


def surface_fscores(
    pred: trimesh.Trimesh,
    ref: trimesh.Trimesh,
    taus: tuple[float, ...] = (0.005, 0.01),
    config: SamplingConfig = SamplingConfig(),
    seed: int = 0,
) -> list[FScore]:
    """Complete-surface F-scores of two meshes (same frame, metres), one per threshold.

    Both surfaces are sampled at ``config.density``; the prediction with ``seed`` and the
    reference with ``seed + 1`` (independent samples, so identical meshes are not trivially
    matched point for point).
    """
    if pred is None or len(pred.faces) == 0:
        return [FScore(float(t), 0.0, 0.0, 0.0, 0, 0) for t in taus]
    p = sample_surface(pred, config, seed)
    r = sample_surface(ref, config, seed + 1)
    return point_fscores(p, r, taus)


def surface_fscore(
    pred: trimesh.Trimesh,
    ref: trimesh.Trimesh,
    tau: float = 0.005,
    config: SamplingConfig = SamplingConfig(),
    seed: int = 0,
) -> FScore:
    """Complete-surface F-score of two meshes at one threshold ``tau`` [m]."""
    return surface_fscores(pred, ref, (tau,), config, seed)[0]
