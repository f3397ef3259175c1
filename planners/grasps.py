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
            re-checked for antipodal contacts there.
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
    finger_depth: float = 0.035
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
    import trimesh

    h = trimesh.convex.convex_hull(np.asarray(points, np.float64))
    if len(h.faces) < 4:
        raise PlanningError("The target's collision geometry is degenerate (flat or empty).")
    return h


def _sample_surface(h, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    area = h.area_faces / h.area_faces.sum()
    f = rng.choice(len(area), size=n, p=area)
    uv = rng.random((n, 2))
    flip = uv.sum(1) > 1
    uv[flip] = 1 - uv[flip]
    tri = h.triangles[f]
    p = tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])
    return p, h.face_normals[f]


def _ray_exit(h, p: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exit points (N, 3) and exit-face normals (N, 3) of rays p + t d (t > 0) inside the hull."""
    A = h.face_normals  # (F, 3)
    b = np.einsum("fi,fi->f", A, h.triangles[:, 0])
    Ad = d @ A.T  # (N, F)
    slack = b[None] - p @ A.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(Ad > 1e-9, slack / Ad, np.inf)
    t[t < 1e-6] = np.inf
    j = np.argmin(t, axis=1)
    tt = t[np.arange(len(p)), j]
    return p + tt[:, None] * d, A[j]


def _fit_depth(h, mid: np.ndarray, y: np.ndarray, z: np.ndarray, cfg: GraspConfig):
    """Tool centre for jaw axis y and approach z: ``mid`` if the object extends at most
    ``finger_depth`` toward the palm, else moved back along -z and re-checked. Returns
    (centre (3,), width [m]) or None when the moved contacts are not antipodal / do not fit."""
    front = float(np.max(-(h.vertices - mid) @ z))
    if front <= cfg.finger_depth:
        return _width_at(h, mid, y, cfg)
    return _width_at(h, mid - (front - cfg.finger_depth) * z, y, cfg)


def _width_at(h, c: np.ndarray, y: np.ndarray, cfg: GraspConfig):
    """Antipodal contacts of the line c + s y inside the hull: (centre, width) or None."""
    A = h.face_normals
    b = np.einsum("fi,fi->f", A, h.triangles[:, 0])
    if np.any(A @ c - b > 1e-9):
        return None  # outside the hull
    ends, normals = _ray_exit(h, np.stack([c, c]), np.stack([y, -y]))
    cos_c = np.cos(cfg.friction_cone)
    if normals[0] @ y < cos_c or normals[1] @ -y < cos_c:
        return None
    w = float(np.linalg.norm(ends[0] - ends[1]))
    if not cfg.min_width < w < cfg.max_width:
        return None
    return (ends[0] + ends[1]) / 2, w


def hull_of(points: np.ndarray):
    """The convex hull (trimesh) of (N, 3) points [m]; raises ``PlanningError`` when flat."""
    return _hull(points)


def fits_hull(h, pose: np.ndarray, config: GraspConfig = GraspConfig()) -> bool:
    """True when a grasp at ``pose`` ((4, 4) tool frame, world: +y closing, +z approach) is a
    grasp of the object with convex hull ``h`` (``hull_of``): the tool centre inside it, the
    object reaching at most ``finger_depth`` toward the palm from it (+ 2 mm), and the jaws'
    line through the centre meeting antipodal faces (friction cone) at a width the gripper
    holds."""
    c, y, z = pose[:3, 3], pose[:3, 1], pose[:3, 2]
    if float(np.max(-(h.vertices - c) @ z)) > config.finger_depth + 0.002:
        return False
    return _width_at(h, c, y, config) is not None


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
    p, n = _sample_surface(h, config.n_points, rng)
    q, nq = _ray_exit(h, p, -n)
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
    out: list[tuple[int, Grasp]] = []
    seen = set()
    for i in np.flatnonzero(ok):
        y = axis_u[i]
        mid = (p[i] + q[i]) / 2
        # approach: the front direction made perpendicular to the jaw axis
        a0 = front - (front @ y) * y
        if np.linalg.norm(a0) < 0.3:
            why["along_approach"] += 1
            continue  # jaw axis nearly along the approach: not a side grasp
        a0 /= np.linalg.norm(a0)
        for ai, ang in enumerate(config.approach_angles):
            b = np.cross(y, a0)
            z = np.cos(ang) * a0 + np.sin(ang) * b
            x = np.cross(y, z)
            fitted = _fit_depth(h, mid, y, z, config)
            if fitted is not None and fitted[0][2] - zmin < config.support_clearance:
                # too close to what the object stands on for the lower finger edge: move up
                up = mid.copy()
                up[2] = zmin + config.support_clearance
                fitted = _fit_depth(h, up, y, z, config)
            if fitted is None:
                why["no_fit"] += 1
                continue
            c, wdt = fitted
            if (
                abs(y[2]) > 0.5
                and min(c[2] - wdt / 2 * abs(y[2]), c[2]) - zmin < config.support_clearance
            ):
                why["jaw_under"] += 1
                continue  # a jaw would go under the object, into its support
            T = np.eye(4)
            T[:3, :3] = np.stack([x, y, z], 1)
            T[:3, 3] = c
            key = tuple(np.round(np.r_[c / 0.01, y * 4, z * 4]).astype(int))
            if key in seen:
                continue
            seen.add(key)
            h_rel = (c[2] - zmin) / max(zmax - zmin, 1e-6)
            score = (z @ front) + 0.5 * (1 - abs(y[2])) - 0.6 * abs(h_rel - 0.55) - 0.1 * abs(z[2])
            out.append(
                (
                    ai,
                    Grasp(
                        T, float(wdt), float(score), np.stack([c - wdt / 2 * y, c + wdt / 2 * y])
                    ),
                )
            )
    # best first within each approach angle, then round-robin over the angles (diversity: the
    # reachable pitch depends on the shelf height, unknown here)
    groups = [
        sorted((g for a, g in out if a == ai), key=lambda g: -g.score)
        for ai in range(len(config.approach_angles))
    ]
    merged = [g for rnd in zip_longest(*groups) for g in rnd if g is not None]
    if rejected is not None:
        rejected.update(why)
    return merged[: config.max_candidates]
