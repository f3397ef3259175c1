"""Parallel-jaw grasp candidates on a target's collision geometry (antipodal, side approaches).

Contacts are sampled on the convex hull of the target's convex parts (world frame). For a point
p with outward normal n, the jaw axis is -n; the ray exits the hull at q with normal n_q, and the
pair is antipodal when both normals lie within the friction cone of the axis. The tool frame of a
grasp (Panda convention): origin at the midpoint of p and q, +y the closing axis, +z the approach
direction, chosen perpendicular to +y and within ``max_approach_angle`` of the horizontal
direction from the robot base to the target (side approaches into a shelf).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import zip_longest

import numpy as np

from planners.errors import PlanningError


@dataclass(frozen=True)
class GraspConfig:
    """Grasp sampling settings.

    Attributes:
        n_points: surface points sampled on the hull.
        friction_cone: half-angle of the antipodal test [rad].
        max_width: largest jaw opening usable [m] (Panda: 0.08 minus margin).
        min_width: smallest object width [m].
        approach_angles: approach directions tried, as angles [rad] about the jaw axis from the
            horizontal base-to-target direction.
        max_candidates: candidates returned (best first).
        pregrasp_distance: stand-off of the pre-grasp along -approach [m].
        finger_depth: how far the object may extend from the tool centre toward the palm [m];
            deeper grasps are moved back along the approach (grasping the front part) and
            re-checked for antipodal contacts there. 30 mm leaves the palm about 8 mm off the
            object's reconstructed surface (35 mm, before 2026-12-23, left 2.7 mm, and seen
            edges reconstructed a few millimetres short put the palm into the true object).
        support_clearance: lowest tool-centre height above the object's bottom [m] (the finger
            pads are 17.5 mm wide), assuming the object stands on its lowest point.
    """

    n_points: int = 300
    friction_cone: float = np.deg2rad(12.0)
    max_width: float = 0.074
    min_width: float = 0.005
    approach_angles: tuple[float, ...] = (0.0, -0.4, 0.4, -0.8, 0.8, -1.2, 1.2)
    max_candidates: int = 60
    pregrasp_distance: float = 0.10
    finger_depth: float = 0.030
    support_clearance: float = 0.013


@dataclass(frozen=True)
class Grasp:
    """One grasp. pose: (4, 4) tool frame in the world; width [m]; score (higher is better);
    contacts: (2, 3) world points."""

    pose: np.ndarray
    width: float
    score: float
    contacts: np.ndarray

    def pregrasp(self, distance: float) -> np.ndarray:
        """(4, 4) tool pose ``distance`` [m] back along the approach axis (-z)."""
        T = self.pose.copy()
        T[:3, 3] -= distance * T[:3, 2]
        return T

    def to_dict(self) -> dict:
        return {
            "pose": self.pose.tolist(),
            "width": self.width,
            "score": self.score,
            "contacts": self.contacts.tolist(),
        }


def _hull(points: np.ndarray):
    """The trimesh convex hull of (N, 3) points [m], cached by the points' bytes (a retrieval
    hulls each sample's target twice: ``graspable``, then ``sample_robust_grasps``); callers
    only read it. Raises ``PlanningError`` when it is flat or empty."""
    v = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    h = _cached_trimesh_hull(v.tobytes(), len(v))
    if len(h.faces) < 4:
        raise PlanningError("The target's collision geometry is degenerate (flat or empty).")
    return h


@lru_cache(maxsize=64)
def _cached_trimesh_hull(data: bytes, n: int):
    import trimesh

    return trimesh.convex.convex_hull(np.frombuffer(data, np.float64).reshape(n, 3).copy())


def _sample_surface(h, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    area = h.area_faces / h.area_faces.sum()
    f = rng.choice(len(area), size=n, p=area)
    uv = rng.random((n, 2))
    flip = uv.sum(1) > 1
    uv[flip] = 1 - uv[flip]
    tri = h.triangles[f]
    p = tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])
    return p, h.face_normals[f]


@dataclass(frozen=True)
class _Faces:
    """A convex hull as half-spaces, world frame: vertices (V, 3) [m], outward unit normals
    (F, 3) and offsets (F,) [m] (inside: normals @ x <= offsets)."""

    vertices: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray


def _faces(h) -> _Faces:
    """The half-spaces of the trimesh hull ``h`` (plain arrays: read once, used many times)."""
    A = np.asarray(h.face_normals)
    return _Faces(np.asarray(h.vertices), A, np.einsum("fi,fi->f", A, h.triangles[:, 0]))


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of (N, 3) arrays (or (N, 3) and (3,)): (a0 b0 + a1 b1) + a2 b2, the
    rounding of ``a[i] @ b[i]``."""
    return (a * b).sum(-1)


#: rays per block in ``_ray_exit``
_RAY_BLOCK = 256


def _ray_exit(f: _Faces, p: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exit points (N, 3) and exit-face normals (N, 3) of rays p + t d (t > 0) inside the hull
    (``_RAY_BLOCK`` rays at a time: the (rays, faces) arrays stay in the CPU cache)."""
    if len(p) > _RAY_BLOCK:
        parts = [
            _ray_exit(f, p[s : s + _RAY_BLOCK], d[s : s + _RAY_BLOCK])
            for s in range(0, len(p), _RAY_BLOCK)
        ]
        return np.concatenate([e for e, _ in parts]), np.concatenate([n for _, n in parts])
    A = f.normals  # (F, 3)
    Ad = d @ A.T  # (N, F)
    slack = f.offsets[None] - p @ A.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(Ad > 1e-9, slack / Ad, np.inf)
    t[t < 1e-6] = np.inf
    j = np.argmin(t, axis=1)
    tt = t[np.arange(len(p)), j]
    return p + tt[:, None] * d, A[j]


def _front(f: _Faces, c: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(N, K) how far the hull reaches from each point c (N, 3) toward -z (N, K, 3), the palm
    [m]."""
    return np.max(-(f.vertices - c[:, None])[:, None] @ z[..., None], axis=2)[..., 0]


def _fit_depth(f: _Faces, mid: np.ndarray, y: np.ndarray, z: np.ndarray, cfg: GraspConfig):
    """Tool centres for jaw axes y (N, 3) and approaches z (N, K, 3): ``mid`` (N, 3) where the
    object extends at most ``finger_depth`` toward the palm, else moved back along -z and
    re-checked. Returns ``_width_at``'s (ok, centres, widths [m]) as (N, K), (N, K, 3), (N, K):
    not ok where the moved contacts are not antipodal / do not fit."""
    front = _front(f, mid, z)
    deep = front > cfg.finger_depth
    c = np.repeat(mid[:, None], z.shape[1], axis=1)
    c[deep] -= (front[deep] - cfg.finger_depth)[:, None] * z[deep]
    ok, centre, width = _width_at(f, c.reshape(-1, 3), np.repeat(y, z.shape[1], axis=0), cfg)
    return ok.reshape(deep.shape), centre.reshape(c.shape), width.reshape(deep.shape)


def _width_at(f: _Faces, c: np.ndarray, y: np.ndarray, cfg: GraspConfig):
    """Antipodal contacts of the lines c + s y (c, y: (N, 3)) inside the hull: (ok (N,),
    centres (N, 3), widths (N,) [m]), the last two NaN where not ok."""
    inside = ~np.any((f.normals @ c[:, :, None])[..., 0] - f.offsets > 1e-9, axis=1)
    ci, yi = c[inside], y[inside]
    ends, normals = _ray_exit(f, np.concatenate([ci, ci]), np.concatenate([yi, -yi]))
    e0, e1, n0, n1 = ends[: len(ci)], ends[len(ci) :], normals[: len(ci)], normals[len(ci) :]
    cos_c = np.cos(cfg.friction_cone)
    w = np.linalg.norm(e0 - e1, axis=1)
    good = (_dot(n0, yi) >= cos_c) & (_dot(n1, -yi) >= cos_c)
    good &= (cfg.min_width < w) & (w < cfg.max_width)
    ok = np.zeros(len(c), bool)
    ok[inside] = good
    centre, width = np.full((len(c), 3), np.nan), np.full(len(c), np.nan)
    centre[ok], width[ok] = ((e0 + e1) / 2)[good], w[good]
    return ok, centre, width


def hull_of(points: np.ndarray):
    """The convex hull (trimesh) of (N, 3) points [m]; raises ``PlanningError`` when flat."""
    return _hull(points)


def fits_hull(h, pose: np.ndarray, config: GraspConfig = GraspConfig()) -> bool:
    """True when a grasp at ``pose`` ((4, 4) tool frame, world: +y closing, +z approach) is a
    grasp of the object with convex hull ``h`` (``hull_of``): the tool centre inside it, the
    object reaching at most ``finger_depth`` toward the palm from it (+ 2 mm), and the jaws'
    line through the centre meeting antipodal faces (friction cone) at a width the gripper
    holds."""
    return bool(fits_hull_each(h, pose[None], config)[0])


def fits_hull_each(h, poses: np.ndarray, config: GraspConfig = GraspConfig()) -> np.ndarray:
    """(G,) ``fits_hull`` of each of the (G, 4, 4) grasp poses ``poses`` on the hull ``h``."""
    f = _faces(h)
    c, y, z = poses[:, :3, 3], poses[:, :3, 1], poses[:, :3, 2]
    ok = _front(f, c, z[:, None])[:, 0] <= config.finger_depth + 0.002
    ok[ok] = _width_at(f, c[ok], y[ok], config)[0]
    return ok


def target_widths(target_points: np.ndarray) -> dict:
    """What decides whether the jaws fit around an object, measured on the convex hull of its
    (N, 3) world points [m]: ``narrowest_m`` (the smallest width over the hull's face normals,
    any direction), ``narrowest_horizontal_m`` (the smallest width over horizontal directions,
    1 degree apart: what a level side grasp closes on), ``height_m`` (z extent)."""
    h = _hull(target_points)
    v = h.vertices
    ext = lambda dirs: (v @ dirs.T).max(0) - (v @ dirs.T).min(0)
    a = np.deg2rad(np.arange(180.0))
    horiz = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1)
    normals = np.vstack([h.face_normals, horiz])
    return {
        "narrowest_m": round(float(ext(normals).min()), 4),
        "narrowest_horizontal_m": round(float(ext(horiz).min()), 4),
        "height_m": round(float(np.ptp(v[:, 2])), 4),
    }


def sample_grasps(
    target_points: np.ndarray,
    base_position: np.ndarray,
    config: GraspConfig = GraspConfig(),
    rng: np.random.Generator | None = None,
    rejected: dict | None = None,
) -> list[Grasp]:
    """Antipodal side grasps of the object whose collision vertices are ``target_points``.

    Args:
        target_points: (N, 3) world vertices of the target's convex parts [m].
        base_position: (3,) robot base position, world [m] (defines the "front" direction).
        config: sampling settings.
        rng: random generator (seeded by the caller).
        rejected: optional dict filled with why candidates were dropped: of the ``points``
            sampled contacts, ``too_wide`` / ``too_thin`` (the opposite contact farther than
            ``max_width`` / closer than ``min_width``), ``not_antipodal`` (outside the friction
            cone), ``along_approach`` (the jaws would close along the approach); of the
            (contact, approach angle) pairs left, ``no_fit`` (no antipodal contacts once moved
            to the finger depth or above the support), ``jaw_under`` (a jaw would go under the
            object).

    Returns:
        Up to ``config.max_candidates`` grasps, best score first (may be empty).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    h = _hull(target_points)
    centre = h.vertices.mean(0)
    front = centre - np.asarray(base_position, np.float64)
    front[2] = 0
    if np.linalg.norm(front) < 1e-6:
        front = np.array([1.0, 0, 0])
    front /= np.linalg.norm(front)
    f = _faces(h)
    p, n = _sample_surface(h, config.n_points, rng)
    q, nq = _ray_exit(f, p, -n)
    axis = q - p
    width = np.linalg.norm(axis, axis=1)
    ok = (width > config.min_width) & (width < config.max_width) & np.isfinite(width)
    axis_u = axis / np.maximum(width, 1e-12)[:, None]
    cos_c = np.cos(config.friction_cone)
    fits = ok.copy()
    ok &= (np.einsum("ij,ij->i", -n, axis_u) > cos_c) & (np.einsum("ij,ij->i", nq, axis_u) > cos_c)
    why = {
        "points": len(p),
        "too_wide": int(np.sum(~(width < config.max_width))),
        "too_thin": int(np.sum(width <= config.min_width)),
        "not_antipodal": int(np.sum(fits & ~ok)),
        "along_approach": 0,
        "no_fit": 0,
        "jaw_under": 0,
    }
    zmin, zmax = h.vertices[:, 2].min(), h.vertices[:, 2].max()
    clearance = config.support_clearance
    y, mid = axis_u[ok], (p[ok] + q[ok]) / 2
    # approach: the front direction made perpendicular to the jaw axis
    a0 = front - _dot(y, front)[:, None] * y
    a0_norm = np.linalg.norm(a0, axis=1)
    side = a0_norm >= 0.3  # else the jaw axis is nearly along the approach: not a side grasp
    why["along_approach"] = int(np.sum(~side))
    y, mid, a0 = y[side], mid[side], a0[side] / a0_norm[side, None]
    b = np.cross(y, a0)
    # every (contact, approach angle) pair: (M, A) arrays, then rows in contact-major order
    n_ang = len(config.approach_angles)
    z = np.stack([np.cos(ang) * a0 + np.sin(ang) * b for ang in config.approach_angles], 1)
    fitted, c, wdt = _fit_depth(f, mid, y, z, config)
    fitted, c, wdt, z = fitted.ravel(), c.reshape(-1, 3), wdt.ravel(), z.reshape(-1, 3)
    angle = np.tile(np.arange(n_ang), len(y))
    y, mid = np.repeat(y, n_ang, axis=0), np.repeat(mid, n_ang, axis=0)
    low = fitted & (c[:, 2] - zmin < clearance)
    # too close to what the object stands on for the lower finger edge: move up
    up = mid[low]
    up[:, 2] = zmin + clearance
    refit = _fit_depth(f, up, y[low], z[low, None], config)
    fitted[low], c[low], wdt[low] = refit[0][:, 0], refit[1][:, 0], refit[2][:, 0]
    why["no_fit"] = int(np.sum(~fitted))
    # a jaw would go under the object, into its support
    low_jaw = np.minimum(c[:, 2] - wdt / 2 * np.abs(y[:, 2]), c[:, 2]) - zmin < clearance
    under = fitted & (np.abs(y[:, 2]) > 0.5) & low_jaw
    why["jaw_under"] = int(np.sum(under))
    k = np.flatnonzero(fitted & ~under)
    # one grasp per 1 cm cell and axes: the first in (contact, angle) order
    key = np.round(np.c_[c[k] / 0.01, y[k] * 4, z[k] * 4]).astype(int)
    k = k[np.sort(np.unique(key, axis=0, return_index=True)[1])]
    h_rel = (c[k, 2] - zmin) / max(zmax - zmin, 1e-6)
    score = _dot(z[k], front) + 0.5 * (1 - np.abs(y[k, 2])) - 0.6 * np.abs(h_rel - 0.55)
    score -= 0.1 * np.abs(z[k, 2])
    # best first within each approach angle, then round-robin over the angles (diversity: the
    # reachable pitch depends on the shelf height, unknown here)
    ranked = np.argsort(-score, kind="stable")
    groups = [ranked[angle[k[ranked]] == ai] for ai in range(n_ang)]
    merged = [s for rnd in zip_longest(*groups) for s in rnd if s is not None]
    sel = np.array(merged[: config.max_candidates], int)
    i = k[sel]
    T = np.tile(np.eye(4), (len(i), 1, 1))
    T[:, :3, :3] = np.stack([np.cross(y[i], z[i]), y[i], z[i]], 2)
    T[:, :3, 3] = c[i]
    half = (wdt[i] / 2)[:, None] * y[i]
    contacts = np.stack([c[i] - half, c[i] + half], 1)
    out = [Grasp(*g) for g in zip(T, wdt[i].tolist(), score[sel].tolist(), contacts)]
    if rejected is not None:
        rejected.update(why)
    return out
