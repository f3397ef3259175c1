"""Procedural household-object families: watertight meshes with randomised dimensions.

Every family is a function ``make(u, rng) -> trimesh.Trimesh | (trimesh.Trimesh, parts)``
where ``u`` is a (4,) vector in [0, 1]^4 of *shape parameters* (``u[0]`` is the family's main
shape parameter, e.g. the aspect
ratio, documented per family) and ``rng`` supplies any further randomness. Meshes are in metres,
in the object frame: origin at the centre of mass, +z the family's "up" (a bottle standing).
Held-out splits (:mod:`real2sim.synth.splits`) restrict ``u[0]`` or whole families.

Collision parts: concave families also return convex parts (a list of (V, 3) point sets whose
hulls contain the mesh, built from the construction itself: bowl and mug walls cut into
profile-segment x angular-sector pieces, rings into sectors, L/T blocks into their boxes), so
MuJoCo's convex collision sees the cavities; the others collide as their convex hull.

Families: box, cylinder (cans), bottle (lathe profile with neck and shoulder), bowl (lathe
shell), mug (shell plus torus-section handle, manifold union), cone (cones and frustums), torus
(rings), superquadric (star-shaped, radially mapped icosphere), l_block, t_block (manifold unions
of boxes), polytope (convex hull of random points), capsule.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from real2sim.errors import InputError


def _lerp(a: float, b: float, t: float) -> float:
    return float(a + (b - a) * t)


def _revolve(profile: list[tuple[float, float]], sections: int = 40) -> trimesh.Trimesh:
    """Revolve a closed (r, z) profile (both ends on the axis r = 0) about +z."""
    m = trimesh.creation.revolve(np.asarray(profile, np.float64), sections=sections)
    if m.volume < 0:
        m.invert()
    return m


def _sector_parts(
    points_rz_by_piece: list[list[tuple[float, float]]], sections: int, sectors: int
) -> list[np.ndarray]:
    """Convex pieces of a lathe solid: each (r, z) piece revolved over each angular sector.

    The sector boundaries fall on the mesh's ``sections`` angles, so the pieces' hulls contain
    the revolved mesh exactly (chords included).
    """
    per = sections // sectors
    out = []
    for rz in points_rz_by_piece:
        rz = np.asarray(rz, np.float64)
        for k in range(sectors):
            th = 2 * np.pi * np.arange(k * per, (k + 1) * per + 1) / sections
            pts = np.concatenate(
                [np.stack([rz[:, 0] * np.cos(t), rz[:, 0] * np.sin(t), rz[:, 1]], 1) for t in th]
            )
            out.append(pts)
    return out


def _angle_parts(
    vertices: np.ndarray, center: np.ndarray, axis_u: np.ndarray, axis_v: np.ndarray, sectors: int
) -> list[np.ndarray]:
    """Split a ring-like point set into angular sectors about ``center`` in the (u, v) plane.

    Sector edges should fall on the mesh's section angles; points on an edge go to both sides,
    so the hulls together cover the ring.
    """
    d = vertices - center
    ang = np.mod(np.arctan2(d @ axis_v, d @ axis_u), 2 * np.pi)
    width = 2 * np.pi / sectors
    tol = 1e-6
    out = []
    for k in range(sectors):
        rel = np.mod(ang - k * width + tol, 2 * np.pi)
        sel = rel <= width + 2 * tol
        if sel.sum() >= 4:
            out.append(vertices[sel])
    return out


def _union(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.union(meshes, engine="manifold")


def make_box(u, rng):
    """u0: flatness (0 = cube-like, 1 = flat like a cereal box)."""
    a = _lerp(0.05, 0.2, u[1])
    b = a * _lerp(1.0, 0.25, u[0]) if u[0] > 0.5 else a * _lerp(0.6, 1.0, u[2])
    c = _lerp(0.04, 0.22, u[3])
    return trimesh.creation.box(extents=[a, b, c])


def make_cylinder(u, rng):
    """u0: aspect height/diameter (0 = tuna can, 1 = tall can)."""
    r = _lerp(0.025, 0.06, u[1])
    h = 2 * r * _lerp(0.4, 2.5, u[0])
    return trimesh.creation.cylinder(radius=r, height=h, sections=40)


def make_bottle(u, rng):
    """u0: neck length fraction (0 = stubby jar, 1 = wine bottle)."""
    r = _lerp(0.025, 0.045, u[1])
    h = _lerp(0.14, 0.3, u[2])
    neck_f = _lerp(0.08, 0.35, u[0])
    rn = r * _lerp(0.3, 0.55, u[3])
    body_h = h * (1 - neck_f) * 0.8
    shoulder = h * (1 - neck_f)
    base_r = r * 0.92
    prof = [
        (0, 0),
        (base_r, 0),
        (r, 0.01),
        (r, body_h),
        (0.5 * (r + rn), 0.5 * (body_h + shoulder)),
        (rn, shoulder),
        (rn, h - 0.01),
        (rn * 1.15, h - 0.006),
        (rn * 1.15, h),
        (0, h),
    ]
    return _revolve(prof)


def make_bowl(u, rng):
    """u0: depth relative to radius (0 = plate-like, 1 = deep bowl)."""
    R = _lerp(0.06, 0.12, u[1])
    h = R * _lerp(0.3, 0.85, u[0])
    t = _lerp(0.004, 0.008, u[2])
    rb = R * _lerp(0.35, 0.55, u[3])
    n = 8
    outer = [
        (rb + (R - rb) * np.sin(0.5 * np.pi * k / n), h * (1 - np.cos(0.5 * np.pi * k / n)))
        for k in range(n + 1)
    ]
    inner = [(max(r - t, 1e-3), max(z, t)) for r, z in outer[::-1]]
    prof = [(0.0, 0.0)] + outer + inner + [(0.0, t)]
    inner_up = inner[::-1]
    pieces = [[(0.0, 0.0), outer[0], inner_up[0], (0.0, t)]]  # flat bottom disc
    for j in range(0, n, 3):  # wall, 3 segments a piece
        js = range(j, min(j + 3, n) + 1)
        pieces.append([outer[i] for i in js] + [inner_up[i] for i in js])
    sectors = 8
    parts = [
        np.asarray(
            [
                [r * np.cos(a), r * np.sin(a), z]
                for a in 2 * np.pi * np.arange(40) / 40
                for r, z in pieces[0]
            ]
        )
    ]
    parts += _sector_parts(pieces[1:], 40, sectors)  # 40 sections / 8 sectors = 5 a piece
    return _revolve(prof, 40), parts


def make_mug(u, rng):
    """u0: handle size relative to the mug height (0 = small ear, 1 = large loop)."""
    r = _lerp(0.035, 0.05, u[1])
    h = _lerp(0.08, 0.12, u[2])
    t = 0.005
    shell = _revolve([(0, 0), (r, 0), (r, h), (r - t, h), (r - t, t * 1.5), (0, t * 1.5)])
    hr = h * _lerp(0.22, 0.38, u[0])
    minor = _lerp(0.005, 0.008, u[3])
    handle = trimesh.creation.torus(hr, minor, major_sections=24, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    c = np.array([r + hr * 0.6, 0, h / 2])
    handle.apply_translation(c)
    parts = [
        np.asarray(
            [
                [rr * np.cos(a), rr * np.sin(a), z]
                for a in 2 * np.pi * np.arange(40) / 40
                for rr, z in [(0, 0), (r, 0), (r, 1.5 * t), (0, 1.5 * t)]
            ]
        )
    ]
    parts += _sector_parts([[(r, 0), (r, h), (r - t, h), (r - t, 0)]], 40, 8)
    parts += _angle_parts(
        np.asarray(handle.vertices), c, np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), 8
    )
    return _union([shell, handle]), parts


def make_cone(u, rng):
    """u0: top/bottom radius ratio (0 = sharp cone, 1 = nearly a cylinder)."""
    r0 = _lerp(0.03, 0.07, u[1])
    r1 = r0 * _lerp(0.0, 0.85, u[0])
    h = _lerp(0.06, 0.2, u[2])
    if rng.random() < 0.5:  # upside-down frustum (cup-like)
        r0, r1 = max(r1, 0.01), r0
    prof = [(0, 0), (r0, 0), (max(r1, 1e-3), h), (0, h)] if r1 > 1e-3 else [(0, 0), (r0, 0), (0, h)]
    return _revolve(prof)


def make_torus(u, rng):
    """u0: thickness (0 = thin ring, 1 = fat donut / tape roll)."""
    R = _lerp(0.035, 0.08, u[1])
    r = R * _lerp(0.12, 0.55, u[0])
    m = trimesh.creation.torus(R, r, major_sections=40, minor_sections=16)
    v = np.asarray(m.vertices)
    return m, _angle_parts(v, np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 10)


def make_superquadric(u, rng):
    """u0: squareness (0 = pinched/star-like, 1 = boxy); radii from u1..u3."""
    e1 = _lerp(0.3, 1.6, u[0])
    e2 = _lerp(0.3, 1.6, rng.random())
    a = np.array([_lerp(0.03, 0.09, u[1]), _lerp(0.03, 0.09, u[2]), _lerp(0.03, 0.1, u[3])])
    sph = trimesh.creation.icosphere(subdivisions=4)
    d = sph.vertices
    x, y, z = np.abs(d[:, 0]) / a[0], np.abs(d[:, 1]) / a[1], np.abs(d[:, 2]) / a[2]
    x, y, z = (np.maximum(v, 1e-9) for v in (x, y, z))
    f = ((x ** (2 / e2) + y ** (2 / e2)) ** (e2 / e1) + z ** (2 / e1)) ** (e1 / 2)
    return trimesh.Trimesh(d / f[:, None], sph.faces, process=True)


def make_l_block(u, rng):
    """u0: arm-length ratio (0 = short second arm, 1 = equal arms)."""
    L = _lerp(0.08, 0.18, u[1])
    w = _lerp(0.025, 0.05, u[2])
    d = _lerp(0.025, 0.06, u[3])
    L2 = L * _lerp(0.35, 1.0, u[0])
    a = trimesh.creation.box(extents=[L, w, d])
    a.apply_translation([L / 2, w / 2, 0])
    b = trimesh.creation.box(extents=[w, L2, d])
    b.apply_translation([w / 2, L2 / 2, 0])
    return _union([a, b]), [np.asarray(a.vertices), np.asarray(b.vertices)]


def make_t_block(u, rng):
    """u0: stem length relative to the bar (0 = stubby, 1 = long stem)."""
    L = _lerp(0.08, 0.18, u[1])
    w = _lerp(0.025, 0.045, u[2])
    d = _lerp(0.025, 0.06, u[3])
    S = L * _lerp(0.3, 1.0, u[0])
    bar = trimesh.creation.box(extents=[L, w, d])
    stem = trimesh.creation.box(extents=[w, S, d])
    stem.apply_translation([0, -(S + w) / 2 + 1e-4, 0])
    return _union([bar, stem]), [np.asarray(bar.vertices), np.asarray(stem.vertices)]


def make_polytope(u, rng):
    """u0: elongation (0 = roundish rock, 1 = long shard)."""
    n = int(_lerp(8, 24, u[1]))
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    scale = np.array([_lerp(1.0, 2.5, u[0]), 1.0, _lerp(0.6, 1.0, u[2])]) * _lerp(0.03, 0.06, u[3])
    return trimesh.convex.convex_hull(p * scale)


def make_capsule(u, rng):
    """u0: aspect length/diameter (0 = pill, 1 = long marker)."""
    r = _lerp(0.012, 0.035, u[1])
    h = 2 * r * _lerp(0.5, 4.0, u[0])
    return trimesh.creation.capsule(height=h, radius=r, count=[24, 12])


FAMILIES: dict[str, Callable[[np.ndarray, np.random.Generator], trimesh.Trimesh]] = {
    "box": make_box,
    "cylinder": make_cylinder,
    "bottle": make_bottle,
    "bowl": make_bowl,
    "mug": make_mug,
    "cone": make_cone,
    "torus": make_torus,
    "superquadric": make_superquadric,
    "l_block": make_l_block,
    "t_block": make_t_block,
    "polytope": make_polytope,
    "capsule": make_capsule,
}


def make_object(
    family: str, u: np.ndarray, rng: np.random.Generator
) -> tuple[trimesh.Trimesh, list[np.ndarray]]:
    """Build one watertight object of ``family`` from shape parameters ``u`` (4,) in [0, 1].

    Returns:
        mesh: watertight, metres, recentred so its centre of mass is the origin.
        parts: convex collision parts, list of (V, 3) point sets in the same frame (one part =
            the mesh's vertices for convex-enough families).

    Raises:
        InputError: unknown family (lists the valid ones).
    """
    if family not in FAMILIES:
        raise InputError(f"Unknown object family {family!r}. Available: {sorted(FAMILIES)}.")
    res = FAMILIES[family](np.asarray(u, np.float64), rng)
    m, parts = res if isinstance(res, tuple) else (res, None)
    m.merge_vertices()
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
    if not m.is_watertight or m.volume <= 0:
        m, parts = m.convex_hull, None
    com = m.center_mass
    m.apply_translation(-com)
    parts = [np.asarray(m.vertices)] if parts is None else [p - com for p in parts]
    return m, parts
